"""A touch within SceneConfig.touch_distance senses without pushing: on real bottlePlace demos, replayed free in
CPU MuJoCo, the scene at 5 mm and the scene at 0 give the same physics, bit for bit, until the 5 mm scene's
grasp fires, and that grasp comes no later (in some demos earlier) than the 0 mm one. Before the touch was a
distance (mjx_scenes.part_distance), it was a contact margin on the tips, and CPU MuJoCo 4.0 ignores geom gaps:
the tips pushed the object from 5 mm away and the two runs parted at the first near miss."""

from __future__ import annotations

import numpy as np

from mjx_scenes.builder import SceneConfig
from mjx_scenes.control import Command
from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.scene import make_scene
from record.dataset import Dataset
from record.import_thesis import import_thesis

from .paths import thesis_demos

DEMOS = range(8)


def test_sensing_within_5mm_changes_nothing_before_its_grasp_and_grasps_no_later(tmp_path):
    ds_path = tmp_path / "bottle"
    import_thesis(thesis_demos() / "bottlePlace", ds_path, "bottle_base", haptic=True, progress=False)
    ds = Dataset(str(ds_path))
    period = ds.manifest.sample_period
    sims = [
        CpuSim(make_scene("bottle_base", config=SceneConfig(control_period=period, touch_distance=td)))
        for td in (0.0, 0.005)
    ]
    earlier = 0
    for i in DEMOS:
        demo = ds.load(i)
        for sim in sims:
            sim.reset(np.asarray(demo.info["spawn_pos"]), np.asarray(demo.info["spawn_quat"]))
        first = [-1, -1]
        for r in range(len(demo)):
            cmd = Command(demo.hand_pos[r], demo.hand_quat[r], demo.channels[r])
            reps = [sim.control_step(cmd) for sim in sims]
            for k, rep in enumerate(reps):
                if rep.grasped and first[k] < 0:
                    first[k] = r
            if first[1] >= 0:
                break
            # nothing grasped yet in either: the same physics, whatever the tips sensed
            np.testing.assert_array_equal(sims[0].data.qpos, sims[1].data.qpos, err_msg=f"demo {i} row {r}")
            np.testing.assert_array_equal(reps[0].touch_any, reps[1].touch_any & reps[0].touch_any)
        assert first[1] >= 0 or first[0] < 0, f"demo {i}: grasped at 0 mm (row {first[0]}) and never at 5 mm"
        if first[1] >= 0:
            assert first[0] < 0 or first[0] >= first[1], f"demo {i}: 0 mm grasped first ({first})"
            earlier += first[0] < 0 or first[0] > first[1]
    assert earlier >= 1, "5 mm never grasped before 0 mm on these demos: the test shows nothing"

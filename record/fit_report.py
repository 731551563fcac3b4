"""Evidence for fitting the VE to a dataset: where the fingertips were at the recorded grasp, and where
the object was when the hand opened, both over the whole set (never one demo).

* Grasp: our hand's forward kinematics at each demo's grasp row (recorded wrist pose and channels),
  fingertip positions in the object's frame: the object's surface must pass near the thumb and at
  least one other tip there, and not earlier.
* Release: the first manip row where the VE's release rule (`mjx_scenes.rules.first_release_row`) holds for
  the channels of the thumb, index and middle fingers (the usual frozen set, assumed): their sum more than
  1000 below its value at the grasp, or its peak since then; the carried object's goal centre
  (Goal.center) then, in the Unity target frame, against our task's goal position.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mjx_scenes.frames import quat_conj, quat_rotate
from mjx_scenes.hands import FINGERS
from mjx_scenes.rules import first_release_row, sum_sensors
from mjx_scenes.scene import make_scene

from .dataset import Dataset
from .hand_tips import in_frame, tips_world

RELEASE_FINGERS = np.array([True, True, True, False, False])


def _stats(a: np.ndarray) -> dict[str, list[float]]:
    return dict(
        median=np.median(a, 0).round(4).tolist(),
        p10=np.percentile(a, 10, 0).round(4).tolist(),
        p90=np.percentile(a, 90, 0).round(4).tolist(),
    )


def fit_report(path: str) -> dict[str, Any]:
    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, ds.manifest.hand)
    at_grasp: dict[str, list[np.ndarray]] = {f: [] for f, on in zip(FINGERS, scene.hand.finger_present) if on}
    release_rel, release_rows, never = [], [], 0
    for demo in ds:
        g = demo.grasp_row - 1  # the flagged last reach row: the grasp fired there
        if g < 0:
            never += 1
            continue
        local = in_frame(tips_world(scene, demo, [g])[0], demo.object_pos[g], demo.object_quat[g])
        for k, f in enumerate(FINGERS):
            if f in at_grasp:
                at_grasp[f].append(local[k])
        r = first_release_row(sum_sensors(demo.channels, RELEASE_FINGERS), g + 1, scene.rules)
        if r >= 0:
            release_rows.append(r - g)
            center = demo.object_pos[r] + quat_rotate(demo.object_quat[r], np.asarray(scene.task.goal.center))
            release_rel.append(quat_rotate(quat_conj(demo.target_quat[r]), center - demo.target_pos[r]))
    task = scene.task
    our_goal_rel = (np.asarray(task.target_pos) + np.asarray(task.goal.pos) - ds.load(0).target_pos[0]).round(4)
    return dict(
        dataset=str(path),
        task=ds.manifest.task,
        demos=len(ds),
        never_grasped=never,
        unity_frames=ds.manifest.provenance.get("unity_frames"),
        unity_target_origin_world=ds.manifest.provenance.get("unity_target_origin_world"),
        tips_at_grasp_object_frame={f: _stats(np.array(v)) for f, v in at_grasp.items() if v},
        released=len(release_rel),
        release_rows_after_grasp=_stats(np.array(release_rows)) if release_rows else None,
        object_at_release_target_frame=_stats(np.array(release_rel)) if release_rel else None,
        our_goal_in_unity_target_frame=our_goal_rel.tolist(),
    )


def format_fit_report(r: dict[str, Any]) -> str:
    lines = [
        f"{r['dataset']} ({r['task']}): {r['demos']} demos, {r['never_grasped']} never grasped",
        f"Unity frames {r['unity_frames']}; Unity target origin in our world {r['unity_target_origin_world']}",
        "fingertips at the recorded grasp, object frame (m): median [p10 .. p90]",
    ]
    for f, s in r["tips_at_grasp_object_frame"].items():
        lines.append(f"  {f:7s} {s['median']}  [{s['p10']} .. {s['p90']}]")
    if r["object_at_release_target_frame"]:
        s = r["object_at_release_target_frame"]
        lines.append(
            f"object when the hand opened ({r['released']} demos), Unity target frame: median {s['median']}"
            f" [{s['p10']} .. {s['p90']}]; our goal there: {r['our_goal_in_unity_target_frame']}"
        )
    return "\n".join(lines)

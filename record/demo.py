"""The main job for now: build every task x hand scene, grasp-and-lift (and place) each object
with the scripted demonstrator in CPU MuJoCo through the grasp rules, and picture each scene.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.hands import HAND_NAMES
from mjx_scenes.render import render_png
from mjx_scenes.scene import make_scene
from mjx_scenes.tasks import TASK_NAMES

from .scripted import ScriptConfig, plan_grasp_and_place, run_plan


@dataclass
class DemoConfig:
    tasks: tuple[str, ...] = TASK_NAMES
    hands: tuple[str, ...] = HAND_NAMES
    out_dir: str = "outputs/demo"
    render: bool = True
    gl_backend: str = "none"
    script: ScriptConfig = field(default_factory=ScriptConfig)


def _scene_info(task: str, hand: str) -> dict[str, Any]:
    s = make_scene(task, hand)
    m = s.model
    return dict(
        task=task,
        hand=hand,
        nbody=m.nbody,
        ngeom=m.ngeom,
        nq=m.nq,
        nu=m.nu,
        finger_joints=len(s.finger_actuators),
        fingers=int(s.hand.finger_present.sum()),
    )


def run_demo(cfg: DemoConfig) -> dict[str, Any]:
    """Run the whole job; returns the summary that is printed and written to summary.json."""
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scenes, results, pictures = [], [], []
    pairs = [(t, h) for h in cfg.hands for t in cfg.tasks]
    for task, hand in tqdm(pairs, desc="scenes", unit="scene"):
        scenes.append(_scene_info(task, hand))
        scene = make_scene(task, hand)
        sim = CpuSim(scene)
        if cfg.render:
            pictures.append(str(render_png(sim.model, sim.data, out / f"{task}__{hand}.png")))
        pos, quat = sim.object_pose()
        plan = plan_grasp_and_place(scene, pos, quat, cfg.script)
        last_lift = max(k for k, ph in enumerate(plan.phases) if ph == "lift")

        def picture_at_top_of_lift(k: int, phase: str, sim=sim, task=task, hand=hand) -> None:
            if k == last_lift:
                path = out / f"{task}__{hand}__lifted.png"
                pictures.append(str(render_png(sim.model, sim.data, path, camera="side")))

        # Grasp-and-lift is judged at the top of the lift; the same run then places the object.
        take_picture = cfg.render and hand == "skeletal"
        res = run_plan(sim, plan, cfg.script, picture_at_top_of_lift if take_picture else None)
        results.append(asdict(res))
    by_hand = {
        h: dict(
            grasped=sum(r["grasped"] for r in results if r["hand"] == h),
            lifted=sum(r["lifted"] for r in results if r["hand"] == h),
            placed=sum(r["success"] for r in results if r["hand"] == h),
            tasks=sum(1 for r in results if r["hand"] == h),
        )
        for h in cfg.hands
    }
    summary = dict(
        job="scripted grasp-and-lift (CPU MuJoCo, nominal spawn)",
        scenes_built=len(scenes),
        scenes=scenes,
        results=results,
        by_hand=by_hand,
        gl_backend=cfg.gl_backend,
        pictures=pictures,
        seconds=round(time.perf_counter() - t0, 2),
        out_dir=str(out),
    )
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=_json_default))
    tmp.replace(out / "summary.json")
    return summary


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.bool_, np.integer, np.floating)):
        return o.item()
    raise TypeError(type(o))


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"{summary['job']}: {summary['scenes_built']} scenes built in {summary['seconds']} s",
        f"{'task':14s}{'hand':10s}{'grasped':>9s}{'fingers':>24s}{'lifted':>8s}{'placed':>8s}{'err m':>8s}",
    ]
    for r in summary["results"]:
        lines.append(
            f"{r['task']:14s}{r['hand']:10s}{('yes@' + str(r['grasp_step'])) if r['grasped'] else 'no':>9s}"
            f"{','.join(r['fingers_at_grasp']) or '-':>24s}{'yes' if r['lifted'] else 'no':>8s}"
            f"{'yes' if r['success'] else 'no':>8s}{r['position_error']:8.3f}"
        )
    for h, c in summary["by_hand"].items():
        lines.append(f"{h}: lifted {c['lifted']}/{c['tasks']}, placed {c['placed']}/{c['tasks']}")
    lines.append(
        f"pictures: {len(summary['pictures'])} PNG in {summary['out_dir']} (GL backend: {summary['gl_backend']})"
    )
    return "\n".join(lines)

"""Benchmarks (not tests): `python -m eval.bench scenes [--json] [--batch 64] ...`.

`scenes` measures, per task: CPU MuJoCo steps/s with the skeletal hand (physics + the
shared rules, along the scripted grasp-and-place), MJX steps/s at the given batch
sizes along the same commands, MJX compile time, contact slots MJX allocates, and the
wrist-drive comparison (mocap + weld vs six servoed joints: tracking error and cost).
Prints a table; writes the same numbers as JSON (stdout with --json, and --out).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _plans(scene: Any, n: int, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray, Any]:
    import jax

    from mjx_scenes.mjx_sim import stack_commands
    from mjx_scenes.spawn import sample_spawn_np
    from record.scripted import plan_grasp_and_place

    pos, quat = sample_spawn_np(np.random.default_rng(seed), scene.task, n)
    cmds = []
    for p, q in zip(pos, quat):
        c = plan_grasp_and_place(scene, p, q).commands
        c = (c + [c[-1]] * steps)[:steps]
        cmds.append(stack_commands(c))
    return pos.astype(np.float32), quat.astype(np.float32), jax.tree.map(lambda *x: np.stack(x), *cmds)


def bench_cpu(task: str, hand: str, wrist: str, n_spawns: int, seed: int) -> dict[str, Any]:
    """CpuSim along full scripted plans: steps/s, max contacts, wrist tracking, outcome."""
    import mujoco

    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.cpu_sim import CpuSim
    from mjx_scenes.frames import quat_angle, quat_conj, quat_mul
    from mjx_scenes.scene import make_scene
    from mjx_scenes.spawn import sample_spawn_np
    from record.scripted import ScriptConfig, plan_grasp_and_place

    scene = make_scene(task, hand, SceneConfig(wrist=wrist))
    sim = CpuSim(scene)
    pos, quat = sample_spawn_np(np.random.default_rng(seed), scene.task, n_spawns)
    substeps, seconds, max_con, pos_err, ang_err, success = 0, 0.0, 0, [], [], 0
    for p, q in zip(pos, quat):
        sim.reset(p, q)
        plan = plan_grasp_and_place(scene, p, q)
        for cmd in plan.commands:
            t0 = time.perf_counter()
            sim.control_step(cmd)
            seconds += time.perf_counter() - t0
            substeps += scene.control_period_steps
            max_con = max(max_con, sim.data.ncon)
            hp, hq = sim.hand_pose()
            pos_err.append(np.linalg.norm(hp - cmd.wrist_pos))
            ang_err.append(np.degrees(quat_angle(quat_mul(quat_conj(cmd.wrist_quat), hq))))
        success += bool(sim.goal().success)
    # Physics alone (no Python rules), object held at the top of the lift: the C engine's rate.
    sim.reset(pos[0], quat[0])
    lift = plan_grasp_and_place(scene, pos[0], quat[0], ScriptConfig(place=False))
    for cmd in lift.commands:
        sim.control_step(cmd)
    t0 = time.perf_counter()
    for _ in range(2000):
        mujoco.mj_step(sim.model, sim.data)
    physics_rate = 2000 / (time.perf_counter() - t0)
    return dict(task=task, hand=hand, wrist=wrist, cpu_steps_per_s=round(substeps / seconds),
                cpu_physics_only_steps_per_s=round(physics_rate),
                cpu_max_active_contacts=int(max_con), track_pos_rms_mm=round(1000 * float(np.sqrt(np.mean(np.square(pos_err)))), 2),
                track_pos_p95_mm=round(1000 * float(np.percentile(pos_err, 95)), 2),
                track_ang_rms_deg=round(float(np.sqrt(np.mean(np.square(ang_err)))), 2),
                scripted_success=f"{success}/{n_spawns}")


def bench_mjx(task: str, hand: str, wrist: str, batch: int, steps: int, seed: int) -> dict[str, Any]:
    """One jitted rollout: compile time (first call) and steady steps/s (second call)."""
    import jax
    import jax.numpy as jnp

    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.mjx_sim import MjxSim
    from mjx_scenes.scene import make_scene

    scene = make_scene(task, hand, SceneConfig(wrist=wrist))
    pos, quat, cmds = _plans(scene, batch, seed, steps)
    sim = MjxSim(scene)
    env = sim.reset(jnp.asarray(pos), jnp.asarray(quat))
    cmds = jax.device_put(cmds)
    t0 = time.perf_counter()
    out = sim.rollout(env, cmds)
    jax.block_until_ready(out)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = sim.rollout(env, cmds)
    jax.block_until_ready(out)
    run = time.perf_counter() - t0
    n = batch * steps * scene.control_period_steps
    return dict(task=task, hand=hand, wrist=wrist, batch=batch, control_steps=steps,
                mjx_contact_slots=scene.n_slots, compile_s=round(first - run, 2), run_s=round(run, 3),
                mjx_steps_per_s=round(n / run), grasped=int(np.asarray(out[1].grasped).any(axis=1).sum()))


def run_scenes(args: argparse.Namespace) -> dict[str, Any]:
    import jax

    from mjx_scenes.tasks import TASK_NAMES

    tasks = TASK_NAMES if args.tasks == "all" else tuple(args.tasks.split(","))
    batches = [int(b) for b in str(args.batch).split(",")]
    result: dict[str, Any] = dict(
        benchmark="scenes", machine=dict(platform=platform.platform(), python=platform.python_version(),
                                          jax=jax.__version__, backend=jax.default_backend(),
                                          devices=[str(d) for d in jax.devices()]),
        cpu=[], wrist_joints=[], mjx=[], complete=False,
    )

    def save() -> None:  # after every row, so a run cut short keeps what it measured
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(result, indent=2))

    for t in tasks:
        result["cpu"].append(bench_cpu(t, args.hand, "mocap", args.cpu_spawns, args.seed))
        result["wrist_joints"].append(bench_cpu(t, args.hand, "joints", args.cpu_spawns, args.seed))
        print(f"  cpu {t}: {result['cpu'][-1]['cpu_steps_per_s']} steps/s", file=sys.stderr)
        save()
    if not args.no_mjx:
        jobs = [(t, "mocap", b) for b in batches for t in tasks] + [(args.wrist_task, "joints", batches[0])]
        for t, wrist, b in jobs:
            result["mjx"].append(bench_mjx(t, args.hand, wrist, b, args.steps, args.seed))
            print(f"  mjx {t} {wrist} batch {b}: {result['mjx'][-1]['mjx_steps_per_s']} steps/s", file=sys.stderr)
            save()
    result["complete"] = True
    save()
    return result


def format_scenes(r: dict[str, Any]) -> str:
    lines = [f"machine: {r['machine']['platform']}, jax {r['machine']['jax']} on {r['machine']['backend']}",
             "CPU MuJoCo (one env, physics + rules, scripted grasp-and-place):",
             f"  {'task':14s}{'wrist':8s}{'steps/s':>10s}{'physics':>9s}{'max con':>9s}{'pos rms mm':>12s}{'p95 mm':>8s}"
             f"{'ang rms deg':>12s}{'success':>9s}"]
    for row in r["cpu"] + r["wrist_joints"]:
        lines.append(f"  {row['task']:14s}{row['wrist']:8s}{row['cpu_steps_per_s']:>10d}"
                     f"{row['cpu_physics_only_steps_per_s']:>9d}{row['cpu_max_active_contacts']:>9d}"
                     f"{row['track_pos_rms_mm']:>12.2f}{row['track_pos_p95_mm']:>8.2f}{row['track_ang_rms_deg']:>12.2f}"
                     f"{row['scripted_success']:>9s}")
    if r["mjx"]:
        lines.append("MJX (jit(vmap(scan)), scripted commands):")
        lines.append(f"  {'task':14s}{'wrist':8s}{'batch':>7s}{'slots':>7s}{'compile s':>11s}{'steps/s':>10s}")
        for row in r["mjx"]:
            lines.append(f"  {row['task']:14s}{row['wrist']:8s}{row['batch']:>7d}{row['mjx_contact_slots']:>7d}"
                         f"{row['compile_s']:>11.2f}{row['mjx_steps_per_s']:>10d}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eval.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sc = sub.add_parser("scenes", help="CPU and MJX speed, contacts, compile time, wrist drive comparison")
    sc.add_argument("--tasks", default="all")
    sc.add_argument("--hand", default="skeletal")
    sc.add_argument("--batch", default="64", help="comma-separated MJX batch sizes")
    sc.add_argument("--steps", type=int, default=12, help="control steps (0.2 s each) per MJX rollout")
    sc.add_argument("--cpu-spawns", type=int, default=5)
    sc.add_argument("--wrist-task", default="cube_slot", help="task for the MJX joints-mode comparison")
    sc.add_argument("--no-mjx", action="store_true")
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    sc.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    from mjx_scenes.hands import get_hand
    from mjx_scenes.tasks import get_task

    try:
        get_hand(args.hand)
        if args.tasks != "all":
            for t in args.tasks.split(","):
                get_task(t)
    except ValueError as e:
        parser.error(str(e))
    result = run_scenes(args)
    print(json.dumps(result, indent=2) if args.json else format_scenes(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

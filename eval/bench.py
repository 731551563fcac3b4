"""Benchmarks (not tests): `python -m eval.bench scenes|reproduce|grasp-quality [--json] ...`.

`reproduce` measures the evaluator itself, with a trained pair: full closed-loop reproductions/s and
env-steps/s of the batched MJX program (both LSTMs in the loop) at several B, the CPU MuJoCo reference
(same policy code, one process) and its ideal scaling to every host core, an N-reproduction run in
chunks (`--full`), and physics alone (MJX `jit(vmap(scan(step)))` vs `mujoco.rollout` on all host
threads, from the same held-object state).

`scenes` measures, per task: CPU MuJoCo steps/s with the skeletal hand (physics + the
shared rules, along the scripted grasp-and-place), MJX steps/s at the given batch
sizes along the same commands, MJX compile time, contact slots MJX allocates, and the
wrist-drive comparison (mocap + weld vs six servoed joints: tracking error and cost).
`grasp-quality` times the grasp judges on real contact sets (a dataset's demos replayed to the
grasp): force closure and epsilon by Qhull, and the LP cross-check, per 10,000 grasps.

Each prints a table and writes the same numbers as JSON (stdout with --json, and --out).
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

from .flags import physics_flags, solver_overrides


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
    return dict(
        task=task,
        hand=hand,
        wrist=wrist,
        cpu_steps_per_s=round(substeps / seconds),
        cpu_physics_only_steps_per_s=round(physics_rate),
        cpu_max_active_contacts=int(max_con),
        track_pos_rms_mm=round(1000 * float(np.sqrt(np.mean(np.square(pos_err)))), 2),
        track_pos_p95_mm=round(1000 * float(np.percentile(pos_err, 95)), 2),
        track_ang_rms_deg=round(float(np.sqrt(np.mean(np.square(ang_err)))), 2),
        scripted_success=f"{success}/{n_spawns}",
    )


def bench_mjx(task: str, hand: str, wrist: str, batch: int, steps: int, seed: int) -> dict[str, Any]:
    """One jitted rollout: compile time (first call) and steady steps/s (second call)."""
    import jax
    import jax.numpy as jnp

    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.mjx_sim import MjxSim, contact_slots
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
    return dict(
        task=task,
        hand=hand,
        wrist=wrist,
        batch=batch,
        control_steps=steps,
        mjx_contact_slots=contact_slots(scene),
        compile_s=round(first - run, 2),
        run_s=round(run, 3),
        mjx_steps_per_s=round(n / run),
        grasped=int(np.asarray(out[1].grasped).any(axis=1).sum()),
    )


def run_scenes(args: argparse.Namespace) -> dict[str, Any]:
    import jax

    from mjx_scenes.tasks import TASK_NAMES

    tasks = TASK_NAMES if args.tasks == "all" else tuple(args.tasks.split(","))
    batches = [int(b) for b in str(args.batch).split(",")]
    result: dict[str, Any] = dict(
        benchmark="scenes",
        machine=dict(
            platform=platform.platform(),
            python=platform.python_version(),
            jax=jax.__version__,
            backend=jax.default_backend(),
            devices=[str(d) for d in jax.devices()],
        ),
        cpu=[],
        wrist_joints=[],
        mjx=[],
        complete=False,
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
    lines = [
        f"machine: {r['machine']['platform']}, jax {r['machine']['jax']} on {r['machine']['backend']}",
        "CPU MuJoCo (one env, physics + rules, scripted grasp-and-place):",
        f"  {'task':14s}{'wrist':8s}{'steps/s':>10s}{'physics':>9s}{'max con':>9s}{'pos rms mm':>12s}{'p95 mm':>8s}"
        f"{'ang rms deg':>12s}{'success':>9s}",
    ]
    for row in r["cpu"] + r["wrist_joints"]:
        lines.append(
            f"  {row['task']:14s}{row['wrist']:8s}{row['cpu_steps_per_s']:>10d}"
            f"{row['cpu_physics_only_steps_per_s']:>9d}{row['cpu_max_active_contacts']:>9d}"
            f"{row['track_pos_rms_mm']:>12.2f}{row['track_pos_p95_mm']:>8.2f}{row['track_ang_rms_deg']:>12.2f}"
            f"{row['scripted_success']:>9s}"
        )
    if r["mjx"]:
        lines.append("MJX (jit(vmap(scan)), scripted commands):")
        lines.append(f"  {'task':14s}{'wrist':8s}{'batch':>7s}{'slots':>7s}{'compile s':>11s}{'steps/s':>10s}")
        for row in r["mjx"]:
            lines.append(
                f"  {row['task']:14s}{row['wrist']:8s}{row['batch']:>7d}{row['mjx_contact_slots']:>7d}"
                f"{row['compile_s']:>11.2f}{row['mjx_steps_per_s']:>10d}"
            )
    return "\n".join(lines)


def bench_physics(
    task: str,
    hand: str,
    batches: list[int],
    steps: int,
    threads: int,
    solver: "SceneConfig | None" = None,  # noqa: F821
) -> list[dict[str, Any]]:
    """Physics alone from one state (the object grasped and lifted, contacts active): MJX vs
    `mujoco.rollout` with `threads` threads, the same number of env-steps. solver: a SceneConfig
    whose timestep and solver iterations to use (default the recorder's)."""
    import jax
    import mujoco
    from mujoco import rollout

    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.cpu_sim import CpuSim
    from mjx_scenes.mjx_sim import mjx
    from mjx_scenes.scene import make_scene
    from record.scripted import ScriptConfig, plan_grasp_and_place

    solver = solver or SceneConfig()
    scene = make_scene(
        task,
        hand,
        SceneConfig(timestep=solver.timestep, iterations=solver.iterations, ls_iterations=solver.ls_iterations),
    )
    sim = CpuSim(scene)
    p, q = np.asarray(scene.task.object_pos), np.asarray(scene.task.object_quat)
    sim.reset(p, q)
    for cmd in plan_grasp_and_place(scene, p, q, ScriptConfig(place=False)).commands:
        sim.control_step(cmd)
    m, d = sim.model, sim.data
    S = mujoco.mjtState
    spec, uspec = (
        S.mjSTATE_FULLPHYSICS,
        (S.mjSTATE_CTRL | S.mjSTATE_MOCAP_POS | S.mjSTATE_MOCAP_QUAT | S.mjSTATE_EQ_ACTIVE),
    )
    state, user = np.empty(mujoco.mj_stateSize(m, spec)), np.empty(mujoco.mj_stateSize(m, uspec))
    mujoco.mj_getState(m, d, state, spec)
    mujoco.mj_getState(m, d, user, uspec)  # held constant: the wrist target, the closed fingers, the weld
    control = user[None, None]
    datas = [mujoco.MjData(m) for _ in range(threads)]
    mx, dx = mjx.put_model(m), mjx.put_data(m, d)

    def roll(dd: Any) -> Any:
        return jax.lax.scan(lambda c, _: (mjx.step(mx, c), None), dd, None, length=steps)[0]

    run = jax.jit(jax.vmap(roll))
    rows = []
    for b in batches:
        init = np.tile(state, (b, 1))
        rollout.rollout(m, datas, init[:threads], control, control_spec=uspec, nstep=2)  # pool warm-up
        t0 = time.perf_counter()
        st, _ = rollout.rollout(m, datas, init, control, control_spec=uspec, nstep=steps)
        cpu_s = time.perf_counter() - t0
        batch = jax.tree.map(lambda x: jax.numpy.broadcast_to(x, (b,) + x.shape), dx)
        t0 = time.perf_counter()
        exe = run.lower(batch).compile()
        comp = time.perf_counter() - t0
        jax.block_until_ready(exe(batch))
        t0 = time.perf_counter()
        out = exe(batch)
        jax.block_until_ready(out)
        mjx_s = time.perf_counter() - t0
        n = b * steps
        rows.append(
            dict(
                task=task,
                batch=b,
                steps=steps,
                mjx_compile_s=round(comp, 2),
                mjx_steps_per_s=round(n / mjx_s),
                rollout_threads=threads,
                rollout_steps_per_s=round(n / cpu_s),
                mjx_over_rollout=round(cpu_s / mjx_s, 3),
                mjx_finite=bool(np.isfinite(np.asarray(out.qpos)).all()),
                object_z_drift_mm=dict(
                    rollout=round(
                        1000 * float(np.abs(st[:, -1, 1 + scene.object_qpos[2]] - d.qpos[scene.object_qpos[2]]).max()),
                        2,
                    ),
                    mjx=round(
                        1000
                        * float(
                            np.abs(np.asarray(out.qpos)[:, scene.object_qpos[2]] - d.qpos[scene.object_qpos[2]]).max()
                        ),
                        2,
                    ),
                ),
            )
        )
        print(
            f"  physics {task} B={b}: MJX {rows[-1]['mjx_steps_per_s']} steps/s, rollout x{threads}"
            f" {rows[-1]['rollout_steps_per_s']} steps/s",
            file=sys.stderr,
        )
    return rows


def run_reproduce(args: argparse.Namespace) -> dict[str, Any]:
    import os

    import jax

    from mjx_scenes.cpu_sim import CpuSim
    from record.dataset import Dataset

    from .reproduce import cpu_policy_step, cpu_reproduction, load_policy, policy_arrays
    from .run import EvalConfig, eval_scene, reproduction_for, run_batches, spawns, start_windows
    from .sweep import parse_run

    run = parse_run(args.workdir, args.data)
    policy = load_policy(run.workdir, run.data)
    cfg = EvalConfig(**solver_overrides(args))
    scene = eval_scene(Dataset(run.data).manifest.task, args.hand or Dataset(run.data).manifest.hand, cfg)
    test = json.loads((Path(run.workdir) / "summary.json").read_text())["test_demos"]
    wins, _ = start_windows(run.data, test, policy.convention)
    repro = reproduction_for(scene, policy, args.horizon)
    arrays = policy_arrays(policy)
    cores = os.cpu_count() or 1
    steps_per_repro = args.horizon * scene.control_period_steps
    res: dict[str, Any] = dict(
        benchmark="reproduce",
        task=scene.task.name,
        workdir=run.workdir,
        horizon=args.horizon,
        physics_steps_per_reproduction=steps_per_repro,
        host_cores=cores,
        wrist_max_speed=cfg.wrist_max_speed,
        wrist_max_turn_deg=cfg.wrist_max_turn_deg,
        timestep=scene.config.timestep,
        solver_iterations=scene.config.iterations,
        ls_iterations=scene.config.ls_iterations,
        machine=dict(
            platform=platform.platform(),
            jax=jax.__version__,
            backend=jax.default_backend(),
            devices=[str(d) for d in jax.devices()],
        ),
        mjx=[],
        cpu=None,
        full=None,
        physics=[],
        complete=False,
    )

    def save() -> None:
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(res, indent=2))

    for b in [int(x) for x in args.batch.split(",")]:
        pos, quat = spawns(scene, EvalConfig(n=b, seed=args.seed))
        st = np.arange(b) % len(wins)
        first = run_batches(repro, arrays, pos, quat, wins[st], b, progress=False)  # compile + warm
        r = run_batches(repro, arrays, pos, quat, wins[st], b, progress=False)
        run_s = float(r["run_s"])
        res["mjx"].append(
            dict(
                batch=b,
                compile_s=round(float(first["compile_s"]), 2),
                run_s=round(run_s, 3),
                reproductions_per_s=round(b / run_s, 2),
                env_steps_per_s=round(b * steps_per_repro / run_s),
                success_rate=round(float(np.mean(r["success"])), 4),
            )
        )
        print(f"  reproduce B={b}: {res['mjx'][-1]['reproductions_per_s']} reproductions/s", file=sys.stderr)
        save()
    if args.full:
        b = max(int(x) for x in args.batch.split(","))
        pos, quat = spawns(scene, EvalConfig(n=args.full, seed=args.seed))
        st = np.arange(args.full) % len(wins)
        r = run_batches(repro, arrays, pos, quat, wins[st], b, progress=False)
        res["full"] = dict(
            n=args.full,
            batch=b,
            run_s=round(float(r["run_s"]), 2),
            reproductions_per_s=round(args.full / float(r["run_s"]), 2),
        )
        save()
    if args.cpu_envs:
        sim = CpuSim(scene)
        act = cpu_policy_step(policy)
        pos, quat = spawns(scene, EvalConfig(n=args.cpu_envs + 1, seed=args.seed))
        cpu_reproduction(sim, policy, pos[0].astype(float), quat[0].astype(float), wins[0], 2, act, arrays)  # compile
        t0 = time.perf_counter()
        for i in range(args.cpu_envs):
            cpu_reproduction(
                sim, policy, pos[i].astype(float), quat[i].astype(float), wins[i % len(wins)], args.horizon, act, arrays
            )
        sec = time.perf_counter() - t0
        per_core = args.cpu_envs / sec
        res["cpu"] = dict(
            envs=args.cpu_envs,
            seconds=round(sec, 2),
            reproductions_per_s_one_core=round(per_core, 4),
            env_steps_per_s_one_core=round(per_core * steps_per_repro),
            reproductions_per_s_all_cores_ideal=round(per_core * cores, 3),
        )
        best = max((r["reproductions_per_s"] for r in res["mjx"]), default=0.0)
        res["mjx_over_cpu_all_cores"] = round(best / (per_core * cores), 2)
        res["mjx_over_cpu_one_core"] = round(best / per_core, 2)
        save()
    if args.physics_batch:
        res["physics"] = bench_physics(
            scene.task.name,
            scene.hand.name,
            [int(x) for x in args.physics_batch.split(",")],
            args.physics_steps,
            args.threads or cores,
            scene.config,
        )
    res["complete"] = True
    save()
    return res


def format_reproduce(r: dict[str, Any]) -> str:
    m = r["machine"]
    lines = [
        f"{r['task']}: closed-loop reproductions of {r['horizon']} control steps ({r['physics_steps_per_reproduction']}"
        f" physics steps each); jax {m['jax']} on {m['backend']} ({len(m['devices'])} device(s)), {r['host_cores']} host cores",
        f"  {'MJX batch':>10s}{'compile s':>11s}{'run s':>9s}{'repro/s':>10s}{'env-steps/s':>13s}{'success':>9s}",
    ]
    for row in r["mjx"]:
        lines.append(
            f"  {row['batch']:>10d}{row['compile_s'] or 0:>11.1f}{row['run_s']:>9.2f}{row['reproductions_per_s']:>10.1f}"
            f"{row['env_steps_per_s']:>13d}{100 * row['success_rate']:>8.1f}%"
        )
    if r["full"]:
        f = r["full"]
        lines.append(
            f"  {f['n']} reproductions in chunks of {f['batch']}: {f['run_s']} s ({f['reproductions_per_s']} /s)"
        )
    if r["cpu"]:
        c = r["cpu"]
        lines.append(
            f"  CPU MuJoCo reference: {c['reproductions_per_s_one_core']} reproductions/s on one core"
            f" ({c['env_steps_per_s_one_core']} env-steps/s), x{r['host_cores']} cores ideal"
            f" {c['reproductions_per_s_all_cores_ideal']}/s; MJX best / all cores = {r['mjx_over_cpu_all_cores']}x"
        )
    for row in r["physics"]:
        lines.append(
            f"  physics alone B={row['batch']}: MJX {row['mjx_steps_per_s']} steps/s vs mujoco.rollout"
            f" x{row['rollout_threads']} threads {row['rollout_steps_per_s']} steps/s = {row['mjx_over_rollout']}x"
        )
    return "\n".join(lines)


def format_grasp_quality(r: dict[str, Any]) -> str:
    return "\n".join(
        f"{x['task']:14s} {x['grasps']} grasps from {x['contact_sets']} contact sets ({x['mean_contacts']} contacts):"
        f" qhull {x['qhull_s_per_10k']} s / 10k, LP {x['lp_s_per_10k']} s / 10k; closure {x['closure_qhull']} vs"
        f" {x['closure_lp']}"
        for x in r["rows"]
    )


def run_grasp_quality(args: argparse.Namespace) -> dict[str, Any]:
    """Time per 10,000 grasps: real contact sets (a dataset's demos replayed to the grasp), cycled to
    `count` grasps, judged by Qhull (closure, epsilon, volume) and by the LP cross-check."""
    from .grasp_contacts import dataset_grasp_quality
    from .grasp_quality import grasp_closure, lp_closure, primitive_wrenches

    rows = []
    for data in args.data:
        r = dataset_grasp_quality(data, demos=list(range(args.demos)), progress=False, keep_contacts=True)
        sets = [c for c in r["contacts"] if len(c[0])]
        if not sets:
            raise ValueError(f"{data}: no demo of the first {args.demos} has contacts at its grasp")
        t0 = time.perf_counter()
        closed = sum(
            grasp_closure(p, n, np.zeros(3), torque_scale=r["torque_scale"]).force_closure
            for p, n in (sets[i % len(sets)] for i in range(args.count))
        )
        hull_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        lp = sum(
            lp_closure(primitive_wrenches(p, n, np.zeros(3), torque_scale=r["torque_scale"]))
            for p, n in (sets[i % len(sets)] for i in range(args.count))
        )
        lp_s = time.perf_counter() - t0
        rows.append(
            dict(
                data=data,
                task=r["task"],
                contact_sets=len(sets),
                grasps=args.count,
                mean_contacts=round(float(np.mean([len(c[0]) for c in sets])), 2),
                qhull_s_per_10k=round(1e4 * hull_s / args.count, 2),
                lp_s_per_10k=round(1e4 * lp_s / args.count, 2),
                closure_qhull=closed,
                closure_lp=lp,
            )
        )
        print(
            f"  {r['task']}: {rows[-1]['qhull_s_per_10k']} s per 10k (qhull), {rows[-1]['lp_s_per_10k']} s (LP)",
            file=sys.stderr,
        )
    res = dict(benchmark="grasp-quality", machine=platform.platform(), rows=rows)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=2))
    return res


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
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
    rp = sub.add_parser("reproduce", help="closed-loop reproductions/s (MJX vs CPU MuJoCo), physics alone")
    rp.add_argument("--workdir", required=True, help="a trained pair (python -m train)")
    rp.add_argument("--data", default=None)
    rp.add_argument("--hand", default=None)
    rp.add_argument("--batch", default="64", help="comma-separated MJX batch sizes")
    rp.add_argument("--horizon", type=int, default=100)
    rp.add_argument("--full", type=int, default=0, help="also N reproductions in chunks of the largest batch")
    rp.add_argument("--cpu-envs", type=int, default=2, help="CPU MuJoCo reference reproductions to time")
    rp.add_argument("--physics-batch", default="", help="comma-separated batch sizes for physics alone")
    rp.add_argument("--physics-steps", type=int, default=100)
    rp.add_argument("--threads", type=int, default=0, help="mujoco.rollout threads (default: every core)")
    rp.add_argument("--seed", type=int, default=0)
    physics_flags(rp)
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--out", default=None)
    gq = sub.add_parser("grasp-quality", help="time per 10,000 grasps (Qhull and LP) on real contact sets")
    gq.add_argument("data", nargs="+", help="dataset folders (replayed to the grasp for their contacts)")
    gq.add_argument("--demos", type=int, default=50)
    gq.add_argument("--count", type=int, default=10000)
    gq.add_argument("--json", action="store_true")
    gq.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.command in ("grasp-quality", "reproduce"):
        run, fmt = (
            (run_grasp_quality, format_grasp_quality)
            if args.command == "grasp-quality"
            else (run_reproduce, format_reproduce)
        )
        try:
            result = run(args)
        except (ValueError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(json.dumps(result, indent=2) if args.json else fmt(result))
        return 0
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

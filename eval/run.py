"""`python -m eval reproduce`: N closed-loop reproductions of a trained pair, in MJX chunks of B, with
per-env records (parquet) and a summary (success with a 95 % Wilson interval, outcomes)."""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_scenes.scene import make_scene
from mjx_scenes.spawn import sample_spawn
from record.dataset import Dataset
from record.iteration import iteration
from train.data import WINDOW

from .metrics import wilson
from .reproduce import BatchedReproduction, Policy, load_policy, outcome


@dataclass(frozen=True)
class EvalConfig:
    n: int = 64  # reproductions
    batch: int = 64  # envs per jitted chunk
    horizon: int = 100  # control steps (20 s at 5 Hz)
    yaw_deg: float = 0.0  # spawn yaw range ±
    pos_range: float | None = None  # spawn position range ± (default: the task's 0.1 m)
    seed: int = 0


_REPROS: dict[tuple, BatchedReproduction] = {}


def start_windows(data: str, names: list[str], convention: str) -> tuple[np.ndarray, list[str]]:
    """The first 10 iterations of each held-out demo (reach rows), the thesis' reproduction starts."""
    ds = Dataset(data)
    frames = ds.manifest.provenance.get("unity_frames")
    wins, used = [], []
    for name in names:
        d = ds.load(name)
        it = iteration(d, convention, frames)
        if (d.grasp_row < 0 or d.grasp_row > WINDOW) and len(it) >= WINDOW:
            wins.append(it[:WINDOW])
            used.append(name)
    if not wins:
        raise ValueError(f"{data}: none of the {len(names)} test demos has {WINDOW} reach rows to start from")
    return np.stack(wins).astype(np.float32), used


def evaluate(workdir: str, data: str, cfg: EvalConfig, out: str | None = None, progress: bool = True,
             hand: str | None = None, cpu_reference: int = 0) -> dict[str, Any]:
    """cpu_reference: also run the first k spawns in CPU MuJoCo (same policy code) and compare outcomes."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    summary_path = Path(workdir) / "summary.json"
    test_names = json.loads(summary_path.read_text())["test_demos"]
    policy: Policy = load_policy(workdir, data)
    ds = Dataset(data)
    scene = make_scene(ds.manifest.task, hand or ds.manifest.hand)
    wins, used = start_windows(data, test_names, policy.convention)
    pos, quat = sample_spawn(jax.random.PRNGKey(cfg.seed), scene.task, cfg.n, cfg.yaw_deg, cfg.pos_range)
    pos, quat = np.asarray(pos, np.float32), np.asarray(quat, np.float32)
    starts = np.arange(cfg.n) % len(wins)
    key = (str(Path(workdir).resolve()), scene.task.name, scene.hand.name, cfg.horizon)
    if key not in _REPROS:  # one jitted program per trained pair, scene and horizon in this process
        _REPROS[key] = BatchedReproduction(scene, policy, cfg.horizon)
    repro = _REPROS[key]
    records: list[dict[str, Any]] = []
    compile_s = None
    bar = tqdm(total=cfg.n, desc=f"reproduce {scene.task.name}", unit="env", disable=not progress)
    for a in range(0, cfg.n, cfg.batch):
        idx = np.arange(a, min(cfg.n, a + cfg.batch))
        pad = np.resize(idx, cfg.batch)  # every chunk has the compiled size
        tc = time.perf_counter()
        env, logs = repro.run(jnp.asarray(pos[pad]), jnp.asarray(quat[pad]), jnp.asarray(wins[starts[pad]]))
        goal = repro.goal(env)
        jax.block_until_ready(goal.success)
        if compile_s is None:
            compile_s = time.perf_counter() - tc
        g = jax.tree.map(np.asarray, goal)
        grasped, released = np.asarray(logs.grasped), np.asarray(logs.released)
        failed = np.asarray(env.numerical_failure)
        for j, i in enumerate(idx):
            gs = int(np.argmax(grasped[j])) if grasped[j].any() else -1
            rs = int(np.argmax(released[j])) if released[j].any() else -1
            records.append(dict(env=int(i), spawn_x=float(pos[i, 0]), spawn_y=float(pos[i, 1]),
                                spawn_yaw_deg=float(np.degrees(2 * np.arctan2(quat[i, 3], quat[i, 0]))),
                                start_demo=used[starts[i]], grasp_step=gs, release_step=rs,
                                position_error=float(g.position_error[j]), tilt_deg=float(g.tilt_deg[j]),
                                outcome=outcome(bool(g.success[j]), gs >= 0, rs >= 0, bool(g.touching_target[j]),
                                                bool(g.fell_off[j]), bool(failed[j]))))
        bar.update(len(idx))
    bar.close()
    seconds = time.perf_counter() - t0
    n_ok = sum(r["outcome"] == "success" for r in records)
    lo, hi = wilson(n_ok, len(records))
    res = dict(task=scene.task.name, hand=scene.hand.name, workdir=str(workdir), data=str(data), config=asdict(cfg),
               n=len(records), successes=n_ok, success_rate=round(n_ok / max(1, len(records)), 4),
               wilson95=[round(lo, 4), round(hi, 4)], outcomes=dict(Counter(r["outcome"] for r in records)),
               start_demos=len(used), phase_start=policy.phase_start, convention=policy.convention,
               backend=jax.default_backend(), seconds=round(seconds, 2), compile_s=round(compile_s or 0.0, 2),
               reproductions_per_s=round(len(records) / max(seconds - (compile_s or 0.0), 1e-9), 2))
    if cpu_reference:
        res["cpu_reference"] = _cpu_reference(scene, policy, pos, quat, wins[starts], records, cfg, cpu_reference)
    if out:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        import pyarrow as pa
        import pyarrow.parquet as pq

        tmp = o / ".records.parquet.tmp"
        pq.write_table(pa.Table.from_pylist(records), tmp)
        tmp.replace(o / "records.parquet")
        (o / "summary.json").write_text(json.dumps(res, indent=1))
    res["records"] = records
    return res


def _cpu_reference(scene, policy: Policy, pos, quat, wins, records, cfg: EvalConfig, k: int) -> dict[str, Any]:
    from mjx_scenes.cpu_sim import CpuSim

    from .reproduce import _predict, cpu_reproduction

    sim = CpuSim(scene)
    predict = {"reach": jax.jit(lambda w: _predict(policy.reach, w)), "manip": jax.jit(lambda w: _predict(policy.manip, w))}
    t0 = time.perf_counter()
    cpu = []
    for i in range(min(k, len(records))):
        r = cpu_reproduction(sim, policy, pos[i].astype(float), quat[i].astype(float), wins[i], cfg.horizon, predict)
        g = r["goal"]
        cpu.append(outcome(bool(g.success), r["grasp_step"] >= 0, r["release_step"] >= 0, bool(g.touching_target),
                           bool(g.fell_off), r["numerical"]))
    n = len(cpu)
    agree = sum(c == rec["outcome"] for c, rec in zip(cpu, records))
    ok = sum(c == "success" for c in cpu)
    lo, hi = wilson(ok, n)
    return dict(n=n, outcomes=cpu, agreement=round(agree / max(1, n), 4), success_rate=round(ok / max(1, n), 4),
                wilson95=[round(lo, 4), round(hi, 4)], seconds=round(time.perf_counter() - t0, 2))

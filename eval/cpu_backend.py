"""The reproductions in CPU MuJoCo, one env after another, with the same policy function as MJX.

Why a second backend: on a machine without a GPU, MJX runs every env of a chunk through XLA on the
CPU and compiles the whole horizon first (the main job's 16 envs: 73 s of compile, 221 s in all on
2 cores), while CPU MuJoCo steps one env in a few seconds with nothing to compile but the policy.
The results have the fields of `run.run_batches`, so `run.finish` writes the same records and
summary; the parity tests hold the two simulators to the same outcomes.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.scene import Scene

from .reproduce import ENV_RESULT_FIELDS, Policy, PolicyArrays, cpu_policy_step, cpu_reproduction, cpu_start


def run_cpu(
    scene: Scene,
    policy: Policy,
    arrays: PolicyArrays,
    pos: np.ndarray,
    quat: np.ndarray,
    wins: np.ndarray,
    horizon: int,
    keep_qpos: int = 0,
    progress: bool = True,
    desc: str = "reproduce (CPU MuJoCo)",
) -> dict[str, Any]:
    """All envs in CPU MuJoCo: per-env end results as arrays (run.run_batches' fields), the grasp
    contacts of each env (`snaps`), the first `keep_qpos` envs' states per control step."""
    from tqdm import tqdm

    sim, act = CpuSim(scene), cpu_policy_step(policy)
    n = len(pos)
    out: dict[str, list] = {k: [] for k in (*ENV_RESULT_FIELDS, "qpos", "snaps")}
    t0 = time.perf_counter()
    obs, carry = cpu_start(sim, policy, arrays, pos[0].astype(float), quat[0].astype(float), wins[0])
    act(arrays, carry, obs)  # the policy's one compile, timed apart from the run
    compile_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    for i in tqdm(range(n), desc=desc, unit="env", disable=not progress):
        states: list[np.ndarray] = []
        log = (lambda c, rep: states.append(sim.data.qpos.copy())) if i < keep_qpos else None  # noqa: E731
        r = cpu_reproduction(
            sim, policy, pos[i].astype(float), quat[i].astype(float), wins[i], horizon, act, arrays, on_step=log
        )
        g = r["goal"]
        for f, v in (
            ("grasp_step", r["grasp_step"]),
            ("release_step", r["release_step"]),
            ("success", bool(g.success)),
            ("position_error", float(g.position_error)),
            ("tilt_deg", float(g.tilt_deg)),
            ("touching_target", bool(g.touching_target)),
            ("fell_off", bool(g.fell_off)),
            ("numerical", bool(r["numerical"])),
            ("snaps", r["snap"]),
        ):
            out[f].append(v)
        if i < keep_qpos:  # a numerical failure stops early: its last state stands for the rest
            states += [states[-1]] * (horizon - len(states)) if states else []
            out["qpos"].append(np.stack(states))
    res: dict[str, Any] = {f: np.asarray(v) for f, v in out.items() if f not in ("qpos", "snaps")}
    res["snaps"] = out["snaps"]
    if out["qpos"]:
        res["qpos"] = np.stack(out["qpos"])
    res["snap"] = None
    res["backend"] = "cpu_mujoco"
    res["compile_s"] = np.asarray(compile_s)
    res["run_s"] = np.asarray(time.perf_counter() - t1)
    return res

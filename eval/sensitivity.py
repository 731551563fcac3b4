"""`python -m eval sensitivity`: how much one env's outcome depends on a tiny change of its spawn.

The closed loop (nets -> wrist -> contacts -> measured iteration -> nets) can amplify a micrometre into
a different grasp. Running the same spawns again, each shifted by delta in a random horizontal
direction, and counting the envs whose outcome stays the same, gives the per-env agreement that any
second simulator (CPU MuJoCo against MJX: other contact code, float64) could at best reach. It puts a
number on the parity target "per-env outcomes agree on >= 95 % of envs".
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from .metrics import wilson
from .reproduce import policy_arrays
from .run import EvalConfig, finish, prepare, run_batches


def outcome_sensitivity(
    workdir: str, data: str, cfg: EvalConfig, shifts_m: list[float], progress: bool = True, hand: str | None = None
) -> dict[str, Any]:
    t0 = time.perf_counter()
    p = prepare(workdir, data, cfg, hand)
    arrays = policy_arrays(p.policy)

    def records(pos: np.ndarray, desc: str) -> list[dict[str, Any]]:
        r = run_batches(p.repro, arrays, pos, p.quat, p.wins, cfg.batch, progress=progress, desc=desc)
        return finish(replace(p, pos=pos), r, 0.0, None)["records"]

    nominal = records(p.pos, "nominal spawns")
    angle = np.random.default_rng(cfg.seed).uniform(0.0, 2 * np.pi, cfg.n)
    direction = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], 1)
    rows = []
    for delta in shifts_m:
        pos = (p.pos.astype(np.float64) + delta * direction).astype(np.float32)
        moved = records(pos, f"spawns shifted {delta:g} m")
        same = sum(a["outcome"] == b["outcome"] for a, b in zip(nominal, moved))
        same_grasp = sum(
            (a["grasp_step"] < 0) == (b["grasp_step"] < 0) and abs(a["grasp_step"] - b["grasp_step"]) <= 1
            for a, b in zip(nominal, moved)
        )
        lo, hi = wilson(same, cfg.n)
        moved_by = np.linalg.norm(pos.astype(np.float64) - p.pos, axis=1)  # as the float32 spawns hold it
        rows.append(
            dict(
                shift_m=delta,
                moved_m=[float(moved_by.min()), float(moved_by.max())],
                agreement=round(same / cfg.n, 4),
                wilson95=[round(lo, 4), round(hi, 4)],
                grasp_step_agreement=round(same_grasp / cfg.n, 4),
                successes=sum(r["outcome"] == "success" for r in moved),
                outcomes=dict(Counter(r["outcome"] for r in moved)),
            )
        )
    return dict(
        task=p.scene.task.name,
        workdir=p.workdir,
        n=cfg.n,
        seed=cfg.seed,
        config=asdict(cfg),
        nominal=dict(
            successes=sum(r["outcome"] == "success" for r in nominal),
            outcomes=dict(Counter(r["outcome"] for r in nominal)),
        ),
        rows=rows,
        seconds=round(time.perf_counter() - t0, 2),
    )


def format_sensitivity(s: dict[str, Any]) -> str:
    lines = [
        f"{s['task']}: {s['n']} spawns (seed {s['seed']}), nominal outcomes {s['nominal']['outcomes']};"
        f" {s['seconds']} s",
        f"  {'shift m':>9s}{'same outcome':>14s}{'95 % CI':>15s}{'grasp ±1':>10s}  outcomes",
    ]
    for r in s["rows"]:
        lo, hi = r["wilson95"]
        lines.append(
            f"  {r['shift_m']:>9g}{100 * r['agreement']:>13.1f}%{f'{100 * lo:.1f}-{100 * hi:.1f}':>15s}"
            f"{100 * r['grasp_step_agreement']:>9.1f}%  {r['outcomes']}"
        )
    return "\n".join(lines)

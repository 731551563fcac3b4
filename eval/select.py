"""Rollout-based selection: among trained candidates, keep the one that does the task in closed loop.

Why: one-step error does not predict closed-loop success, and candidates that differ only in their
initialisation spread it widely (the main job's 40 demos, 64 spawns: seeds 0 / 1 / 2 gave 38 / 0 / 20
successes; `benchmarks/results/closed_loop/candidates_cpu.json`). robomimic picks its checkpoints by
rollouts for the same reason. The choice is made from the run's training (default) or validation starts,
so the test starts that report the result stay unseen; the candidates must therefore share one split
(`train.experiment.ExperimentConfig.split_seed`). The training starts are many more (the main job's 32
against 4) and, measured, rank the seeds as the test starts do (10 / 6 / 2 of 32 against 38 / 18 / 6
of 64), where 4 validation starts could not (1, 1, 0 of 16).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .flags import SELECT_STARTS
from .run import EvalConfig, evaluate


def shared_split(workdirs: list[str], starts: str) -> dict[str, list[str]]:
    """The candidates' common split (test demos and the `starts` demos); a clear error if they differ."""
    splits = []
    for wd in workdirs:
        path = Path(wd) / "summary.json"
        if not path.exists():
            raise FileNotFoundError(f"{path}: not a finished training workdir (python -m train)")
        s = json.loads(path.read_text())
        if not s.get(f"{starts}_demos"):
            raise ValueError(f"{path}: no {starts}_demos (trained before they were listed); retrain it")
        splits.append(dict(test=s["test_demos"], starts=s[f"{starts}_demos"]))
    for wd, sp in zip(workdirs[1:], splits[1:]):
        if sp != splits[0]:
            raise ValueError(f"{wd}: its split differs from {workdirs[0]}'s; candidates must share one "
                             f"(train them with the same split_seed) or one's test starts are another's training demos")
    return splits[0]


def select_by_rollout(workdirs: list[str], data: str, cfg: EvalConfig, out: str | None = None,
                      progress: bool = True) -> dict[str, Any]:
    """Each candidate reproduced from `cfg.starts` ("valid" or "train"; never "test", which reports
    the result); the ranking, best first, and the chosen workdir. Written to `out`/selection.json."""
    if not workdirs:
        raise ValueError("select: no candidates")
    if cfg.starts not in SELECT_STARTS:
        raise ValueError(f"select: starts must be one of {', '.join(SELECT_STARTS)} (the test starts report the "
                         f"result and must stay unseen), got {cfg.starts!r}")
    split = shared_split(workdirs, cfg.starts)
    rows = []
    for i, wd in enumerate(workdirs):
        ev = evaluate(wd, data, cfg, out=None if out is None else str(Path(out) / f"candidate_{i}"), progress=progress)
        err = float(np.mean([r["position_error"] for r in ev["records"]]))
        rows.append(dict(workdir=str(wd), successes=ev["successes"], n=ev["n"], success_rate=ev["success_rate"],
                         mean_position_error=round(err, 4), outcomes=ev["outcomes"], by_start=ev["by_start"],
                         seconds=ev["seconds"]))
    # successes first; among equals the smaller mean distance of the object from its goal at the end
    order = sorted(range(len(rows)), key=lambda i: (-rows[i]["successes"], rows[i]["mean_position_error"], i))
    res = dict(chosen=rows[order[0]]["workdir"], ranking=[rows[i] for i in order], starts=cfg.starts,
               start_demos=split["starts"], n=cfg.n, backend=ev["backend"], horizon=ev["config"]["horizon"])
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "selection.json").write_text(json.dumps(res, indent=1))
    return res


def format_selection(s: dict[str, Any]) -> str:
    lines = [f"rollout selection from {len(s['start_demos'])} {s['starts']} starts, {s['n']} reproductions a candidate"
             f" ({s['backend']}):"]
    for r in s["ranking"]:
        mark = "*" if r["workdir"] == s["chosen"] else " "
        lines.append(f" {mark} {r['successes']}/{r['n']} success, mean final error {r['mean_position_error']} m,"
                     f" {r['outcomes']}  {r['workdir']}")
    lines.append(f"chosen: {s['chosen']}")
    return "\n".join(lines)

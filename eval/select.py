"""Rollout-based selection: among trained candidates, keep the one that does the task in closed loop.

Why: one-step error does not predict closed-loop success, and candidates that differ only in their
initialisation spread it widely (the main job's 40 demos, 64 spawns: seeds 0 / 1 / 2 gave 38 / 0 / 20
successes; `benchmarks/results/closed_loop/candidates_cpu.json`). robomimic picks its checkpoints by
rollouts for the same reason. The choice is made from the run's training (default) or validation starts,
so the test starts that report the result stay unseen; the candidates must therefore share one split
(`train.experiment.ExperimentConfig.split_seed`). The training starts are many more (the main job's 32
against 4) and, measured, rank the seeds as the test starts do (10 / 6 / 2 of 32 against 38 / 18 / 6
of 64), where 4 validation starts could not (1, 1, 0 of 16).

`servo` also judges each candidate under other loop settings (eval.flags.servo_fields): on the thesis'
human sets the keypose servo helps some tasks and hurts others, so whether a run is servoed is chosen the
same way, from its training starts, and the chosen flags are reported for `eval reproduce`.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .flags import SELECT_STARTS, keypose_flags, servo_fields
from .run import EvalConfig, evaluate


def servo_config(cfg: EvalConfig, servo: str) -> EvalConfig:
    """`cfg` under one --servo setting (eval.flags.servo_fields)."""
    try:
        return replace(cfg, **servo_fields(servo, cfg.keypose_near, cfg.keypose_arrive))
    except ValueError as e:
        raise ValueError(f"select: {e}") from None


def servo_flags(cfg: EvalConfig) -> str:
    """The eval reproduce flags that reproduce `cfg`'s servo (its whole state, not a difference)."""
    return keypose_flags(cfg.keypose_far, cfg.keypose_near, cfg.keypose_arrive, cfg.keypose_imported)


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
            raise ValueError(
                f"{wd}: its split differs from {workdirs[0]}'s; candidates must share one "
                f"(train them with the same split_seed) or one's test starts are another's training demos"
            )
    return splits[0]


def select_by_rollout(
    workdirs: list[str],
    data: str,
    cfg: EvalConfig,
    out: str | None = None,
    progress: bool = True,
    servo: tuple[str, ...] = ("default",),
) -> dict[str, Any]:
    """Each candidate, under each `servo` setting, reproduced from `cfg.starts` ("valid" or "train";
    never "test", which reports the result); the ranking, best first, the chosen workdir and its servo
    setting (`chosen_flags`: the eval reproduce flags of its whole servo state). Written to
    `out`/selection.json; each candidate's records to `out`/candidate_<workdir index>[_<setting>]."""
    if not workdirs:
        raise ValueError("select: no candidates")
    if cfg.starts not in SELECT_STARTS:
        raise ValueError(
            f"select: starts must be one of {', '.join(SELECT_STARTS)} (the test starts report the "
            f"result and must stay unseen), got {cfg.starts!r}"
        )
    if not servo:
        raise ValueError("select: no servo setting")
    cfgs: dict[str, EvalConfig] = {}
    same: dict[str, str] = {}  # a setting that gives a config already listed is judged once
    for sv in servo:
        c = servo_config(cfg, sv)
        twin = next((k for k, v in cfgs.items() if v == c), None)
        if twin is None:
            cfgs[sv] = c
        else:
            same[sv] = twin
    if cfg.policy == "thesis" and any(c != cfg for c in cfgs.values()):
        raise ValueError(
            "select: --servo settings need the grounded loop; the thesis' loop (--policy thesis) has no servo"
        )
    split = shared_split(workdirs, cfg.starts)
    rows = []
    for wi, wd in enumerate(workdirs):
        for sv, c in cfgs.items():
            name = f"candidate_{wi}" if len(cfgs) == 1 else f"candidate_{wi}_{sv.replace(':', '_')}"
            ev = evaluate(wd, data, c, out=None if out is None else str(Path(out) / name), progress=progress)
            err = float(np.mean([r["position_error"] for r in ev["records"]]))
            rows.append(
                dict(
                    workdir=str(wd),
                    servo=sv,
                    flags=servo_flags(c),
                    folder=name,
                    successes=ev["successes"],
                    n=ev["n"],
                    success_rate=ev["success_rate"],
                    mean_position_error=round(err, 4),
                    outcomes=ev["outcomes"],
                    by_start=ev["by_start"],
                    keypose_used=ev["keypose_used"],
                    seconds=ev["seconds"],
                )
            )
    # successes first; among equals the smaller mean distance of the object from its goal at the end
    order = sorted(range(len(rows)), key=lambda i: (-rows[i]["successes"], rows[i]["mean_position_error"], i))
    best = rows[order[0]]
    res = dict(
        chosen=best["workdir"],
        chosen_servo=best["servo"],
        chosen_flags=best["flags"],
        ranking=[rows[i] for i in order],
        same_as=same,
        starts=cfg.starts,
        start_demos=split["starts"],
        n=cfg.n,
        backend=ev["backend"],
        horizon=ev["config"]["horizon"],
    )
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "selection.json").write_text(json.dumps(res, indent=1))
    return res


def format_selection(s: dict[str, Any]) -> str:
    lines = [
        f"rollout selection from {len(s['start_demos'])} {s['starts']} starts, {s['n']} reproductions a candidate"
        f" ({s['backend']}):"
    ]
    for r in s["ranking"]:
        mark = "*" if r is s["ranking"][0] else " "
        lines.append(
            f" {mark} {r['successes']}/{r['n']} success, mean final error {r['mean_position_error']} m,"
            f" {r['outcomes']}  {r['workdir']} (servo: {r.get('servo', 'default')})"
        )
    lines.append(f"chosen: {s['chosen']} {s.get('chosen_flags', '')}".rstrip())
    return "\n".join(lines)

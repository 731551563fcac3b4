"""What the hand-table scans share (tip_radius_scan.py, finger_closure_scan.py): one free replay of a set with
its hand's table entry changed in this process, the k-fold held-out choice among such replays, and the results
file keyed by hand."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np


def replay_with_hand(data: str, change: Callable[[Any], Any]) -> dict:
    """One free replay of `data` (CPU MuJoCo) with its hand's table entry replaced by `change(entry)` in this
    process only (before any scene of it is built); per_demo keeps the demos the thesis grasped in."""
    import mjx_scenes.hands as hands
    from record.dataset import Dataset
    from record.replay import replay_dataset

    name = Dataset(data).manifest.hand
    hands.HANDS[name] = change(hands.HANDS[name])
    r = replay_dataset(data, progress=False)
    per = [d for d in r["per_demo"] if d["recorded_grasp_row"] >= 0]
    return dict(
        hand=name,
        success=r["success"],
        grasp_agreement=r["grasp_agreement"],
        outcomes=r["outcomes"],
        seconds=r["seconds"],
        per_demo=[[d["demo"], bool(d["success"]), bool(d["grasp_agrees"])] for d in per],
    )


def held_out(runs: list[dict], folds: int, key: str) -> dict:
    """k-fold on the folds fit-hand and fit-geometry use (`kfold_splits`): each fold's demos scored with the
    run (named by its `key`) that succeeds most on the others; ties go to the smaller key."""
    from record.fit_geometry import kfold_splits

    succ = {r[key]: np.array([d[1] for d in r["per_demo"]]) for r in runs}
    agree = {r[key]: np.array([d[2] for d in r["per_demo"]]) for r in runs}
    n = len(runs[0]["per_demo"])
    s = a = 0
    chosen = []
    for _, train, test in kfold_splits(n, folds):
        best = max(sorted(succ), key=lambda g: succ[g][train].sum())  # max keeps the first (smaller) of a tie
        chosen.append(best)
        s += int(succ[best][test].sum())
        a += int(agree[best][test].sum())
    final = max(sorted(succ), key=lambda g: succ[g].sum())
    return dict(folds=folds, success=round(s / n, 4), grasp_agreement=round(a / n, 4), chosen=chosen, final=final)


def save_scan(out: str, data: str, runs: list[dict], ho: dict) -> dict:
    """The scan's entry (command, held-out result, every run) written under its hand in `out`, other hands kept."""
    res = dict(
        command=" ".join([Path(sys.argv[0]).name] + sys.argv[1:]),
        data=data,
        hand=runs[0]["hand"],
        held_out=ho,
        runs=runs,
    )
    path = Path(out)
    table = json.loads(path.read_text()) if path.exists() else {}
    table[runs[0]["hand"]] = res
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(table, indent=1) + "\n")
    return res

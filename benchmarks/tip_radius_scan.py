"""Fit a hand's fingertip sphere size to a set of real demonstrations by free replays (CPU MuJoCo), 5-fold
held out: the evidence behind the robot hands' `tip_radius` in mjx_scenes/hands.py.

    python benchmarks/tip_radius_scan.py DATA [--grow 0,0.002,0.003,0.004,0.006,0.008] [--folds 5]
        [--out benchmarks/results/tip_radius_scan.json]

Each growth (metres added to the table's radius, relative to the radius the table holds now) is one free replay
of every demo (`record replay`, in a process of its own, the hand table's entry replaced there). The held-out
score: each fold is replayed with the growth that succeeds most on the other folds (ties: the smaller growth).
The spheres are the hand's solid fingertips and its touch sensors at once (the grasp rule's touch is contact
with them), so a larger sphere touches sooner and also pushes sooner; a contact margin would touch sooner
alone, but MJX has no margin for the sphere-mesh pairs of the bottle, can and mug.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("JAX_PLATFORMS", "cpu")


def replay_grown(data: str, grow: float) -> dict:
    """One free replay of `data` with its hand's tip spheres `grow` m larger (this process only)."""
    import mjx_scenes.hands as hands
    from record.dataset import Dataset
    from record.replay import replay_dataset

    name = Dataset(data).manifest.hand
    h = hands.HANDS[name]
    hands.HANDS[name] = replace(h, tip_radius=h.tip_radius + grow)  # before any scene of it is built
    r = replay_dataset(data, progress=False)
    per = [d for d in r["per_demo"] if d["recorded_grasp_row"] >= 0]  # the demos the thesis grasped in
    return dict(
        hand=name,
        grow=grow,
        tip_radius=round(h.tip_radius + grow, 4),
        success=r["success"],
        grasp_agreement=r["grasp_agreement"],
        outcomes=r["outcomes"],
        seconds=r["seconds"],
        per_demo=[[d["demo"], bool(d["success"]), bool(d["grasp_agrees"])] for d in per],
    )


def held_out(runs: list[dict], folds: int, key: str = "grow") -> dict:
    """k-fold on the folds fit-hand and fit-geometry use (`kfold_splits`): each fold's demos scored with the
    run (its `key`: the growth here) that succeeds most on the others; ties go to the smaller key."""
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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data")
    p.add_argument("--grow", default="0,0.002,0.003,0.004,0.006,0.008")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "tip_radius_scan.json"))
    p.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child is not None:
        print(json.dumps(replay_grown(a.data, a.child)))
        return 0
    grows = [float(g) for g in a.grow.split(",")]
    runs = []
    for g in grows:
        out = subprocess.run(
            [sys.executable, __file__, a.data, "--child", str(g)], capture_output=True, text=True, check=True
        ).stdout
        runs.append(json.loads(out))
        r = runs[-1]
        print(
            f"{r['hand']} tip {r['tip_radius'] * 1000:.0f} mm (+{g * 1000:.0f}): success {r['success']:.3f}, "
            f"grasp ±2 {r['grasp_agreement']:.3f}, {r['outcomes']}",
            file=sys.stderr,
            flush=True,
        )
    ho = held_out(runs, a.folds)
    res = dict(
        command=" ".join([Path(sys.argv[0]).name] + sys.argv[1:]),
        data=a.data,
        hand=runs[0]["hand"],
        held_out=ho,
        runs=runs,
    )
    path = Path(a.out)
    table = json.loads(path.read_text()) if path.exists() else {}
    table[runs[0]["hand"]] = res
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(table, indent=1) + "\n")
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

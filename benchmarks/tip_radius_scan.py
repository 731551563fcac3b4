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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

from hand_scan import held_out, replay_with_hand, save_scan  # noqa: E402


def replay_grown(data: str, grow: float) -> dict:
    """One free replay of `data` with its hand's tip spheres `grow` m larger (this process only)."""
    r = replay_with_hand(data, lambda h: replace(h, tip_radius=h.tip_radius + grow))
    import mjx_scenes.hands as hands

    return dict(r, grow=grow, tip_radius=round(hands.HANDS[r["hand"]].tip_radius, 4))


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
    res = save_scan(a.out, a.data, runs, held_out(runs, a.folds, key="grow"))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

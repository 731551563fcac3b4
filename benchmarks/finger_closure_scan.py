"""Fit a hand's per-finger closing ranges to a set of real demonstrations by free replays (CPU MuJoCo), 5-fold
held out: the evidence behind a hand's `closure_scales` in mjx_scenes/hands.py.

    python benchmarks/finger_closure_scan.py DATA --scales "1,1,1,1,1;1.2,1,0.8,1,1;..." [--folds 5] [--jobs 2]
        [--out benchmarks/results/finger_closure_scan.json]

Each candidate is five factors (thumb, index, middle, ring, little) on every joint's closing range of that finger,
relative to the hand table now: a joint's angle goes from open_deg to open_deg + k (closed_deg - open_deg) as
its channels go 0 -> 1000 (the mapping's per-finger gain; issue 16's "channel gains"). Each candidate is one free
replay of every demo (`record replay`, in a process of its own, the hand table's entry replaced there). The
held-out score: each fold is replayed with the candidate that succeeds most on the other folds (ties: the one
listed first, so list the table's own 1,1,1,1,1 first). Scored by free replays, not by the kinematic touch share
fit-hand uses, because what bounds the robot hands is what the fingers do to the object before the grasp.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

from hand_scan import held_out, replay_with_hand, save_scan  # noqa: E402


def replay_scaled(data: str, scales: tuple[float, ...]) -> dict:
    """One free replay of `data` with its hand's closing ranges scaled per finger (this process only)."""
    from mjx_scenes.hands import with_closure_scales

    return dict(replay_with_hand(data, lambda h: with_closure_scales(h, scales)), scales=list(scales))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data")
    p.add_argument("--scales", default="1,1,1,1,1", help="candidates separated by ';', each 5 comma-separated factors")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--jobs", type=int, default=1, help="replays at once (one process each)")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "finger_closure_scan.json"))
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child is not None:
        print(json.dumps(replay_scaled(a.data, tuple(float(v) for v in a.child.split(",")))))
        return 0
    cands = [c.strip() for c in a.scales.split(";") if c.strip()]
    bad = [c for c in cands if len(c.split(",")) != 5]
    if bad:
        p.error(f"--scales: {bad[0]!r}: expected 5 comma-separated factors (thumb, index, middle, ring, little)")

    def one(c: str) -> dict:
        out = subprocess.run(
            [sys.executable, __file__, a.data, "--child", c], capture_output=True, text=True, check=True
        ).stdout
        r = json.loads(out)
        print(
            f"{r['hand']} scales {c}: success {r['success']:.3f}, grasp ±2 {r['grasp_agreement']:.3f}, {r['outcomes']}",
            file=sys.stderr,
            flush=True,
        )
        return r

    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        runs = list(pool.map(one, cands))
    for i, r in enumerate(runs):
        r["order"] = i  # the held-out tie-break: the candidate listed first
    ho = held_out(runs, a.folds, key="order")
    ho["chosen"] = [runs[i]["scales"] for i in ho["chosen"]]
    ho["final"] = runs[ho["final"]]["scales"]
    res = save_scan(a.out, a.data, runs, ho)
    print(json.dumps({k: v for k, v in res.items() if k != "runs"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

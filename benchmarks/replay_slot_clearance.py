"""Cube replays against the slot's clearance (issue 16: "revisit the cube slot clearance against the
release spread"). Measurement only: each run builds cube_slot with its hole widened by EXTRA m a side
(tasks._cube's clearance) in this process; the shipped geometry (mjx_scenes/tasks.py) is untouched.

    python benchmarks/replay_slot_clearance.py DATASET EXTRA [--json]    (DATASET: record import-thesis cubeFit)
Writes benchmarks/results/replay_slot_clearance/extra_<EXTRA>.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import mjx_scenes.tasks as tasks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="an imported cubeFit set (python -m record import-thesis --task cube_slot ...)")
    ap.add_argument("extra", type=float, help="m added to the hole's half-width")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data, extra = args.dataset, args.extra
    tasks.TASKS["cube_slot"] = tasks._cube(tasks.CUBE_SLOT_CLEARANCE + extra)
    from record.dataset import Dataset, DatasetError
    from record.replay import replay_dataset

    try:
        if Dataset(data).manifest.task != "cube_slot":
            ap.error(f"{data}: not a cube_slot dataset")
        r = replay_dataset(data, progress=False)
    except DatasetError as e:
        ap.exit(1, f"error: {e}\n")
    # the demos replay counts (those the thesis grasped), as its outcomes do
    pe = np.array(
        [d["position_error"] for d in r["per_demo"] if d["outcome"] == "misplaced" and d["recorded_grasp_row"] >= 0]
    )
    row = dict(
        extra_clearance_m=extra,
        hole_half_width_m=0.02 * tasks.CUBE_FIT.scale + tasks.CUBE_SLOT_CLEARANCE + extra,
        demos=r["demos"],
        success=r["success"],
        grasp_agreement=r["grasp_agreement"],
        outcomes=r["outcomes"],
        misplaced_position_error_m=dict(
            median=round(float(np.median(pe)), 4),
            p10=round(float(np.percentile(pe, 10)), 4),
            p90=round(float(np.percentile(pe, 90)), 4),
            within_goal_tol=int((pe < 0.008).sum()),
        )
        if len(pe)
        else None,
        seconds=r["seconds"],
        command=" ".join(["python"] + sys.argv),
    )
    out = Path(__file__).parent / "results" / "replay_slot_clearance" / f"extra_{extra:g}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(row, indent=1))
    if args.json:
        print(json.dumps(row, indent=1))
    else:
        m = row["misplaced_position_error_m"] or {}
        print(
            f"hole +{extra * 1000:.0f} mm a side: success {row['success']:.1%}, outcomes {row['outcomes']}, "
            f"misplaced median {m.get('median')} m from the goal ({m.get('within_goal_tol')} within 8 mm)"
        )


if __name__ == "__main__":
    main()

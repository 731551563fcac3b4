"""Cube replays against the slot's clearance (issue 16: "revisit the cube slot clearance against the
release spread"). Measurement only: each run builds cube_slot with its hole widened by EXTRA m a side
(tasks._cube's clearance) in this process; the shipped geometry (mjx_scenes/tasks.py) is untouched.

    python benchmarks/replay_slot_clearance.py DATASET EXTRA [--grasp-at rule|recorded] [--tol-follows] [--json]
        (DATASET: record import-thesis cubeFit)
--grasp-at recorded forces the grasp at the recorded row (record replay --grasp-at recorded): the releases
where the demonstrators' hands let go, without our hand's grasp in between. --tol-follows widens the goal's
position tolerance with the hole (clearance + 2 mm a side: a cube anywhere in the hole is in it); without it
the tolerance stays at the shipped 8 mm.
Writes benchmarks/results/replay_slot_clearance/extra_<EXTRA>[_recorded][_tol].json.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

import mjx_scenes.tasks as tasks
from record.replay import GRASP_AT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="an imported cubeFit set (python -m record import-thesis --task cube_slot ...)")
    ap.add_argument("extra", type=float, help="m added to the hole's half-width")
    ap.add_argument("--grasp-at", choices=GRASP_AT, default="rule")
    ap.add_argument("--tol-follows", action="store_true", help="the goal's position tolerance = clearance + 2 mm")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    data, extra = args.dataset, args.extra
    clearance = tasks.CUBE_SLOT_CLEARANCE + extra
    spec = tasks._cube(clearance)
    if args.tol_follows:
        g = spec.goal
        spec = replace(spec, goal=replace(g, pos_tol=(clearance + 0.002, clearance + 0.002, g.pos_tol[2])))
    tasks.TASKS["cube_slot"] = spec
    from record.dataset import Dataset, DatasetError
    from record.replay import replay_dataset

    try:
        if Dataset(data).manifest.task != "cube_slot":
            ap.error(f"{data}: not a cube_slot dataset")
        r = replay_dataset(data, progress=False, grasp_at=args.grasp_at)
    except DatasetError as e:
        ap.exit(1, f"error: {e}\n")
    # the demos replay counts (those the thesis grasped), as its outcomes do
    pe = np.array(
        [d["position_error"] for d in r["per_demo"] if d["outcome"] == "misplaced" and d["recorded_grasp_row"] >= 0]
    )
    tol = spec.goal.pos_tol[0]
    row = dict(
        extra_clearance_m=extra,
        clearance_m=round(clearance, 4),
        grasp_at=args.grasp_at,
        goal_pos_tol_xy_m=round(tol, 4),
        hole_half_width_m=0.02 * tasks.CUBE_FIT.scale + clearance,
        demos=r["demos"],
        success=r["success"],
        grasp_agreement=r["grasp_agreement"],
        outcomes=r["outcomes"],
        misplaced_position_error_m=dict(
            median=round(float(np.median(pe)), 4),
            p10=round(float(np.percentile(pe, 10)), 4),
            p90=round(float(np.percentile(pe, 90)), 4),
            within_goal_tol=int((pe < tol).sum()),
        )
        if len(pe)
        else None,
        seconds=r["seconds"],
        command=" ".join(["python"] + sys.argv),
    )
    tag = ("_recorded" if args.grasp_at == "recorded" else "") + ("_tol" if args.tol_follows else "")
    out = Path(__file__).parent / "results" / "replay_slot_clearance" / f"extra_{extra:g}{tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(row, indent=1))
    if args.json:
        print(json.dumps(row, indent=1))
    else:
        m = row["misplaced_position_error_m"] or {}
        print(
            f"hole +{extra * 1000:.0f} mm a side (grasp: {args.grasp_at}, goal ±{tol * 1000:.0f} mm): success "
            f"{row['success']:.1%}, outcomes {row['outcomes']}, misplaced median {m.get('median')} m from the goal "
            f"({m.get('within_goal_tol')} within the tolerance)"
        )


if __name__ == "__main__":
    main()

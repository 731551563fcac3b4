"""When did the demonstrators' objects let go? The thesis' release rule (`mjx_scenes.rules`) over the recorded
channels of every shared set, with the grip reference S0 taken at the grasp row or following the grip up while
held (`GraspRules.grip_ref_tracks_peak`), written to benchmarks/results/release_reference.json.

    python benchmarks/release_reference.py [--sections tasks,held_out,hands] [--shared ../shared/thesis-demos]
        [--work outputs/release_reference] [--out FILE]

Why it is evidence: a recording runs until the person quits, and a person quits once the object has let go
(the manip file holds the idle rows after the release, thesis-system.md §7.7). A reference that fits what
Unity did releases in (nearly) every demo, a few rows before the recording stops. The thesis files do not say
which fingers touched, so the sums are over all five fingers (as `train.data.release_row_of` reads the files)
and, for the tightest set every grasp has, over the thumb and index alone.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

FINGER_SETS = {"all_five": (1, 1, 1, 1, 1), "thumb_index": (1, 1, 0, 0, 0)}
REFERENCES = {"at_grasp": False, "peak": True}  # -> GraspRules.grip_ref_tracks_peak


def release_stats(demos: list, fingers: np.ndarray, peak: bool) -> dict:
    """For one finger set and one reference: how many grasped demos release, and how many rows before the
    recording stops they release (p10 / p50 / p90)."""
    from mjx_scenes.rules import GraspRules, first_release_row, sum_sensors

    rules = GraspRules(grip_ref_tracks_peak=peak)
    tails, never = [], 0
    for d in demos:
        g = d.grasp_row
        r = first_release_row(sum_sensors(np.asarray(d.channels, float), fingers), g, rules)
        if r < 0:
            never += 1
        else:
            tails.append(len(d) - 1 - r)
    q = np.percentile(tails, [10, 50, 90]).tolist() if tails else [None] * 3
    return dict(grasped=len(demos), released=len(tails), never_released=never, rows_before_end_p10_p50_p90=q)


def main() -> int:
    from replay_thesis import SETS

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sections", default=",".join(SETS))
    p.add_argument("--shared", default=str(REPO.parent / "shared" / "thesis-demos"))
    p.add_argument("--work", default=str(REPO / "outputs" / "release_reference"))
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "release_reference.json"))
    p.add_argument("--json", action="store_true", help="print the results as JSON too")
    args = p.parse_args()
    sections = [s for s in args.sections.split(",") if s]
    bad = [s for s in sections if s not in SETS]
    if bad:
        print(f"error: unknown section(s) {bad}; sections {list(SETS)}", file=sys.stderr)
        return 2

    from record.dataset import Dataset
    from record.import_thesis import import_thesis

    res: dict = dict(
        command="python benchmarks/release_reference.py",
        date=time.strftime("%Y-%m-%d"),
        sample_period_s=0.2,
        finger_sets=FINGER_SETS,
        sets={},
    )
    print(f"{'set':24s} {'fingers':12s} {'S0':9s} {'released':>12s} {'rows before the end p10/50/90':>30s}")
    for section in sections:
        for name, task, folder, hand, haptic in SETS[section]:
            ds_path = Path(args.work) / section / name
            if ds_path.exists():
                shutil.rmtree(ds_path)
            import_thesis(Path(args.shared) / folder, ds_path, task, hand=hand, haptic=haptic, progress=False)
            demos = [d for d in Dataset(ds_path) if d.grasp_row >= 0]
            entry = dict(section=section, folder=folder, task=task, hand=hand)
            for fname, fingers in FINGER_SETS.items():
                for ref, peak in REFERENCES.items():
                    s = release_stats(demos, np.asarray(fingers, bool), peak)
                    entry[f"{fname}/{ref}"] = s
                    q = "/".join("-" if v is None else f"{v:.0f}" for v in s["rows_before_end_p10_p50_p90"])
                    print(
                        f"{section + '/' + name:24s} {fname:12s} {ref:9s} {s['released']:5d} of {s['grasped']:4d}"
                        f" {q:>30s}",
                        flush=True,
                    )
            res["sets"][f"{section}/{name}"] = entry
    tot = {
        k: [sum(e[k][f] for e in res["sets"].values()) for f in ("released", "grasped")]
        for k in (f"{f}/{r}" for f in FINGER_SETS for r in REFERENCES)
    }
    res["total_released_of_grasped"] = tot
    print("total released of grasped: " + ", ".join(f"{k} {a} of {b}" for k, (a, b) in tot.items()))
    out = Path(args.out)
    out.write_text(json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

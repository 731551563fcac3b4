"""When does our grasp fire against the recorded one? Each replayed demo's grasp row minus the row its recording
flags, from benchmarks/replay_thesis.py's per-demo replays, written to benchmarks/results/grasp_timing.json.

    python benchmarks/grasp_timing.py [--work outputs/replay_thesis] [--sections tasks,held_out] [--modes free,pinned]
        [--out FILE]

Why: the issue's grasp target (within ±2 rows of the recording) is missed on every set, and the sign of the miss
says what to fit. Early grasps (our fingertips touch before the human's did) point at the object moved into the
hand or a hand that closes sooner; late ones (median +3 rows on the mug) at fingertips that must close further than
the human's to touch, a smaller object or a shallower curl; never grasped ones at fingertips that miss it. Beside the lag, each
set's `tip_gaps`: where our fingertips are at the recorded grasp row, the object at its spawn pose (kinematic, as
record fit-geometry scores it), as each tip sphere's distance to the object's surface (negative: inside), the
thumb's and the nearest other finger's quantiles and every finger's median. Reads
`<work>/<section>/<set>_<mode>.json` (what replay_thesis.py writes beside each imported set) and the imported set
`<work>/<section>/<set>`; a missing file is an error naming it, so run replay_thesis.py first.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from record.replay import GRASP_AGREEMENT_ROWS as WITHIN  # noqa: E402  (the replay's grasp_agrees tolerance)


def timing(per_demo: list[dict]) -> dict:
    """Counts and quantiles of grasp row - recorded grasp row over the demos the recording grasped in."""
    rec = [d for d in per_demo if d["recorded_grasp_row"] >= 0]
    lag = np.array([d["grasp_row"] - d["recorded_grasp_row"] for d in rec if d["grasp_row"] >= 0], dtype=float)
    q = (lambda p: float(np.percentile(lag, p))) if lag.size else (lambda p: None)
    return dict(
        demos=len(rec),
        never_grasped=len(rec) - int(lag.size),
        early=int(np.sum(lag < -WITHIN)),
        within=int(np.sum(np.abs(lag) <= WITHIN)),
        late=int(np.sum(lag > WITHIN)),
        lag_p10=q(10),
        lag_median=q(50),
        lag_p90=q(90),
    )


def tip_gaps(data: str) -> dict:
    """Each fingertip sphere's distance to the object's parts at the recorded grasp row (m, negative inside)."""
    from mjx_scenes.hands import FINGERS
    from mjx_scenes.scene import make_scene
    from record.dataset import Dataset
    from mjx_scenes.part_distance import object_distance
    from record.fit_geometry import tip_tracks

    parts = make_scene(Dataset(data).manifest.task).task.object_parts
    tr = tip_tracks(data)
    gaps = np.array([object_distance(t[g], parts) - tr.tip_radius for t, g in zip(tr.tips, tr.grasp_rows)])
    mm = lambda v: [round(float(x) * 1000, 1) for x in np.percentile(v, (25, 50, 75))]  # noqa: E731
    return dict(
        demos=len(gaps),
        thumb_mm_p25_50_75=mm(gaps[:, 0]),
        nearest_other_mm_p25_50_75=mm(gaps[:, 1:].min(axis=1)),
        median_mm=dict(zip(FINGERS, (round(float(v) * 1000, 1) for v in np.median(gaps, axis=0)))),
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--work", default=str(REPO / "outputs" / "replay_thesis"))
    p.add_argument("--sections", default="tasks,held_out")
    p.add_argument("--modes", default="free,pinned")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "grasp_timing.json"))
    a = p.parse_args()
    res: dict = dict(
        command=" ".join(["python", "benchmarks/grasp_timing.py"] + sys.argv[1:]),
        date=time.strftime("%Y-%m-%d"),
        note=f"lag = our grasp row - the recorded grasp row, over the demos the recording grasped in; early < -{WITHIN}, "
        f"late > +{WITHIN} rows (5 Hz)",
        sections={},
    )
    print(
        f"{'section':9} {'set':13} {'mode':6} {'demos':>5} {'never':>5} {'early':>5} {'within':>6} {'late':>5}  lag p10/50/90"
    )
    for section in [s for s in a.sections.split(",") if s]:
        folder = Path(a.work) / section
        files = sorted(folder.glob("*_free.json")) if folder.is_dir() else []
        if not files:
            print(
                f"error: {folder}: no replays (*_<mode>.json); run benchmarks/replay_thesis.py first", file=sys.stderr
            )
            return 1
        for f in files:
            name = f.name[: -len("_free.json")]
            if not (folder / name / "manifest.json").is_file():
                print(f"error: {folder / name}: no imported set beside its replays", file=sys.stderr)
                return 1
            g = tip_gaps(str(folder / name))
            entry = res["sections"].setdefault(section, {})[name] = {"tip_gaps": g}
            for mode in [m for m in a.modes.split(",") if m]:
                path = folder / f"{name}_{mode}.json"
                try:
                    per = json.loads(path.read_text())["per_demo"]
                except (OSError, ValueError, KeyError) as e:
                    print(f"error: {path}: not a replay_thesis.py per-demo replay ({e})", file=sys.stderr)
                    return 1
                t = entry[mode] = timing(per)
                print(
                    f"{section:9} {name:13} {mode:6} {t['demos']:5d} {t['never_grasped']:5d} {t['early']:5d} "
                    f"{t['within']:6d} {t['late']:5d}  {t['lag_p10']:+.0f} / {t['lag_median']:+.0f} / {t['lag_p90']:+.0f}"
                )
            print(
                f"{'':9} {'':13} tips at the recorded grasp row, mm from the object (median): thumb "
                f"{g['thumb_mm_p25_50_75'][1]:+.1f}, nearest other {g['nearest_other_mm_p25_50_75'][1]:+.1f}"
            )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Free replays against the object's mass (issue 16: the free replays of the real demos lose to the pinned ones
where our hand moves the object before the grasp). Measurement only: `record replay --object-mass`, the shipped
table untouched.

Why mass: the thesis scene's object rigidbodies are lost; the one task-object prefab recovered, the hammer, is a
1 kg rigidbody (thesis-system.md §3.1), Unity's default, and our objects' masses are our own guesses.

    python benchmarks/object_mass_scan.py DATA [DATA ...] --mass KG[,KG ...] [--pin-until-grasp] [--demos N] [--json]

Each (set, mass) writes benchmarks/results/object_mass_scan/<section>_<set>_<mode>_m<KG>.json (a file per run, so
that runs in parallel processes do not race; --out another folder) and prints one line.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from record.cli_errors import float_list, positive_int  # noqa: E402

OUT = Path(__file__).parent / "results" / "object_mass_scan"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("datasets", nargs="+", help="imported thesis sets (python -m record import-thesis ...)")
    ap.add_argument("--mass", type=float_list, required=True, help="kg, comma-separated")
    ap.add_argument("--pin-until-grasp", action="store_true")
    ap.add_argument("--demos", type=positive_int, default=None, help="the first N demos (default all)")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not all(m > 0 for m in args.mass):
        ap.error(f"--mass {args.mass}: every mass must be > 0 kg")
    from mjx_scenes.tasks import get_task
    from record.dataset import Dataset, DatasetError
    from record.replay import replay_dataset

    out = Path(args.out)
    mode = "pinned_until_grasp" if args.pin_until_grasp else "free"
    rows = []
    for data in args.datasets:
        p = Path(data).resolve()
        label = f"{p.parent.name}/{p.name}"
        try:
            ds = Dataset(data)
            demos = None if args.demos is None else list(range(min(args.demos, len(ds))))
            table = get_task(ds.manifest.task).object_mass
            for m in args.mass:
                r = replay_dataset(data, demos, progress=False, pin_until_grasp=args.pin_until_grasp, object_mass=m)
                row = dict(
                    set=label,
                    task=ds.manifest.task,
                    mode=mode,
                    object_mass=m,
                    table_mass=table,
                    demos=r["demos"],
                    success=r["success"],
                    grasp_agreement=r["grasp_agreement"],
                    outcomes=r["outcomes"],
                    seconds=r["seconds"],
                    command=f"python benchmarks/object_mass_scan.py {data} --mass {m:g}"
                    + (" --pin-until-grasp" if args.pin_until_grasp else "")
                    + (f" --demos {args.demos}" if args.demos else ""),
                )
                out.mkdir(parents=True, exist_ok=True)
                (out / f"{label.replace('/', '_')}_{mode}_m{m:g}.json").write_text(json.dumps(row, indent=1))
                rows.append(row)
                if not args.json:
                    print(
                        f"{label} {mode}, object {m:g} kg (table {table:g}): success {row['success']:.1%}, "
                        f"grasp ±2 {row['grasp_agreement']:.1%}, outcomes {row['outcomes']}",
                        flush=True,
                    )
        except DatasetError as e:
            ap.exit(1, f"error: {e}\n")
    if args.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

"""Pack trained runs with their held-out demos into one tar in `benchmarks/closed_loop_gpu.sh`'s layout
(`run/<name>/<variant>/`, `data/<name>/` holding the manifest and the test demos only), for a GPU call
that only evaluates: the nets are trained here and the call carries ~1 MB a run.

    python benchmarks/pack_gpu_carry.py --run hammer_shelf=RUN@DATA [--run NAME=RUN@DATA ...]
        [--variant small200] [--out .gpu_carry/cl.tar]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tarfile
import tempfile
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="NAME=RUN@DATA")
    p.add_argument("--variant", default="small200", help="the run's folder name under run/<name>/")
    p.add_argument("--out", default=".gpu_carry/cl.tar")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        w = Path(tmp)
        for spec in args.run:
            name, sep, rest = spec.partition("=")
            run, at, data = rest.partition("@")
            if not (sep and at and name):
                p.error(f"--run {spec!r}: expected NAME=RUN@DATA")
            run, data = Path(run), Path(data)
            summary = run / "summary.json"
            if not summary.exists() or not (data / "manifest.json").exists():
                print(f"error: {summary if not summary.exists() else data / 'manifest.json'}: missing", file=sys.stderr)
                return 1
            dst = w / "run" / name / args.variant
            shutil.copytree(run, dst, ignore=shutil.ignore_patterns("tensorboard", "last"))  # best checkpoints only
            test = set(json.loads(summary.read_text())["test_demos"])
            demos = w / "data" / name / "demos"
            demos.mkdir(parents=True)
            shutil.copy(data / "manifest.json", demos.parent / "manifest.json")  # same fingerprint as trained on
            for d in sorted((data / "demos").glob("*.npz")):
                if d.stem in test:
                    shutil.copy(d, demos / d.name)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with tarfile.open(out, "w") as tf:
            for part in sorted(w.iterdir()):
                tf.add(part, arcname=part.name)
    print(f"{out}: {out.stat().st_size / 1e6:.1f} MB, {len(args.run)} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

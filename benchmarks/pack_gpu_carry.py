"""Pack trained runs with their held-out demos into one tar in `benchmarks/closed_loop_gpu.sh`'s layout
(`run/<name>/<variant>/`, `data/<name>/` holding the manifest and the test demos only), for a GPU call
that only evaluates: the nets are trained here and the call carries ~1 MB a run.

    python benchmarks/pack_gpu_carry.py --run hammer_shelf=RUN@DATA [--run NAME[/VARIANT]=RUN@DATA ...]
        [--variant small200] [--out .gpu_carry/cl.tar]

Each run must have been trained on DATA (its config.json's data fingerprint), and every held-out demo it
names must be in DATA: both are checked here, not found out on the GPU.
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
    p.add_argument("--run", action="append", required=True, metavar="NAME[/VARIANT]=RUN@DATA")
    p.add_argument("--variant", default="small200", help="the run's folder name under run/<name>/")
    p.add_argument("--out", default=".gpu_carry/cl.tar")
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from record.dataset import Dataset, DatasetError
    from train.data import fingerprint

    names = [s.partition("=")[0].split("/")[0] for s in args.run]
    if len(set(names)) != len(names):
        p.error(f"--run: a NAME twice in {names}")
    with tempfile.TemporaryDirectory() as tmp:
        w = Path(tmp)
        for spec in args.run:
            key, sep, rest = spec.partition("=")
            run, at, data = rest.partition("@")
            name, _, variant = key.partition("/")
            if not (sep and at and name):
                p.error(f"--run {spec!r}: expected NAME[/VARIANT]=RUN@DATA")
            run, data = Path(run), Path(data)
            summary, manifest = run / "summary.json", data / "manifest.json"
            for f in (summary, run / "config.json", manifest):
                if not f.exists():
                    print(f"error: {f}: missing", file=sys.stderr)
                    return 1
            trained_on = json.loads((run / "config.json").read_text()).get("data_fingerprint")
            if trained_on != fingerprint(data):
                print(f"error: {run}: trained on other data than {data} (fingerprint {trained_on})", file=sys.stderr)
                return 1
            try:
                files = {e["name"]: e["file"] for e in Dataset(data).manifest.demos}
            except DatasetError as e:
                print(f"error: {e}", file=sys.stderr)
                return 1
            test = json.loads(summary.read_text())["test_demos"]
            lost = [t for t in test if t not in files or not (data / files[t]).exists()]
            if lost:
                print(f"error: {data}: held-out demos of {run} missing: {lost[:3]}", file=sys.stderr)
                return 1
            dst = w / "run" / name / (variant or args.variant)
            for sub in ("checkpoints",):  # the best checkpoints, the model and summary files; no TensorBoard
                shutil.copytree(run / sub, dst / sub, ignore=shutil.ignore_patterns("last"))
            for f in run.glob("*.json*"):
                shutil.copy(f, dst / f.name)
            (w / "data" / name).mkdir(parents=True, exist_ok=True)
            shutil.copy(manifest, w / "data" / name / "manifest.json")  # the fingerprint the run was trained on
            for t in test:
                (w / "data" / name / files[t]).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(data / files[t], w / "data" / name / files[t])
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with tarfile.open(out, "w") as tf:
            for part in sorted(w.iterdir()):
                tf.add(part, arcname=part.name)
    print(f"{out}: {out.stat().st_size / 1e6:.1f} MB, {len(args.run)} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

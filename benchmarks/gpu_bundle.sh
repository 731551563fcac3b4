#!/usr/bin/env bash
# What the GPU runs need, small enough for the 64 MiB carry: each trained workdir with its best
# checkpoints only (outputs/gpu/tr), and each dataset as its manifest plus the held-out test demos the
# evaluator starts from (outputs/gpu/ds). gpu.sh names them with --run LABEL=WORKDIR@DATA.
set -euo pipefail
rm -rf outputs/gpu && mkdir -p outputs/gpu/tr outputs/gpu/ds
for root in outputs/tr outputs/tr200; do
  [ -d "$root" ] || continue
  (cd "$root" && find . -name summary.json -path "*/seed*/*") | while read -r s; do
    d=$(dirname "$s"); dst="outputs/gpu/tr/$(basename "$root")/$d"; mkdir -p "$dst/checkpoints"
    cp "$root/$d"/*.json "$dst/"
    for net in "$root/$d"/checkpoints/*; do mkdir -p "$dst/checkpoints/$(basename "$net")"; cp -r "$net/best" "$dst/checkpoints/$(basename "$net")/"; done
    python3 - "$root/$d/summary.json" <<'PY'
import json, shutil, sys
from pathlib import Path
s = json.load(open(sys.argv[1]))
src = Path(s["data"]); dst = Path("outputs/gpu/ds") / src.parent.name / src.name
(dst / "demos").mkdir(parents=True, exist_ok=True)
shutil.copy(src / "manifest.json", dst / "manifest.json")
files = {d["name"]: d["file"] for d in json.load(open(src / "manifest.json"))["demos"]}
for name in s["test_demos"]:
    shutil.copy(src / files[name], dst / files[name])
PY
  done
done
du -sh outputs/gpu/tr outputs/gpu/ds

#!/usr/bin/env bash
# The trained workdirs the GPU runs need, best checkpoints only (the carry limit is 64 MiB).
set -euo pipefail
rm -rf outputs/gpu/tr && mkdir -p outputs/gpu/tr
(cd outputs/tr && find . -name summary.json -path "*/seed*/*" | while read -r s; do
  d=$(dirname "$s"); mkdir -p "../gpu/tr/$d/checkpoints"
  cp "$d"/*.json "../gpu/tr/$d/"
  for net in "$d"/checkpoints/*; do mkdir -p "../gpu/tr/$net"; cp -r "$net/best" "../gpu/tr/$net/"; done
done)
du -sh outputs/gpu/tr

#!/usr/bin/env bash
# The six human sets of one haptics condition closed loop on this machine's CPUs, each pair of nets trained here and
# run at N spawns from its 20 held-out starts in CPU MuJoCo, every set at the loop chosen for its task's haptics set
# (closed_loop_gpu_call.sh's): the like-for-like comparison of the with- and without-haptics recordings.
#   HAPTIC=on|off N=128 W=outputs/closed_loop_cpu_<on|off> bash benchmarks/closed_loop_cpu_haptics.sh
# Two sets at a time; everything lands in $W (data/, run/, ev/<set>/summary.json and records.parquet, the commands'
# JSON), and done.txt lists each set's exit status as it ends.
set -u
H=${HAPTIC:-on}; N=${N:-128}; W=${W:-outputs/closed_loop_cpu_$H}; P=${PY:-.venv/bin/python}; mkdir -p "$W"
export JAX_PLATFORMS=cpu PYTHONUNBUFFERED=1
one() { t=$1; s=$2; shift 2
  $P -m record import-thesis --task $t --haptic $H -o $W/data/$s ../shared/thesis-demos/$s --json > $W/import_$s.json 2> $W/import_$s.err &&
  $P -m train --data $W/data/$s --config small --workdir $W/run/$s --json > $W/train_$s.json 2> $W/train_$s.err &&
  $P -m eval reproduce --workdir $W/run/$s --data $W/data/$s --n $N --batch $N --backend cpu "$@" --json --out $W/ev/$s > $W/eval_$s.json 2> $W/eval_$s.err
  echo "$s rc $? $(date +%T)" >> $W/done.txt; }
if [ "$H" = on ]; then S=(hammerShelf bottlePlace canDrop knifePlace mugPlace cubeFit); else S=(hammerNoHap bottleNoHap canNoHap knifeNoHap mugNoHap cubeNoHap); fi
( one hammer_shelf ${S[0]} --keypose off; one bottle_base ${S[1]} --keypose only --keypose-imported; one can_box ${S[2]} --keypose off ) &
( one knife_base ${S[3]} --keypose 0.3,0.03,0.005 --keypose-imported; one mug_base ${S[4]} --keypose only --keypose-imported
  one cube_slot ${S[5]} --keypose-imported ) &
wait
for s in "${S[@]}"; do
  $P -c "import json, sys; s = json.load(open(sys.argv[1])); print(sys.argv[2], s['successes'], '/', s['n'], s['outcomes'])" $W/ev/$s/summary.json $s 2>/dev/null || echo "$s: no result (see $W/*_$s.err)"
done

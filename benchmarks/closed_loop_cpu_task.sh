#!/usr/bin/env bash
# One task's two closed-loop rows on this machine's CPUs, for when no GPU time is left (the 23rd session's mug):
# the synthetic set (record synth -n NDEMO, nets trained with EPOCHS, the default grounded loop) and the human
# haptics set SET (../shared/thesis-demos/SET, the small preset's own epochs, its chosen loop LOOP), side by side,
# each at N spawns from its 20 held-out starts in CPU MuJoCo (eval reproduce --backend cpu).
#   TASK=mug_base SET=mugPlace LOOP="--keypose only --keypose-imported" N=128 W=/tmp/clcpu bash benchmarks/closed_loop_cpu_task.sh
# Everything lands in $W (data/, run/, ev/<name>/summary.json and records.parquet, the commands' JSON).
set -u
T=${TASK:?set TASK}; S=${SET:?set SET (a folder of ../shared/thesis-demos)}; L=${LOOP:-}; N=${N:-128}
W=${W:-outputs/closed_loop_cpu/$T}; P=${PY:-.venv/bin/python}; mkdir -p "$W"
export JAX_PLATFORMS=cpu PYTHONUNBUFFERED=1
syn() {
  $P -m record synth --task $T -n ${NDEMO:-200} --haptic on --seed 1 --workers ${WORKERS:-2} -o $W/data/${T}_syn --json > $W/synth.json 2> $W/synth.err &&
  $P -m train --data $W/data/${T}_syn --config small --set optim.max_epochs=${EPOCHS:-80} --workdir $W/run/${T}_syn --json > $W/train_syn.json 2> $W/train_syn.err &&
  $P -m eval reproduce --workdir $W/run/${T}_syn --data $W/data/${T}_syn --n $N --batch $N --backend cpu --json --out $W/ev/${T}_syn > $W/eval_syn.json 2> $W/eval_syn.err
  echo "synthetic rc $?"; }
real() {
  $P -m record import-thesis --task $T --haptic on -o $W/data/${S}_on ../shared/thesis-demos/$S --json > $W/import.json 2> $W/import.err &&
  $P -m train --data $W/data/${S}_on --config small --workdir $W/run/${S}_on --json > $W/train_real.json 2> $W/train_real.err &&
  $P -m eval reproduce --workdir $W/run/${S}_on --data $W/data/${S}_on --n $N --batch $N --backend cpu $L --json --out $W/ev/${S}_on > $W/eval_real.json 2> $W/eval_real.err
  echo "human rc $?"; }
syn & real & wait
for f in $W/eval_syn.json $W/eval_real.json; do
  $P -c "import json, sys; s = json.load(open(sys.argv[1])); print(sys.argv[1], s['successes'], '/', s['n'], s['outcomes'])" $f 2>/dev/null || echo "$f: no result (see its .err)"
done

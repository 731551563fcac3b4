#!/usr/bin/env bash
# One GPU call: the synthetic TASK (default can_box) recorded once, nets of SEEDS (default "0 1 2") trained on one
# split side by side, the seeds ranked by rollouts from their training starts (eval select, NSELECT spawns) and,
# at the same time, each seed's test row at NEVAL spawns, so the table says whether the choice was the best.
# Every stage is bounded so that the tar ($OUT/closed_loop.tar: logs, eval/select JSON, no runs or demos)
# always comes back within the 10-minute call.
: "${OUT:?set OUT (the device call sets it)}"
export W=${W:-/tmp/cl} NO_TAR=1; mkdir -p "$W"
T=${TASK:-can_box}; S=${SEEDS:-0 1 2}; N=${NEVAL:-2048}; NS=${NSELECT:-512}
V=""; for k in $S; do V="$V;s$k:--config small --set seed=$k --set split_seed=0"; done
STAGE=train TASKS=$T NDEMO=${NDEMO:-200} EPOCHS=${EPOCHS:-80} WORKERS=${WORKERS:-14} SYNTH_TIMEOUT=120 \
  TRAIN_TIMEOUT=${TRAIN_TIMEOUT:-240} KEEP_DATA=1 VARIANTS="${V#;}" timeout 380 bash benchmarks/closed_loop_gpu.sh > $W/train.log 2>&1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
args=""; for k in $S; do [ -f $W/run/$T/s$k/summary.json ] && args="$args --workdir $W/run/$T/s$k"; done
ET=${EVAL_TIMEOUT:-200}
timeout $ET python3 -m eval select --starts train $args --n $NS --batch $NS ${EVAL_ARGS:-} --json --out $W/sel/$T > $W/select_$T.json 2> $W/select_$T.err &
for k in $S; do [ -f $W/run/$T/s$k/summary.json ] || continue
  timeout $ET python3 -m eval reproduce --workdir $W/run/$T/s$k --data $W/data/$T --n $N --batch $N ${EVAL_ARGS:-} --json \
    --out $W/ev/$T/s${k}_key > $W/eval_${T}_s${k}_key.json 2> $W/eval_${T}_s${k}_key.err &
done; wait
nvidia-smi --query-gpu=name,memory.total --format=csv > $W/gpu.txt 2>&1
(cd "$W" && tar -cf "$OUT/closed_loop.tar" --exclude=./run --exclude=./data .)
grep -h "done\|synth_" $W/train.log | tail -5
python3 -c "import json; s=json.load(open('$W/select_$T.json')); print('select', [(r['workdir'].split('/')[-1], r['successes'], r['n']) for r in s['ranking']])" 2>&1 | tail -1
for f in $W/eval_*.json; do python3 -c "
import json; s=json.load(open('$f')); print('$f'.split('/')[-1], s['successes'], '/', s['n'], s['outcomes'], 'run_s', s['run_s'], 'compile_s', s['compile_s'])" 2>&1 | tail -1; done
for f in $W/*.err; do grep -v "warp\|it/s\|env/s\|epoch" $f | tail -2; done 2>/dev/null | tail -12

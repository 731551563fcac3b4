#!/usr/bin/env bash
# One GPU eval call (carry .whl and .gpu_carry/cl.tar, the runs of closed_loop_gpu.sh's train stage or of
# benchmarks/pack_gpu_carry.py): the six 200-demo synthetic runs on the default grounded loop, and the six human
# haptics sets each at the loop chosen for it from its training starts (README, closed-loop results: the
# 16th session's rows), all at NEVAL spawns. Every stage is bounded so that a tar always comes back.
#   PART=syn|real|all (default all)   NEVAL=2048   the run names: TASKS (synthetic) and the *_on names below
: "${OUT:?set OUT (the device call sets it)}"
export W=${W:-/tmp/cl} NO_TAR=1; mkdir -p "$W"
rm -f "$W"/log[1-5].txt  # a warm machine's earlier call must not be read or packed as this one's
N=${NEVAL:-2048}; T=${EVAL_TIMEOUT:-400}; TB=${STAGE_TIMEOUT:-420}
ev() { STAGE=eval NEVAL=$N PAR=${PAR:-6} ONLY="$1" EVARIANTS="$2" EVAL_TIMEOUT=$T timeout $TB bash benchmarks/closed_loop_gpu.sh; }
if [ "${PART:-all}" != real ]; then
  ev "${TASKS:-hammer_shelf bottle_base can_box knife_base mug_base cube_slot}" "key:" > $W/log1.txt 2>&1
fi
if [ "${PART:-all}" != syn ]; then
  # the loops chosen from the training starts (eval select; cpu_real_release_128/<task>/selection.json)
  ( ev "hammerShelf_on canDrop_on" "off:--keypose off" > $W/log2.txt 2>&1 ) &
  ( ev "bottlePlace_on mugPlace_on" "only:--keypose only --keypose-imported" > $W/log3.txt 2>&1 ) &
  ( ev "knifePlace_on" "s30:--keypose 0.3,0.03,0.005 --keypose-imported" > $W/log4.txt 2>&1 ) &
  ( ev "cubeFit_on" "s20:--keypose-imported" > $W/log5.txt 2>&1 ) &
  wait
fi
nvidia-smi --query-gpu=name,memory.total --format=csv > $W/gpu.txt 2>&1
(cd "$W" && tar -cf "$OUT/closed_loop.tar" --exclude=./run --exclude=./data .)
grep -h "^eval_" $W/log[1-5].txt 2>/dev/null | sort -u  # each stage prints every eval in $W: once each

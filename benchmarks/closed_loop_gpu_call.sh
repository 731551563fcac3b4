#!/usr/bin/env bash
# One GPU call (carry .whl, .gpu_carry/cl.tar from benchmarks/pack_gpu_carry.py): the six 200-demo synthetic runs, then the six human haptics sets at their loop chosen from the
# training starts (eval select on CPU), all at 2,048 spawns. Every stage bounded so a tar always comes back.
: "${OUT:?set OUT (the device call sets it)}"
export W=${W:-/tmp/cl} NO_TAR=1; mkdir -p "$W"
rm -f "$W"/log[1-5].txt  # a warm machine's earlier call must not be read or packed as this one's
S=${SYN:-"hammer_shelf bottle_base can_box knife_base mug_base cube_slot"}
STAGE=eval NEVAL=${NEVAL:-2048} PAR=6 ONLY="$S" EVARIANTS="key:" EVAL_TIMEOUT=${T1:-250} timeout ${T1B:-265} bash benchmarks/closed_loop_gpu.sh > $W/log1.txt 2>&1
if [ -z "${SKIP_REAL:-}" ]; then
( STAGE=eval NEVAL=${NEVAL:-2048} PAR=3 ONLY="${NETS_ALONE:-hammerShelf canDrop cubeFit}" EVARIANTS="key:" EVAL_TIMEOUT=${T2:-130} timeout ${T2B:-160} bash benchmarks/closed_loop_gpu.sh > $W/log2.txt 2>&1 ) &
( STAGE=eval NEVAL=${NEVAL:-2048} PAR=3 ONLY="${SERVO30:-bottlePlace knifePlace mugPlace}" EVARIANTS="s30:--keypose 0.3,0.03,0.005 --keypose-imported" EVAL_TIMEOUT=${T2:-130} timeout ${T2B:-160} bash benchmarks/closed_loop_gpu.sh > $W/log3.txt 2>&1 ) &
# the loops the 12th session's selection chose on the refitted geometry: keyposes alone, servo 20 cm
[ -n "${KEYONLY:-}" ] && ( STAGE=eval NEVAL=${NEVAL:-2048} PAR=3 ONLY="$KEYONLY" EVARIANTS="only:--keypose only --keypose-imported" EVAL_TIMEOUT=${T2:-130} timeout ${T2B:-160} bash benchmarks/closed_loop_gpu.sh > $W/log4.txt 2>&1 ) &
[ -n "${SERVO20:-}" ] && ( STAGE=eval NEVAL=${NEVAL:-2048} PAR=3 ONLY="$SERVO20" EVARIANTS="s20:--keypose-imported" EVAL_TIMEOUT=${T2:-130} timeout ${T2B:-160} bash benchmarks/closed_loop_gpu.sh > $W/log5.txt 2>&1 ) &
wait
fi
nvidia-smi --query-gpu=name,memory.total --format=csv > $W/gpu.txt 2>&1
(cd "$W" && tar -cf "$OUT/closed_loop.tar" --exclude=./run --exclude=./data .)
cat $W/log1.txt | grep -v "it/s" | tail -15; tail -n 8 $W/log2.txt $W/log3.txt $W/log4.txt $W/log5.txt 2>/dev/null || true

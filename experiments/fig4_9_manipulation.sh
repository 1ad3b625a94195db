#!/usr/bin/env bash
# Thesis Fig. 4.9, manipulation panels, on one GPU: for each (task, agent) one program of
# vanilla / ad / adae (or GRID) × SEEDS seeds; the programs run side by side. They share the GPU by time
# slices, not concurrently: on one H100, six programs took ≈ 200 s per epoch each and two took
# ≈ 65 s (bench/results/fig4_9_six_programs_gpu_2ep, chest_push_*_gpu_12ep), the same total, so
# pick PAIRS that can finish. Re-running continues every run from its last checkpoint up to
# EPOCHS (capped at the task's thesis epochs), so a long schedule can be run as back-to-back
# ≤ 10-minute calls on a warm machine:
#   EPOCHS=4 bash experiments/fig4_9_manipulation.sh runs/fig4_9    # first call
#   EPOCHS=8 bash experiments/fig4_9_manipulation.sh runs/fig4_9    # next call, same machine
# Then: python eval.py runs/fig4_9/* --panels --figure fig4_9.png [--select eta=0.75 --select tau_s=0.3]
set -euo pipefail
# PYTHON: the interpreter (default python3 from PATH; the tests pass their own)
PYTHON=${PYTHON:-python3}
OUT_DIR=${1:-runs/fig4_9}
EPOCHS=${EPOCHS:-100}
SEEDS=${SEEDS:-5}
CKPT=${CKPT:-10}   # epochs between checkpoints; a run stopped by TIMEOUT saves one anyway
EXTRA=${EXTRA:-}      # more train.py options, e.g. a tiny schedule for a smoke test
# ALSO: more grid points in each program, blocks separated by "|" (train.py --also), e.g. the
# ablations beside the variants at ≈ no extra GPU time (members are batched, the loop is
# latency-bound): ALSO="variant=ad eta=0.25,0.5,1.0|variant=adae tau_s=0.1,0.5,0.7,0.9,1.0"
# GRID: the program's own grid, NAME=V1,V2 items separated by spaces (train.py --grid, Cartesian),
# e.g. an η ablation alone: GRID="variant=ad eta=0.25,0.5,0.75,1.0"
grid=()
for g in ${GRID:-variant=vanilla,ad,adae}; do grid+=(--grid "$g"); done
also=()
IFS='|' read -ra blocks <<< "${ALSO:-}"
for b in "${blocks[@]}"; do also+=(--also "$b"); done
TIMEOUT=${TIMEOUT:-}  # seconds: each run stops, checkpoint saved, after its last epoch to end within
                      # them (train.py --time-limit, judged by the latest epoch's duration)
KILL_AFTER=${KILL_AFTER:-150}  # backstop: SIGINT KILL_AFTER s after TIMEOUT, SIGKILL 30 s later;
                               # let it cover the stop's checkpoint save (a 55-member program's
                               # ≈ 13 GB took more than 70 s on an H200 as msgpack, before the
                               # .npys checkpoints: KILL_AFTER=60 lost it)
PAIRS=${PAIRS:-"chest_push:ddpg chest_push:sac chest_pick_and_place:ddpg chest_pick_and_place:sac block_stack:ddpg block_stack:sac"}
declare -A THESIS=([chest_push]=30 [chest_pick_and_place]=50 [block_stack]=100
                  [grid_door_key_15]=30 [grid_door_key_25]=50 [grid_door_key_35]=70)
mkdir -p "$OUT_DIR"
n=$(wc -w <<< "$PAIRS")
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$("$PYTHON" -c "print(round(0.9 / $n, 3))")}
for pair in $PAIRS; do
  task=${pair%%:*}; agent=${pair##*:}
  epochs=$(( EPOCHS < THESIS[$task] ? EPOCHS : THESIS[$task] ))
  run="$OUT_DIR/$task-$agent"
  resume=()
  if [[ -f "$run/checkpoint.npys" || -f "$run/checkpoint.msgpack" ]]; then resume=(--resume)
  elif [[ -d "$run" ]]; then rm -rf "$run"; fi   # killed before its first checkpoint: start over
  ${TIMEOUT:+timeout -k 30 --signal=INT $((TIMEOUT + KILL_AFTER))} "$PYTHON" train.py a2 --task "$task" \
    --agent "$agent" "${grid[@]}" --seeds "$SEEDS" --epochs "$epochs" \
    --checkpoint-every "$CKPT" --quiet --out "$run" ${TIMEOUT:+--time-limit $TIMEOUT} \
    "${also[@]}" "${resume[@]}" $EXTRA >> "$OUT_DIR/$task-$agent.log" 2>&1 &
done
fail=0
for job in $(jobs -p); do wait "$job" || fail=1; done
exit $fail

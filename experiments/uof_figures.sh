#!/usr/bin/env bash
# Thesis ch. 5 figures on one GPU: each experiment one program (seeds × grid), the programs side
# by side; re-running continues every run from its checkpoint up to EPOCHS (capped at the
# task's thesis epochs), so long schedules run as back-to-back ≤ 10-minute calls:
#   EPOCHS=20 bash experiments/uof_figures.sh runs/uof      # first call; EPOCHS=40 … next call
# Experiments (RUNS to pick some): fig5_4 (task 2, η ∈ {0, .25, .5, .75, 1} with AE, and η 0.75
# without AE: Fig. 5.4, 5.5, and the task-2 UOF curves of Fig. 5.8 and universal ones of 5.9, in
# one program), fig5_7 (task 2, separate training), fig5_8_uof1/hac1/hac2 (UOF vs HAC, tasks 1,
# 2), fig5_9_sep2/3/4 (separated high-level Qs, tasks 2–4) and uni3/uni4 (universal, tasks 3, 4),
# s5_5_4_pyramid / s5_5_4_rotation (the additional tasks of 5.5.4), uof1_rules (task 1: sampled
# goals without / with rows for trivial option segments, and the end goal only, in one
# program; README, "UOF task 1"). EXTRA="--substeps 6 --solver 2/4": the cheaper physics (on
# the 2-core CPU a task-1 epoch in ≈ 0.55× the time; README). ZERO_SHOT=1: afterwards the
# task 1 / 2 agents (fig5_8_uof1, fig5_4) are tested on RBS 1 / 2 without training (eval.py
# --test-on; RUN/test_on_uof_rbs*.json) — once, at the end of the last call.
# Programs side by side share the GPU by time slices (no gain over one after the other).
# Then e.g.: python eval.py runs/uof/fig5_4 --select ae=1 --figure fig5_4.png
#            python eval.py runs/uof/fig5_4 --select demo=0.75 --figure fig5_5.png
#            python eval.py runs/uof/fig5_8_* --panels --metric low_success --figure fig5_8_low.png
set -euo pipefail
OUT_DIR=${1:-runs/uof}
EPOCHS=${EPOCHS:-100}
SEEDS=${SEEDS:-3}
EXTRA=${EXTRA:-}
TIMEOUT=${TIMEOUT:-}  # seconds: each run stops, checkpoint saved, after its last epoch to end within
                      # them (train.py --time-limit, judged by the latest epoch's duration)
KILL_AFTER=${KILL_AFTER:-150}  # backstop: SIGINT KILL_AFTER s after TIMEOUT, SIGKILL 30 s later;
                               # let it cover the stop's checkpoint save
declare -A CMD=(
  [fig5_4]="uof --task 2 --grid demo=0,0.25,0.5,0.75,1 --also ae=0"
  [fig5_7]="uof --task 2 --mode separate --pretrain-epochs 300"
  [fig5_8_uof1]="uof --task 1" [fig5_8_hac1]="hac --task 1"
  [fig5_8_hac2]="hac --task 2"
  [fig5_9_sep2]="uof --task 2 --high separated" [fig5_9_sep3]="uof --task 3 --high separated"
  [fig5_9_uni3]="uof --task 3" [fig5_9_sep4]="uof --task 4 --high separated" [fig5_9_uni4]="uof --task 4"
  [s5_5_4_pyramid]="uof --task pyramid" [s5_5_4_rotation]="uof --task rotation"
  [uof1_rules]="uof --task 1 --grid trivial=0,1 --also sample=0"
)
declare -A THESIS=([1]=301 [2]=801 [3]=1001 [4]=1501 [pyramid]=2001 [rotation]=301)
declare -A RBS=([fig5_8_uof1]=rbs1 [fig5_4]=rbs2)
RUNS=${RUNS:-"${!CMD[*]}"}
mkdir -p "$OUT_DIR"
n=$(wc -w <<< "$RUNS")
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python -c "print(round(0.9 / $n, 3))")}
for name in $RUNS; do
  cmd=${CMD[$name]}
  task=$(sed -E 's/.*--task ([a-z0-9]+).*/\1/' <<< "$cmd")
  epochs=$(( EPOCHS < THESIS[$task] ? EPOCHS : THESIS[$task] ))
  run="$OUT_DIR/$name"
  resume=()
  if [[ -f "$run/checkpoint.npys" || -f "$run/checkpoint.msgpack" ]]; then resume=(--resume)
  elif [[ -d "$run" ]]; then rm -rf "$run"; fi
  # shellcheck disable=SC2086
  ${TIMEOUT:+timeout -k 30 --signal=INT $((TIMEOUT + KILL_AFTER))} python train.py $cmd --seeds "$SEEDS" \
    --epochs "$epochs" --checkpoint-every 1 --quiet --out "$run" ${TIMEOUT:+--time-limit $TIMEOUT} \
    "${resume[@]}" $EXTRA >> "$OUT_DIR/$name.log" 2>&1 &
done
fail=0
for job in $(jobs -p); do wait "$job" || fail=1; done
if [[ ${ZERO_SHOT:-0} == 1 ]]; then
  for name in $RUNS; do
    [[ -n ${RBS[$name]:-} && ( -f $OUT_DIR/$name/checkpoint.npys || -f $OUT_DIR/$name/checkpoint.msgpack ) ]] || continue
    python eval.py "$OUT_DIR/$name" --test-on "${RBS[$name]}" >> "$OUT_DIR/$name.log" 2>&1 || fail=1
  done
fi
exit $fail

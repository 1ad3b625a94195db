#!/usr/bin/env bash
# One ≤ 10-minute GPU call of thesis Fig. 4.9 (manipulation panels): optionally the mjx.step
# latency probe first (PROBE=1), then every run of bench/fig4_9_manipulation.sh continued for
# RUN_S seconds (each resumes from its last checkpoint: back-to-back calls on a warm machine),
# then config, metrics and logs copied to $OUT with a GPU utilisation trace.
#   OUT=$OUT PROBE=1 RUN_S=380 PAIRS="chest_pick_and_place:ddpg ..." bash bench/gpu_fig4_9_call.sh
set -uo pipefail
OUT=${OUT:-/tmp/out}
RUNS=${RUNS:-runs/fig4_9}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
if [[ ${PROBE:-0} == 1 ]]; then
  run() { label=$1; shift
    timeout 90 python bench/mjx_latency.py --batch ${PROBE_BATCH:-240} --steps 20 --label "$label" "$@" \
      2>>"$OUT/probe_stderr.txt" | tee -a "$OUT/mjx_latency.jsonl"; }
  run baseline
  run iter1_ls4 --iterations 1 --ls-iterations 4
  run iter2_ls4 --iterations 2 --ls-iterations 4
fi
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 20 > "$OUT/smi.csv" &
smi=$!
TIMEOUT=${RUN_S:-500} CKPT=${CKPT:-2} bash bench/fig4_9_manipulation.sh "$RUNS"
kill $smi
for d in "$RUNS"/*/; do
  name=$(basename "$d"); mkdir -p "$OUT/$name"
  cp "$d"/config.json "$d"/metrics.jsonl "$OUT/$name/" 2>/dev/null
done
cp "$RUNS"/*.log "$OUT/" 2>/dev/null
du -sh "$RUNS"/* .jax_cache 2>/dev/null | tee "$OUT/sizes.txt"

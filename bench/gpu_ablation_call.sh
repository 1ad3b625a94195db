#!/usr/bin/env bash
# One ≤ 10-minute GPU call: the mjx.step latency probe (PROBE=1; default solver vs 1 or 2
# iterations, 240 envs = the Fig. 4.9 programs' batch), then bench/ablations.sh for RUN_S
# seconds; metrics, configs, logs and a GPU utilisation trace to $OUT.
#   OUT=$OUT PROBE=1 RUN_S=400 ABL="grid_door_key_25:dqn:eta ..." bash bench/gpu_ablation_call.sh
set -uo pipefail
OUT=${OUT:-/tmp/out}
RUNS=${RUNS:-runs/ablations}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
if [[ ${PROBE:-0} == 1 ]]; then
  for v in "baseline|" "iter2_ls4|--iterations 2 --ls-iterations 4" "iter1_ls4|--iterations 1 --ls-iterations 4"; do
    timeout 80 python bench/mjx_latency.py --batch 240 --steps 20 --label "${v%%|*}" ${v#*|} \
      2>>"$OUT/probe_stderr.txt" | tee -a "$OUT/mjx_latency.jsonl"
  done
fi
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 20 > "$OUT/smi.csv" &
smi=$!
TIMEOUT=${RUN_S:-400} bash bench/ablations.sh "$RUNS"
kill $smi
for d in "$RUNS"/*/; do
  name=$(basename "$d"); mkdir -p "$OUT/$name"
  cp "$d"/config.json "$d"/metrics.jsonl "$OUT/$name/" 2>/dev/null
done
cp "$RUNS"/*.log "$OUT/" 2>/dev/null
for f in "$RUNS"/*.log; do echo "$f"; tail -n 2 "$f"; done

#!/usr/bin/env bash
# One ≤ 10-minute GPU call of the whole-loop benches, each under its own time limit (partial
# results are written as they come):
#   1. A2-SAC on BlockStack, 32 seeds in one program, default physics (10 × 0.004 s, 4 / 8
#      solver iterations) and --substeps 6 --solver 2/4 (one compile each, no split);
#   2. the UOF loop on task 2 for 1, 8, 32 seeds.
# Usage (device): OUT=$OUT bash bench/gpu_bench_call.sh
set -uo pipefail
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.jax_cache}
OUT=${OUT:-bench/results}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
for physics in "" "--substeps 6 --solver 2/4"; do
  # shellcheck disable=SC2086
  timeout "${T_TRAIN:-140}" python bench/train_throughput.py --seeds "${SEEDS:-32}" --cycles 2 \
    --no-split --out "$OUT" $physics 2>>"$OUT/stderr.txt" | grep -v '^wrote'
done
timeout "${T_UOF:-270}" python bench/uof_throughput.py --seeds 1,8,32 --cycles 3 --out "$OUT" \
  2>>"$OUT/stderr.txt" | grep -v '^wrote'
tail -3 "$OUT/stderr.txt"

#!/usr/bin/env bash
# One ≤ 10-minute GPU call that refreshes every throughput figure of issue 3, each part under
# its own time limit (partial results are written as they come):
#   1. per-step latency of raw mjx.step, default XLA flags vs command buffers incl. loops;
#   2. env.step vs raw mjx.step, every MJX task, 1024 / 4096 / 16384 envs;
#   3. the whole A2-SAC loop on BlockStack for 1, 8, 32, 64 seeds.
# Usage (device): OUT=$OUT bash bench/gpu_call.sh
set -uo pipefail
# a retry on the same warm machine loads the benches' compiled programs instead of compiling
# them again (train.py does this by itself); a bench's compile time then shows the load
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.jax_cache}
OUT=${OUT:-bench/results}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
for v in "baseline|" "cmdbuf_while|$CB"; do
  label=${v%%|*}; flags=${v#*|}
  XLA_FLAGS="$flags" timeout ${T_LAT:-60} python bench/mjx_latency.py --batch 512 --steps 20 --label "$label" \
    2>>"$OUT/stderr.txt" | tee -a "$OUT/mjx_latency.jsonl"
done
timeout ${T_ENV:-200} python bench/env_throughput.py --out "$OUT" 2>>"$OUT/stderr.txt" | grep -v '^wrote'
timeout ${T_TRAIN:-250} python bench/train_throughput.py --seeds 1,8,32,64 --cycles 3 --out "$OUT" 2>>"$OUT/stderr.txt" | grep -v '^wrote'
tail -3 "$OUT/stderr.txt"

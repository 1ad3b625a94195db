#!/usr/bin/env bash
# One GPU call that measures what bounds the training loop: per-control-step latency of raw
# mjx.step (BlockStack, moving mocap) under XLA/MJX settings, one process per setting (XLA reads
# its flags at start). Writes JSON lines to $OUT/mjx_latency.jsonl.
#   OUT=/tmp/out BATCH=64,512 bash bench/gpu_probe.sh
set -uo pipefail
OUT=${OUT:-bench/results}
BATCH=${BATCH:-512}
CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
run() { label=$1; flags=$2; shift 2
  XLA_FLAGS="$flags" timeout 150 python bench/mjx_latency.py --batch "$BATCH" --steps 20 --label "$label" "$@" \
    | tee -a "$OUT/mjx_latency.jsonl" || echo "{\"label\": \"$label\", \"failed\": true}" | tee -a "$OUT/mjx_latency.jsonl"; }
run baseline ""
run cmdbuf_while "$CB"
run unroll "" --unroll
run cmdbuf_while_unroll "$CB" --unroll
run iter2_ls4 "" --iterations 2 --ls-iterations 4

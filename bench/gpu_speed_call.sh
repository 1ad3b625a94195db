#!/usr/bin/env bash
# One ≤ 10-minute GPU call of loop-speed A/B tests and the seed rows (BlockStack A2-SAC, the
# thesis epoch shape, 2 cycles + test, --no-split, --substeps 6 --solver 2/4 unless said):
#   1. 32 seeds, the code as committed: a cycle's mini-batches drawn in one batched call
#      (RunConfig.presample) and the replay row search by an unrolled binary search;
#   2. 32 seeds, the loop before both: one draw per update (--no-presample) and
#      jnp.searchsorted's default rolled loop (patched in place here, restored after);
#   3. 32 seeds, solver 1 / 4 iterations (no solver while loop);
#   4. 1, 8, 64 seeds (the seed rows);
#   5. 32 seeds, unrolled search but one draw per update (splits 1 vs 2), if time is left.
# Each program compiles once; results are written as they come; the last step gets what is left
# of BUDGET_S (560 s).
#   OUT=$OUT bash bench/gpu_speed_call.sh
set -uo pipefail
OUT=${OUT:-bench/results}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
tt() {  # label, timeout, train_throughput args
  local label=$1 t=$2; shift 2
  mkdir -p "$OUT/$label"
  timeout "$t" python bench/train_throughput.py --cycles 2 --no-split --out "$OUT/$label" "$@" \
    2>>"$OUT/stderr.txt" | grep -v '^wrote' | sed "s/^/$label /"
}
tt committed 150 --seeds 32 --substeps 6 --solver 2/4
sed -i 's/, method="scan_unrolled")/)/' mjxa2/replay.py
tt before 150 --seeds 32 --substeps 6 --solver 2/4 --no-presample
sed -i 's/side="right")/side="right", method="scan_unrolled")/' mjxa2/replay.py
grep -c scan_unrolled mjxa2/replay.py
tt solver1 150 --seeds 32 --substeps 6 --solver 1/4
tt seeds $((${BUDGET_S:-560} - 100 - SECONDS)) --seeds 1,8,64 --substeps 6 --solver 2/4
tt unrolled_only $((${BUDGET_S:-560} - SECONDS)) --seeds 32 --substeps 6 --solver 2/4 --no-presample
tail -3 "$OUT/stderr.txt"

#!/usr/bin/env bash
# One ≤ 10-minute GPU call of loop-speed A/B tests and the seed rows (BlockStack A2-SAC, the
# thesis epoch shape, 2 cycles + test, --no-split, --substeps 6 --solver 2/4 unless said):
#   1. 32 seeds, the code as it is;
#   2. 32 seeds, the code of an earlier commit, checked out (git-ignored) in .before/:
#        rm -rf .before && mkdir .before && git archive BEFORE mjxa2 envs_mjx \
#          bench/train_throughput.py bench/common.py | tar -x -C .before
#      and carried with the call;
#   3. 32 seeds, solver 1 / 4 iterations (no solver while loop);
#   4. 1, 8, 64 seeds (the seed rows);
#   5. 32 seeds, one mini-batch draw per update (--no-presample), if time is left.
# Each program compiles once; results are written as they come; the last steps get what is
# left of BUDGET_S (560 s).
#   OUT=$OUT bash bench/gpu_speed_call.sh      (SMOKE=1: tiny schedules, a check of the script)
set -uo pipefail
OUT=${OUT:-bench/results}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/card.txt"
tt() {  # label, timeout, directory, train_throughput args
  local label=$1 t=$2 dir=$3; shift 3
  mkdir -p "$OUT/$label"
  (cd "$dir" && timeout "$t" python bench/train_throughput.py --cycles 2 --no-split \
    --out "$OUT/$label" ${SMOKE:+--smoke} "$@" 2>>"$OUT/stderr.txt") | grep -v '^wrote' | sed "s/^/$label /"
}
fast=(--substeps 6 --solver 2/4)
tt now 150 . --seeds 32 "${fast[@]}"
[[ -d .before ]] && tt before 150 .before --seeds 32 "${fast[@]}"
tt solver1 150 . --seeds 32 --substeps 6 --solver 1/4
tt seeds $((${BUDGET_S:-560} - 100 - SECONDS)) . --seeds 1,8,64 "${fast[@]}"
tt per_update_draws $((${BUDGET_S:-560} - SECONDS)) . --seeds 32 "${fast[@]}" --no-presample
tail -3 "$OUT/stderr.txt"

#!/usr/bin/env bash
# One ≤ 10-minute GPU call of thesis Fig. 6.6 / 6.7 (issue 5): bench/gam_tables.sh for each of
# HOOKS as its own process, side by side (one variation's compiling overlaps another's GPU
# work; HOOKS="3S,3C+" runs those two in one process, one after the other), each stopped after
# RUN_S seconds; then every variation's configs, metrics, logs and tables (one archive,
# gam.tgz, with the card's name and a GPU utilisation trace) and each recorded data set
# (grasps_<hooks>.npz) to $OUT. Stages already finished are skipped and a stopped policy stage
# resumes, so a call cut short can be repeated on the warm machine; on a fresh one, put the
# returned data sets in .gamdata/ and carry it (carry=[".whl", ".gamdata"]). THROUGHPUT="3C,4C"
# also runs bench/gam_throughput.py for those variations beside them.
# ACTIONS="hm" (passed on to bench/gam_tables.sh): only those policy stages.
#   OUT=$OUT RUN_S=480 HOOKS="2C 3C" ARGS_DATA=… ARGS_POLICY=… bash bench/gam_gpu_call.sh
set -uo pipefail
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.jax_cache}
OUT=${OUT:-/tmp/out}
RUNS=${RUNS:-runs/gam_gpu}
HOOKS=${HOOKS:-"2C 3C 4C 3C+ 3S"}
mkdir -p "$OUT" "$RUNS"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null | tee "$OUT/card.txt"
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 15 > "$OUT/smi.csv" 2>/dev/null &
smi=$!
n=$(wc -w <<< "$HOOKS"); [[ -n ${THROUGHPUT:-} ]] && n=$((n + 1))
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python -c "print(round(0.9 / $n, 3))")}
# data sets of an earlier call (its grasps_<hooks>.npz, carried in DATA_IN) replace data stages
for f in "${DATA_IN:-.gamdata}"/grasps_*.npz; do
  [[ -f $f ]] || continue
  v=$(basename "$f" .npz); v=${v#grasps_}; v=${v//plus/+}
  mkdir -p "$RUNS/$v/data"; [[ -f $RUNS/$v/data/grasps.npz ]] || cp "$f" "$RUNS/$v/data/grasps.npz"
done
t0=$(date +%s)
pids=()
for h in $HOOKS; do              # "3S,3C+": one process, one variation after the other
  HOOKS=${h//,/ } timeout -k 20 "${RUN_S:-480}" bash bench/gam_tables.sh "$RUNS" > "$RUNS/${h//,/_}.call.log" 2>&1 &
  pids+=($!)
done
if [[ -n ${THROUGHPUT:-} ]]; then
  timeout -k 20 "${RUN_S:-480}" python bench/gam_throughput.py --hooks "$THROUGHPUT" \
    --scenes "${TP_SCENES:-256}" --grasps "${TP_GRASPS:-1024}" --out "$OUT" > "$OUT/throughput.log" 2>&1 &
  pids+=($!)
fi
wait "${pids[@]}"
echo "wall $(( $(date +%s) - t0 )) s" | tee "$OUT/wall.txt"
kill $smi 2>/dev/null
# the tables of everything finished so far (this call's and earlier calls' on this machine)
done_runs=()
for r in "$RUNS"/*/{slm,hm,cm}; do [[ -f $r/policy.npys ]] && done_runs+=("$r"); done
if (( ${#done_runs[@]} )); then
  python eval.py "${done_runs[@]}" --gam --figure "$OUT/gam_gpu.png" > "$RUNS/tables.txt" 2>&1
else
  echo "no policy stage finished yet" > "$RUNS/tables.txt"
fi
cp "$RUNS/tables.txt" "$OUT/"
# ≤ 8 files come back: these go into the archive, appended so that each call's stay
for f in card.txt smi.csv wall.txt; do
  [[ -f $OUT/$f ]] && { echo "# call ending $(date -u +%FT%TZ)"; cat "$OUT/$f"; } >> "$RUNS/$f" && rm "$OUT/$f"
done
tar czf "$OUT/gam.tgz" --exclude='*.npys*' --exclude='*.msgpack*' --exclude='*.npz' "$RUNS"
# each recorded data set (≈ 1.2 kB per grasp) as its own file, so a later call can carry it
for g in "$RUNS"/*/data/grasps.npz; do
  [[ -f $g ]] && { v=$(basename "$(dirname "$(dirname "$g")")"); cp "$g" "$OUT/grasps_${v//+/plus}.npz"; }
done
cat "$RUNS/tables.txt"
for f in "$RUNS"/*/*.log; do echo "== $f"; tail -n 3 "$f" | cut -c1-300; done

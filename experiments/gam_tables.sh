#!/usr/bin/env bash
# Thesis Fig. 6.6 / 6.7 for the five task variations: per hooks, one recorded data set
# (HOOKS/data), the SLM, HM and CM policies trained and evaluated on it (HOOKS/slm|hm|cm), GAP
# and MAGF on CM's labels. ARGS_DATA / ARGS_POLICY / ARGS_GAP: train.py gam options per stage
# (sizes; the defaults are the thesis scale). Stages already done are skipped (resumable).
#   HOOKS="2C 3C" ARGS_DATA="--scenes 512" ARGS_POLICY="--steps 2e5" bash experiments/gam_tables.sh runs/gam
# Then: python eval.py runs/gam/*/slm runs/gam/*/hm runs/gam/*/cm --gam --figure gam.png
set -uo pipefail
OUT_DIR=${1:-runs/gam}
HOOKS=${HOOKS:-"2C 3C 4C 3C+ 3S"}
ACTIONS=${ACTIONS:-"slm cm hm"}      # CM (and with it GAP + MAGF) before the HM baseline
for h in $HOOKS; do
  d="$OUT_DIR/$h"
  mkdir -p "$d"
  [[ -f "$d/data/grasps.npz" ]] || python train.py gam --hooks "$h" --stage data --out "$d/data" \
    ${ARGS_DATA:-} >> "$d/data.log" 2>&1 || { echo "$h: data stage failed (see $d/data.log)"; continue; }
  for a in $ACTIONS; do
    [[ -f "$d/$a/policy.npys" ]] || python train.py gam --hooks "$h" --stage policy \
      --data "$d/data" --actions "$a" --out "$d/$a" ${ARGS_POLICY:-} >> "$d/$a.log" 2>&1 \
      || echo "$h/$a: policy stage failed (see $d/$a.log)"
    if [[ $a == cm && -f "$d/cm/policy.npys" && ! -f "$d/cm/gap.msgpack" ]]; then
      python train.py gam --hooks "$h" --stage gap --out "$d/cm" ${ARGS_GAP:-} >> "$d/cm.log" 2>&1 &&
      python train.py gam --hooks "$h" --stage filter --out "$d/cm" ${ARGS_GAP:-} >> "$d/cm.log" 2>&1 \
        || echo "$h: gap/filter failed (see $d/cm.log)"
    fi
  done
done

#!/usr/bin/env bash
# Thesis Fig. 4.5 / 4.7 / 4.8 ablations, each one vmapped program (grid × seeds), run side by
# side. Thesis 4.3.2: GridDoorKey25 with DQN, ChestPush with DDPG, BlockStack with SAC.
#   eta : variant ad,   η ∈ {0, 0.25, 0.5, 0.75, 1.0}                         (Fig. 4.5)
#   tau : variant adae, τ_S ∈ {0.1, 0.3, 0.5, 0.7, 0.9, 1.0}                 (Fig. 4.8; τ_S = 1 is
#         "without Polyak averaging" of Fig. 4.7: S is then the latest evaluation alone, Eq. 4.7)
#   SEEDS=3 EPOCHS=50 TIMEOUT=500 ABL="grid_door_key_25:dqn:eta grid_door_key_25:dqn:tau" \
#     bash experiments/ablations.sh runs/ablations
# Then: python eval.py runs/ablations/<run> --figure <png>
set -uo pipefail
OUT_DIR=${1:-runs/ablations}
SEEDS=${SEEDS:-3}
EPOCHS=${EPOCHS:-50}
TIMEOUT=${TIMEOUT:-}
EXTRA=${EXTRA:-}
ABL=${ABL:-"grid_door_key_25:dqn:eta grid_door_key_25:dqn:tau"}
declare -A THESIS=([chest_push]=30 [chest_pick_and_place]=50 [block_stack]=100
                  [grid_door_key_15]=30 [grid_door_key_25]=50 [grid_door_key_35]=70)
declare -A GRID=([eta]="--variant ad --grid eta=0,0.25,0.5,0.75,1.0"
                 [tau]="--variant adae --grid tau_s=0.1,0.3,0.5,0.7,0.9,1.0")
mkdir -p "$OUT_DIR"
n=$(wc -w <<< "$ABL")
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python -c "print(round(0.9 / $n, 3))")}
for item in $ABL; do
  IFS=: read -r task agent which <<< "$item"
  epochs=$(( EPOCHS < THESIS[$task] ? EPOCHS : THESIS[$task] ))
  run="$OUT_DIR/$task-$agent-$which"
  ${TIMEOUT:+timeout --signal=INT $TIMEOUT} python train.py a2 --task "$task" --agent "$agent" \
    ${GRID[$which]} --seeds "$SEEDS" --epochs "$epochs" --checkpoint-every 0 --quiet \
    --out "$run" $EXTRA > "$OUT_DIR/$task-$agent-$which.log" 2>&1 &
done
fail=0
for job in $(jobs -p); do wait "$job" || fail=1; done
exit $fail

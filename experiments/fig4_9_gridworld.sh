#!/usr/bin/env bash
# Thesis Fig. 4.9 (gridworld panels) on one GPU: DQN on TASK, SEEDS seeds, thesis schedule,
# vanilla / ad / adae as three programs side by side (each vmaps its seeds), then eval.py.
#   TASK=grid_door_key_25 EPOCHS=50 SEEDS=5 bash experiments/fig4_9_gridworld.sh OUT_DIR
set -euo pipefail
OUT_DIR=${1:-runs/fig4_9}
TASK=${TASK:-grid_door_key_25}
EPOCHS=${EPOCHS:-50}
SEEDS=${SEEDS:-5}
mkdir -p "$OUT_DIR"
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.3}
for v in vanilla ad adae; do
  python train.py a2 --task "$TASK" --agent dqn --variant "$v" --seeds "$SEEDS" \
    --epochs "$EPOCHS" --out "$OUT_DIR/$TASK-$v" --checkpoint-every 10 --quiet \
    > "$OUT_DIR/$TASK-$v.log" 2>&1 &
done
wait
python eval.py "$OUT_DIR/$TASK-vanilla" "$OUT_DIR/$TASK-ad" "$OUT_DIR/$TASK-adae" \
  --figure "$OUT_DIR/$TASK.png" --title "$TASK, DQN, $SEEDS seeds"

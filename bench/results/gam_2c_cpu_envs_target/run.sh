set -u
# run from the repository root: bash bench/results/gam_2c_cpu_envs_target/run.sh
R=runs/stale; mkdir -p $R
python train.py gam --hooks 2C --stage data --out $R/data --scenes 64 --chunk 32 --stab-chunk 128 > $R/data.log 2>&1 || exit 1
P="--steps 20000 --seeds 2 --buffer 20000 --warmup 500 --epsilon-steps 10000"
python train.py gam --hooks 2C --stage policy --data $R/data --actions cm --out $R/cm_envs512 $P --envs 512 --iterations 1 --target-period 200 > $R/cm_envs512.log 2>&1 &
python train.py gam --hooks 2C --stage policy --data $R/data --actions cm --out $R/cm_target1000 $P --envs 16 --iterations 25 --target-period 1000 > $R/cm_target1000.log 2>&1 &
wait

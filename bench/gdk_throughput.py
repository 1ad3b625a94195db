"""GridDoorKey throughput: raw env steps/s (vmapped, 1 … 65536 envs) and the whole A2 training
loop's env steps/s for 1 / 8 / 64 seeds in one program.

    python bench/gdk_throughput.py [--task grid_door_key_15] [--envs 1,256,4096,65536]
                                   [--seeds 1,8,64] [--epochs 1] [--out bench/results]

Writes ``gdk_throughput_<card>.json`` (a dict with the machine, the env records and the loop
records). Env rate: reset + T steps of uniformly random actions in a ``lax.scan``, timed after
compilation, best of 3. Loop rate: training env steps of one full epoch (thesis schedule:
50 cycles × 16 episodes, 640 updates per cycle, 30 test episodes per subgoal) per second of wall
time after the first (compiling) epoch; compile time reported separately.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import timed_epochs  # noqa: E402
from mjxa2.a2 import loop  # noqa: E402
from mjxa2.agents import dqn  # noqa: E402


def env_rate(env, n: int, reps: int = 3) -> float:
    T = env.episode_length

    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, n))

        def body(s, k):
            a = jax.random.randint(k, (n,), 0, env.num_actions)
            s = jax.vmap(env.step)(s, a)
            return s, s.reward.sum()

        s, r = jax.lax.scan(body, s, jax.random.split(k_act, T))
        return r.sum()

    jax.block_until_ready(run(jax.random.PRNGKey(0)))
    best = np.inf
    for i in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(run(jax.random.PRNGKey(i + 1)))
        best = min(best, time.perf_counter() - t)
    return n * T / best


def loop_rate(env, seeds: int, epochs: int, cfg: loop.RunConfig) -> dict:
    agent = dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions)
    r = timed_epochs(env, agent, cfg, seeds, epochs)
    wall, steps, first, m = r["wall_s"], r["env_steps"], r["first_s"], r["metrics"]
    return {"seeds": seeds, "epochs_timed": epochs, "env_steps": steps, "wall_s": round(wall, 3),
            "env_steps_per_s": round(steps / wall, 1),
            "updates_per_s": round(seeds * epochs * cfg.cycles * cfg.updates_per_cycle / wall, 1),
            "first_epoch_s_incl_compile": round(first, 2),
            "success_after": [round(float(x), 3) for x in np.asarray(m["success"])[:8]]}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="grid_door_key_15")
    p.add_argument("--envs", default="1,16,256,4096,65536")
    p.add_argument("--seeds", default="1,8,64")
    p.add_argument("--epochs", type=int, default=1)
    p.add_argument("--out", default=str(Path(__file__).parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny schedule (a check, not a number)")
    args = p.parse_args()
    cfg = (loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=8, buffer_capacity=4000,
                          test_episodes=4) if args.smoke else loop.RunConfig())

    env = envs_mjx.make(args.task)
    dev = jax.devices()[0]
    card = dev.device_kind.replace(" ", "_")
    result = {"task": args.task, "device": dev.device_kind, "platform": dev.platform,
              "n_devices": jax.device_count(), "jax": jax.__version__,
              "date": time.strftime("%Y-%m-%d"), "schedule": dataclasses.asdict(cfg),
              "env": [], "loop": []}
    for n in (int(x) for x in args.envs.split(",")):
        r = env_rate(env, n)
        result["env"].append({"batch": n, "env_steps_per_s": round(r, 1)})
        print(f"env  batch {n:6d}: {r:14,.0f} env steps/s", flush=True)
    for s in (int(x) for x in args.seeds.split(",")):
        r = loop_rate(env, s, args.epochs, cfg)
        result["loop"].append(r)
        print(f"loop seeds {s:3d}: {r['env_steps_per_s']:10,.0f} env steps/s, "
              f"{r['updates_per_s']:10,.0f} updates/s (first epoch incl. compile "
              f"{r['first_epoch_s_incl_compile']} s)", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"gdk_throughput_{card}.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()

"""The whole UOF loop (both levels, segment HER, GIOL, tests) or the HAC baseline on a stacking
task: env steps/s, updates/s, time split and memory for several seed counts in one program.

    python bench/uof_throughput.py [--algo uof|hac] [--task uof_task2] [--seeds 1,8,32]
                                   [--cycles 10] [--substeps 6 --solver 2/4] [--out bench/results]

Each seed count runs the thesis epoch shape (16 episodes per cycle, 40 + 40 updates per cycle,
30 + 30 test episodes) with ``--cycles`` cycles: the first call compiles, the second is timed.
Writes ``uof_throughput_<algo>_<task>_<card>[_s<substeps>_<it>-<ls>].json`` (the suffix for
``--substeps`` / ``--solver``, the cheaper physics of ``train.py uof``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from mjxa2.cli import common as cli  # noqa: E402
from mjxa2.uof import hac, framework as uof  # noqa: E402
from mjxa2.agents import ddpg, giol  # noqa: E402


def build(algo, env, cycles, smoke):
    task = uof.option_task(env)
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(tau=0.1, value_clip=(-25.0, 0.0)))
    small = dict(episodes=2, low_updates=2, high_updates=2, batch_size=8, buffer_capacity=400,
                 test_episodes=2) if smoke else {}
    steps = env.config.test_episode_length if not smoke else env.episode_length
    if algo == "hac":
        high = ddpg.make_ddpg(env.obs_size, env.goal_size, env.goal_size)
        cfg = hac.HACConfig(cycles=cycles, test_steps=steps, **small)
        return hac.vmapped(task, low, high, cfg), cfg
    high = giol.make_giol(env.obs_size, task.num_options, task.num_options)
    cfg = uof.UOFConfig(cycles=cycles, test_steps=steps, **small)
    return uof.vmapped(task, low, high, cfg), cfg


def measure(algo, env, seeds, cycles, smoke):
    (init, epoch), cfg = build(algo, env, cycles, smoke)
    hp = jax.tree.map(lambda *x: jnp.stack(x), *[uof.params() for _ in range(seeds)])
    t = time.perf_counter()
    st = init(jax.random.split(jax.random.PRNGKey(0), seeds), hp)
    st, m = epoch(st)
    jax.block_until_ready(m)
    first = time.perf_counter() - t
    s0 = int(np.sum(st.env_steps))
    t = time.perf_counter()
    st, m = epoch(st)
    jax.block_until_ready(m)
    wall = time.perf_counter() - t
    steps = int(np.sum(st.env_steps)) - s0
    dev = jax.devices()[0]
    stats = dev.memory_stats() if dev.platform == "gpu" else None
    return {"seeds": seeds, "cycles_timed": cycles, "env_steps": steps, "wall_s": round(wall, 3),
            "env_steps_per_s": round(steps / wall, 1),
            "updates_per_s": round(seeds * cycles * (cfg.low_updates + cfg.high_updates) / wall, 1),
            "first_call_s_incl_compile": round(first, 2),
            "state_gb": round(sum(x.nbytes for x in jax.tree.leaves(st)) / 2**30, 3),
            "peak_gpu_gb": round(stats["peak_bytes_in_use"] / 2**30, 3) if stats else None,
            "finite_loss": bool(np.all(np.isfinite(np.asarray(m["low_loss"]))))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", default="uof")
    p.add_argument("--task", default="uof_task2")
    p.add_argument("--seeds", default="1,8,32")
    p.add_argument("--cycles", type=int, default=10)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny schedule (a check, not a number)")
    cli.add_physics_options(p)
    a = p.parse_args(argv)
    if a.algo not in ("uof", "hac"):
        print(f"unknown --algo {a.algo!r}; valid: uof, hac", file=sys.stderr)
        return 2
    valid = [n for n in envs_mjx.names() if n.startswith("uof_")]
    if a.task not in valid:
        print(f"unknown task {a.task!r}; valid: {', '.join(valid)}", file=sys.stderr)
        return 2
    physics = cli.physics_options(a, a.task, "uof_throughput.py")
    tiny = {"episode_length": 4} if a.smoke else {}
    env = cli.make_env({"task": a.task, "physics": physics}, **tiny)
    seeds = [1] if a.smoke else [int(x) for x in a.seeds.split(",")]
    cycles = 1 if a.smoke else a.cycles
    dev = jax.devices()[0]
    card = dev.device_kind.replace(" ", "_") if dev.platform == "gpu" else "cpu"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = env.config.scene
    suffix = f"_s{sc.substeps}_{sc.iterations}-{sc.ls_iterations}" if physics else ""
    path = out / f"uof_throughput_{a.algo}_{a.task}_{card}{suffix}.json"
    result = {"algo": a.algo, "task": a.task, "device": dev.device_kind, "jax": jax.__version__,
              "date": time.strftime("%Y-%m-%d"),
              "physics": {"substeps": sc.substeps, "timestep": sc.timestep,
                          "solver": [sc.iterations, sc.ls_iterations]}, "loop": []}
    for s in seeds:
        r = measure(a.algo, env, s, cycles, a.smoke)
        result["loop"].append(r)
        print(json.dumps(r), flush=True)
        path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

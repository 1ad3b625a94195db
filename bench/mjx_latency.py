"""Latency of one control step of raw ``mjx.step`` (BlockStack model, moving mocap) at small
batches — the quantity that bounds the training loop's collection phase — under XLA/MJX
settings given on the command line (run one process per setting: XLA flags are read at start).

    XLA_FLAGS=... python bench/mjx_latency.py [--batch 16,512] [--unroll] [--iterations 4]
                                              [--ls-iterations 8] [--impl jax|warp] [--label NAME]
                                              [--solver-loop while|fixed]
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from mujoco import mjx  # noqa: E402

import envs_mjx  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("--batch", default="16,512")
p.add_argument("--unroll", action="store_true")
p.add_argument("--iterations", type=int, default=4)
p.add_argument("--ls-iterations", type=int, default=8)
p.add_argument("--steps", type=int, default=50)
p.add_argument("--label", default="baseline")
p.add_argument("--impl", default="jax", help="jax | warp (MuJoCo Warp; needs warp-lang)")
p.add_argument("--solver-loop", default="while", choices=scene.SOLVER_LOOPS,
               help="MJX's while loop or envs_mjx.gripper.fixed_solver's fixed-trip-count loop")
a = p.parse_args()
cfg = scene.SceneConfig(iterations=a.iterations, ls_iterations=a.ls_iterations, unroll=a.unroll,
                        impl=a.impl, solver_loop=a.solver_loop)
env = envs_mjx.make("block_stack", scene=cfg)
for n in (int(x) for x in a.batch.split(",")):
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    acts = jax.random.uniform(jax.random.PRNGKey(1), (a.steps, n, 4), minval=-1, maxval=1)

    @jax.jit
    def run(s, acts):
        def body(s, act):
            nxt = jax.vmap(env.step)(s, act)
            return nxt, nxt.reward.sum()
        return jax.lax.scan(body, s, acts)[1].sum()

    t0 = time.perf_counter(); jax.block_until_ready(run(s, acts)); c = time.perf_counter() - t0
    best = 1e9
    for _ in range(3):
        t0 = time.perf_counter(); jax.block_until_ready(run(s, acts)); best = min(best, time.perf_counter() - t0)
    print(json.dumps({"label": a.label, "batch": n, "ms_per_control_step": round(1e3 * best / a.steps, 3),
                      "ms_per_substep": round(1e3 * best / a.steps / cfg.substeps, 4),
                      "compile_s": round(c, 1), "impl": a.impl, "solver_loop": a.solver_loop,
                      "xla_flags": os.environ.get("XLA_FLAGS", "")}), flush=True)

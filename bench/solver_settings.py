"""Do cheaper physics settings still solve the tasks? The scripted controllers under
``SceneConfig(iterations, ls_iterations[, timestep, substeps])`` variants: solved episodes out of
N, and the CPU time of one 50-step batch (a hint of the physics cost; GPU latency is measured by
mjx_latency.py). A setting is ``IT/LS`` or ``IT/LS@DTxN`` (timestep DT s, N substeps per control
step; the default is 0.004x10 = 0.04 s). Each task keeps its own other scene settings; an episode
runs the task's test length (the UOF stacking tasks) or its episode length.

    python bench/solver_settings.py [--tasks block_stack,chest_push,chest_pick_and_place]
                                    [--settings 4/8,2/4,1/4,4/8@0.008x5] [--envs 64]
                                    [--out bench/results] [--impl jax,warp]

``--impl``: the physics implementations to run each setting under (the same scenes and
episodes; MuJoCo Warp's data sized for the batch): the scripted controllers' solved share under
both is the equivalence check of MuJoCo Warp against MJX-JAX. Overflowed episodes (dropped
contacts) count as physics faults and are reported as ``overflows``.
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
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import commit  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402


def scripted_program(env, n):
    """The jitted program ``key → (hit, fault, overflow)``: ``n`` resets and the task's scripted
    controller over an episode (its test length for the UOF stacking tasks), each a (steps, n)
    array: the final goal achieved, a physics fault, MuJoCo Warp out of room."""
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            hit = env.goal_achieved(nxt.obs["achieved_goal"], jax.vmap(env.final_goal)(nxt))
            return nxt, (hit, jax.vmap(env.physics_fault)(nxt),
                         jax.vmap(env.physics_overflow)(nxt))
        steps = getattr(env.config, "test_episode_length", env.episode_length)
        return jax.lax.scan(body, s, None, length=steps)[1]
    return jax.jit(run)


def solved(env, n, seed=0):
    """(episodes solved, with a physics fault, overflowed, the wall of one batch after the
    compiling one) of :func:`scripted_program`."""
    f = scripted_program(env, n)
    jax.block_until_ready(f(jax.random.PRNGKey(seed + 1)))
    t = time.perf_counter()
    hit, fault, over = jax.block_until_ready(f(jax.random.PRNGKey(seed)))
    wall = time.perf_counter() - t
    return (int(np.asarray(hit).any(0).sum()), int(np.asarray(fault).any(0).sum()),
            int(np.asarray(over).any(0).sum()), wall)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="block_stack,chest_push,chest_pick_and_place")
    p.add_argument("--settings", default="4/8,2/4,1/4", help="iterations/ls_iterations list")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--impl", default="jax", help="physics implementations: jax, warp, auto")
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    a = p.parse_args(argv)
    recs = []
    card = jax.devices()[0].device_kind.replace(" ", "_") if jax.default_backend() == "gpu" else "cpu"
    path = Path(a.out) / f"solver_settings_{card}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    for task in a.tasks.split(","):
        for setting, impl in [(x, i) for x in a.settings.split(",") for i in a.impl.split(",")]:
            solver, _, steps = setting.partition("@")
            it, ls = scene.parse_solver(solver)
            dt, n = (float(steps.split("x")[0]), int(steps.split("x")[1])) if steps else (0.004, 10)
            base = envs_mjx.default_config(task).scene
            env = envs_mjx.make(task, scene=dataclasses.replace(
                base, iterations=it, ls_iterations=ls, timestep=dt, substeps=n,
                impl=scene.resolve_impl(impl), worlds=a.envs))
            ok, faults, overflows, wall = solved(env, a.envs)
            r = {"task": task, "impl": env.scene.impl, "iterations": it, "ls_iterations": ls,
                 "timestep": dt, "substeps": n, "envs": a.envs,
                 "solved": ok, "physics_faults": faults, "overflows": overflows,
                 "batch_wall_s": round(wall, 3), "device": jax.devices()[0].device_kind,
                 "commit": commit()}
            recs.append(r)
            print(json.dumps(r), flush=True)
            path.write_text(json.dumps(recs, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Does ``SceneConfig.solver_loop="fixed"`` (:mod:`envs_mjx.gripper.fixed_solver`) give MJX's physics?
For each task and solver setting, the scripted controller's episodes under MJX's while loop and
under the fixed-trip-count loop: the largest |Δqpos| over every step, bitwise equality, solved
episodes, and the wall of one jitted rollout each (CPU: a hint only; the loop is for the GPU).

    python experiments/probes/fixed_solver_check.py [--tasks block_stack,chest_push,chest_pick_and_place,uof_task1]
                                       [--settings 4/8,2/4] [--envs 8] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import card_name  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402


def rollout(env, n):
    """(qpos per step (T, N, nq), final goal hit per step (T, N)), wall of the second call."""
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            hit = env.goal_achieved(nxt.obs["achieved_goal"], jax.vmap(env.final_goal)(nxt))
            return nxt, (nxt.pipeline_state.qpos, hit)
        return jax.lax.scan(body, s, None, length=env.episode_length)[1]
    f = jax.jit(run)
    jax.block_until_ready(f(jax.random.PRNGKey(0)))
    t = time.perf_counter()
    out = jax.block_until_ready(f(jax.random.PRNGKey(0)))
    return out, time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="block_stack,chest_push,chest_pick_and_place,uof_task1")
    p.add_argument("--settings", default="4/8,2/4", help="iterations/ls_iterations list")
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--out", default="runs/probes", help="output folder")
    a = p.parse_args(argv)
    try:
        settings = [scene.parse_solver(x) for x in a.settings.split(",")]
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    recs = []
    for task in a.tasks.split(","):
        base = envs_mjx.default_config(task).scene
        for it, ls in settings:
            runs = {}
            for loop in scene.SOLVER_LOOPS:
                env = envs_mjx.make(task, scene=dataclasses.replace(
                    base, iterations=it, ls_iterations=ls, solver_loop=loop))
                runs[loop] = rollout(env, a.envs)
            (qw, hw), ww = runs["while"]
            (qf, hf), wf = runs["fixed"]
            rec = {"task": task, "solver": [it, ls], "envs": a.envs, "steps": int(qw.shape[0]),
                   "max_abs_dqpos": float(jnp.abs(qw - qf).max()),
                   "bitwise_equal": bool(jnp.all(qw == qf)),
                   "solved_while": int(np.asarray(hw).any(0).sum()),
                   "solved_fixed": int(np.asarray(hf).any(0).sum()),
                   "wall_s_while": round(ww, 3), "wall_s_fixed": round(wf, 3),
                   "device": jax.devices()[0].device_kind, "jax": jax.__version__}
            print(json.dumps(rec), flush=True)
            recs.append(rec)
    path = Path(a.out) / f"fixed_solver_check_{card_name()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(recs, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

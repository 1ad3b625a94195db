"""MJX task throughput against the physical limit: ``env.step`` vs raw ``mjx.step``.

    python bench/env_throughput.py [--tasks block_stack,chest_push,chest_pick_and_place]
                                   [--envs 1024,4096,16384] [--steps 20] [--out bench/results]
                                   [--impl jax,warp] [--jacobian auto,sparse]

For each task and batch: control steps/s of the vmapped ``env.step`` (mocap interpolation,
finger targets, observation, goal, reward) and, for the same model, the same substeps and the
same batch, the raw rate of ``n_substeps`` × ``mjx.step`` per control step with the mocap
moved to the same targets (the solver's work depends on the motion) — the physical limit.
``ratio`` = env / raw (the issue's target: ≥ 0.9). Both start from the task's reset
states, run ``--steps`` control steps in one ``lax.scan`` (random actions, drawn beforehand so
that neither side pays for the RNG), and are timed after compilation, best of 3.
``--impl``: the physics implementations to time, each on the same scenes (MuJoCo Warp's data
sized for the batch, :func:`envs_mjx.gripper.scene.physics_capacity`); every record names its ``impl``,
the commit, and ``overflowed_worlds`` — worlds whose physics ran out of contact room in either
run (a record with any is no measurement: the physics dropped contacts; the run then fails).
``--jacobian``: the Jacobian layouts to time (``SceneConfig.jacobian``), recorded as ``jacobian``.
Writes ``env_throughput_<card>.json``: a list of records.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from mujoco import mjx  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import best_of, commit, finish, with_impl  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402

MJX_TASKS = ("block_stack", "chest_push", "chest_pick_and_place")


def measure(env, n: int, steps: int) -> dict:
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, n, env.action_size),
                                 minval=-1.0, maxval=1.0)
    sys_, n_sub = env.sys, env.scene.substeps

    @jax.jit
    def run_env(s, acts):
        s, r = jax.lax.scan(lambda s, a: (lambda t: (t, t.reward.sum()))(jax.vmap(env.step)(s, a)),
                            s, acts)
        return r.sum(), jnp.sum(jax.vmap(env.physics_overflow)(s))

    lo, hi, gq = jnp.array(scene.WORKSPACE_LO), jnp.array(scene.WORKSPACE_HI), env.gripper_qpos

    @jax.jit
    def run_raw(d, acts):
        """The same physical load without the env: the mocap set once per control step to
        the same target (so the solver sees the same motions), the fingers' ctrl, substeps."""
        def control(d, a):
            target = jnp.clip(d.qpos[:, gq:gq + 3] + a[:, :3] * env.scene.max_move, lo, hi)
            d = d.replace(ctrl=jnp.broadcast_to((a[:, 3:4] + 1) * 0.5 * scene.FINGER_MAX,
                                                d.ctrl.shape),
                          mocap_pos=target[:, None])
            d = jax.lax.fori_loop(0, n_sub, lambda _, x: jax.vmap(mjx.step, (None, 0))(sys_, x), d)
            return d, d.qpos[:, 0].sum()
        d, q = jax.lax.scan(control, d, acts)
        return q.sum(), jnp.sum(jax.vmap(env.data_overflow)(d))

    t_env = best_of(run_env, (states, actions))
    t_raw = best_of(run_raw, (states.pipeline_state, actions))
    over_env = int(run_env(states, actions)[1])
    over_raw = int(run_raw(states.pipeline_state, actions)[1])
    env_rate, raw_rate = n * steps / t_env, n * steps / t_raw
    return {"task": env.__class__.__name__, "batch": n, "substeps": n_sub, "impl": env.scene.impl,
            "jacobian": env.scene.jacobian,
            "overflowed_worlds": over_env + over_raw,
            "timestep": env.scene.timestep, "control_steps": steps,
            "env_steps_per_s": round(env_rate, 1), "raw_mjx_steps_per_s": round(raw_rate, 1),
            "ratio": round(env_rate / raw_rate, 3)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default=",".join(MJX_TASKS))
    p.add_argument("--envs", default="1024,4096,16384")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny CPU run (tests)")
    p.add_argument("--impl", default="jax", help="physics implementations, comma-separated: "
                                                 "jax, warp, auto")
    p.add_argument("--jacobian", default="auto", help="Jacobian layouts, comma-separated: "
                                                      "auto, dense, sparse (SceneConfig.jacobian)")
    a = p.parse_args(argv)
    jacobians = a.jacobian.split(",")
    if any(j not in scene.JACOBIANS for j in jacobians):
        print(f"unknown --jacobian {a.jacobian!r}; valid: {', '.join(scene.JACOBIANS)}",
              file=sys.stderr)
        return 2
    impls = a.impl.split(",")
    if any(i not in scene.IMPLS for i in impls):
        print(f"unknown --impl {a.impl!r}; valid: {', '.join(scene.IMPLS)}", file=sys.stderr)
        return 2
    tasks = a.tasks.split(",")
    bad = [t for t in tasks if t not in envs_mjx.names("goal")]
    if bad:
        print(f"unknown task(s) {', '.join(bad)}; valid: {', '.join(MJX_TASKS)}", file=sys.stderr)
        return 2
    sizes = [4] if a.smoke else [int(x) for x in a.envs.split(",")]
    steps = 2 if a.smoke else a.steps
    card = jax.devices()[0].device_kind.replace(" ", "_") if jax.default_backend() == "gpu" else "cpu"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"env_throughput_{card}.json"
    records = []
    overflowed = 0
    for task in tasks:
        for n in sizes:
            for impl in impls:
                for jac in jacobians:
                    env = envs_mjx.make(task, scene=with_impl(
                        envs_mjx.default_config(task).scene, impl, n, jac))
                    r = measure(env, n, steps)
                    r.update(task=task, device=jax.devices()[0].device_kind, jax=jax.__version__,
                             commit=commit())
                    records.append(r)
                    overflowed += r["overflowed_worlds"]
                    print(json.dumps(r), flush=True)
                    path.write_text(json.dumps(records, indent=1))   # partial results survive a timeout
    return finish(path, overflowed)


if __name__ == "__main__":
    sys.exit(main())

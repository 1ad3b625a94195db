"""Where one A2 training cycle's time goes, on the device that runs it.

    python bench/loop_profile.py [--task block_stack] [--agent sac] [--seeds 15]
                                 [--impl jax|warp|auto] [--jacobian auto|dense|sparse]
                                 [--trace DIR] [--out bench/results]

One cycle of the thesis schedule (16 episodes of T steps per member, 640 updates) for
``--seeds`` members in one program, split into programs that each time one piece, compiled
first, then timed (best of 3):

* ``physics``: T control steps of ``substeps`` × raw ``mjx.step`` over all members' worlds (the
  mocap held where reset put it) — the physics alone, in JAX's scan;
* ``env_step``: T vmapped ``env.step`` calls with random actions (the task's mocap targets,
  observation, goal and reward on top of the physics);
* ``rollout``: the training rollout of :func:`mjxa2.a2.loop.make_rollout` — the policy, its
  exploration, the subgoal bookkeeping, the physics-fault checks and the per-env masks of the
  whole state on top of ``env_step``;
* ``epoch_1_cycles`` / ``epoch_2_cycles``: the loop's epoch program with 1 and 2 cycles; their
  difference ``cycle_s`` is one whole cycle (rollout, HER rows into the buffer, the normaliser,
  the 640 updates), and ``cycle_s`` − ``rollout`` the updates with the buffer's work. These two
  programs return the cycles' losses only, so XLA leaves out the epoch's tests: neither
  includes them.

The differences between rows say what each layer costs per control step. ``--trace DIR`` also
records a ``jax.profiler`` trace of one call of each program (in DIR/<name>) and adds, for
each, the device time summed per kernel name (the 40 largest) and per kind of
kernel (MuJoCo Warp's, matrix products, copies, XLA's own), the kernel count, and the device's
busy time against the traced span (a gap there is launch and host latency, not compute).
Writes ``loop_profile_<task>_<agent>_<seeds>seeds_<impl>_<card>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import best_of, card_name, choice_error, commit, with_impl  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402
from mjxa2.a2 import demos as a2, loop, sweep  # noqa: E402
from mjxa2 import agents  # noqa: E402
from mjxa2.cli import common as cli  # noqa: E402

TASKS = ("block_stack", "chest_push", "chest_pick_and_place")


def programs(env, agent, cfg: loop.RunConfig, seeds: int):
    """The jitted pieces of one cycle and their inputs: ``{name: (fn, args)}``."""
    T, I, E = env.episode_length, env.num_subgoals, cfg.episodes
    init = loop.vmapped(env, agent, cfg)[0]
    ms = sweep.members(list(range(seeds)), {},
                       {"variant": "adae", "eta": 0.75, "tau_s": 0.3, "lr": 1e-3})
    keys, hp = sweep.member_inputs(ms)
    ts = init(keys, hp)
    rollout = loop.make_rollout(env, agent)
    worlds = seeds * E
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), worlds))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (T, worlds, env.action_size),
                                 minval=-1.0, maxval=1.0)

    @jax.jit
    def physics(data):
        def control(d, _):
            d = jax.lax.fori_loop(0, env.scene.substeps,
                                  lambda _, x: jax.vmap(mjx.step, (None, 0))(env.sys, x), d)
            return d, None
        return jax.lax.scan(control, data, None, length=T)[0].qpos

    @jax.jit
    def env_step(s, acts):
        s = jax.lax.scan(lambda s, a: (jax.vmap(env.step)(s, a), None), s, acts)[0]
        return s.obs, jnp.sum(jax.vmap(env.physics_overflow)(s))

    def member_rollout(agent_state, key, success, env_steps, adaptive):
        demo = a2.demo_mask(E, jnp.float32(0.75))
        eps_fn = lambda t: agent.exploration(success, env_steps + t * E, adaptive)
        return rollout(agent_state, key, demo, a2.initial_subgoal(demo, I), eps_fn).obs

    roll = jax.jit(jax.vmap(member_rollout))
    roll_args = (ts.agent, jax.random.split(jax.random.PRNGKey(2), seeds), ts.success,
                 ts.env_steps, ts.hp.adaptive > 0.5)
    progs = {"physics": (physics, (states.pipeline_state,)),
             "env_step": (env_step, (states, actions)),
             "rollout": (roll, roll_args)}
    for n in (1, 2):   # one cycle = the difference of the two (their tests are not computed)
        _, epoch = loop.make_train(env, agent, dataclasses.replace(cfg, cycles=n))
        progs[f"epoch_{n}_cycles"] = (jax.jit(jax.vmap(lambda t, f=epoch: f(t)[1]["loss"])),
                                      (ts,))
    return progs


KERNEL_KINDS = (("warp", ("cuda_kernel_forward", "cuda_kernel_backward", "wp_")),
                ("matmul", ("gemm", "cutlass", "xmma", "cublas", "gemv")),
                ("copy", ("memcpy", "memset", "copy")))


def kernel_kind(name: str) -> str:
    """The kind of a device kernel by its name: ``warp`` (MuJoCo Warp's), ``matmul``, ``copy``
    or ``xla`` (XLA's own fusions, reductions, sorts, …)."""
    low = name.lower()
    return next((k for k, keys in KERNEL_KINDS if any(x in low for x in keys)), "xla")


def device_time(trace_dir: Path, top: int = 40) -> dict:
    """Summed device time per kernel name of a Perfetto trace written by ``jax.profiler``."""
    files = sorted(trace_dir.rglob("*.trace.json.gz"))
    if not files:
        return {"error": f"no *.trace.json.gz under {trace_dir}"}
    events = json.loads(gzip.open(files[-1]).read())["traceEvents"]
    names = {e["pid"]: e["args"]["name"] for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    device = {p for p, n in names.items() if "GPU" in n or "gpu" in n or "device" in n.lower()}
    per_kernel: dict[str, float] = defaultdict(float)
    count: dict[str, int] = defaultdict(int)
    t0, t1 = np.inf, -np.inf
    for e in events:
        if e.get("ph") != "X" or (device and e["pid"] not in device):
            continue
        per_kernel[e["name"]] += e.get("dur", 0.0)
        count[e["name"]] += 1
        t0, t1 = min(t0, e["ts"]), max(t1, e["ts"] + e.get("dur", 0.0))
    busy = sum(per_kernel.values())
    rows = sorted(per_kernel, key=per_kernel.get, reverse=True)[:top]
    kinds: dict[str, list] = defaultdict(lambda: [0.0, 0])
    for n, us in per_kernel.items():
        kinds[kernel_kind(n)][0] += us / 1e3
        kinds[kernel_kind(n)][1] += count[n]
    return {"processes": sorted(names.get(p, str(p)) for p in (device or names)),
            "events": int(sum(count.values())), "busy_ms": round(busy / 1e3, 3),
            "span_ms": round((t1 - t0) / 1e3, 3) if busy else 0.0,
            "kinds": {k: {"ms": round(v[0], 3), "calls": v[1]} for k, v in sorted(kinds.items())},
            "kernels": [{"name": n[:120], "ms": round(per_kernel[n] / 1e3, 3),
                         "calls": count[n]} for n in rows]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="block_stack")
    p.add_argument("--agent", default="sac")
    p.add_argument("--seeds", type=int, default=15)
    p.add_argument("--impl", default="auto", help="physics: jax | warp | auto")
    p.add_argument("--jacobian", default="auto",
                   help="Jacobian layout: auto | dense | sparse (SceneConfig.jacobian)")
    p.add_argument("--trace", default=None, metavar="DIR", help="also record a jax.profiler trace")
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny schedule (a check, not a number)")
    a = p.parse_args(argv)
    err = (choice_error("task", a.task, TASKS) or choice_error("agent", a.agent, ("ddpg", "sac"))
           or choice_error("jacobian", a.jacobian, tuple(scene.JACOBIANS)))
    if err:
        print(err, file=sys.stderr)
        return 2
    try:
        impl = scene.resolve_impl(a.impl)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    small = {"episode_length": 4} if a.smoke else {}
    cfg = (loop.RunConfig(cycles=1, episodes=2, updates_per_cycle=4, buffer_capacity=400,
                          test_episodes=1) if a.smoke else loop.RunConfig())
    physics = envs_mjx.default_config(a.task).scene
    env = envs_mjx.make(a.task, **small)
    worlds = cli.physics_worlds({"members": [None] * a.seeds, "run": dataclasses.asdict(cfg)},
                                env.num_subgoals)
    env = envs_mjx.make(a.task, scene=with_impl(physics, impl, worlds, a.jacobian), **small)
    agent = agents.make(a.agent, env)
    progs = programs(env, agent, cfg, a.seeds)
    T = env.episode_length
    rows = {}
    for name, (fn, args) in progs.items():
        rows[name] = round(best_of(fn, args), 4)
        print(f"{name:10s} {rows[name]:.4f} s", flush=True)
    fn, args = progs["env_step"]
    overflows = int(fn(*args)[1])
    per_step = {k: round(1e3 * rows[k] / T, 3) for k in ("physics", "env_step", "rollout")}
    result = {"task": a.task, "agent": a.agent, "seeds": a.seeds, "episodes": cfg.episodes,
              "worlds": a.seeds * cfg.episodes, "T": T, "substeps": env.scene.substeps,
              "solver": [env.scene.iterations, env.scene.ls_iterations], "impl": impl,
              "updates_per_cycle": cfg.updates_per_cycle, "device": jax.devices()[0].device_kind,
              "jax": jax.__version__, "commit": commit(), "date": time.strftime("%Y-%m-%d"),
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "jacobian": env.scene.jacobian,
              "seconds": rows, "overflowed_worlds": overflows, "ms_per_control_step": per_step,
              "cycle_s": round(rows["epoch_2_cycles"] - rows["epoch_1_cycles"], 4)}
    result["updates_and_buffer_s"] = round(result["cycle_s"] - rows["rollout"], 4)
    if a.trace:
        result["trace"] = {}
        for name in progs:
            fn, args = progs[name]
            trace_dir = Path(a.trace) / name
            with jax.profiler.trace(str(trace_dir), create_perfetto_trace=True):
                t = time.perf_counter()
                jax.block_until_ready(fn(*args))
                wall = time.perf_counter() - t
            result["trace"][name] = dict(device_time(trace_dir), traced_wall_s=round(wall, 4))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    jac = f"_jac-{a.jacobian}" if a.jacobian != "auto" else ""
    path = out / f"loop_profile_{a.task}_{a.agent}_{a.seeds}seeds_{impl}{jac}_{card_name()}.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "trace"}))
    print(f"wrote {path}")
    return 1 if overflows else 0


if __name__ == "__main__":
    sys.exit(main())

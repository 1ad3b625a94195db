"""The whole A2 training loop (collect + HER + updates + tests) on an MJX task: env steps/s, time
split, GPU memory and compile time for several seed counts in one program.

    python bench/train_throughput.py [--task block_stack] [--agent sac] [--seeds 1,8,32,64]
                                     [--cycles 10] [--out bench/results]
                                     [--substeps N] [--solver IT/LS] [--no-split]
                                     [--no-presample] [--impl jax|warp|auto]
                                     [--jacobian auto|dense|sparse]

Each seed count runs the thesis schedule's epoch shape (16 episodes per cycle, 640 updates per
cycle, 30 + 30 test episodes, buffer 1e6 per seed) with ``--cycles`` cycles per call instead of
50 (to fit one GPU machine); the first call compiles, the second is timed. The same program with
0 updates per cycle gives the collection + test share, the difference the update share.
``thesis_schedule_min`` projects the thesis's epochs × 50 cycles from the timed call (it counts
the tests once per ``--cycles`` cycles instead of once per 50, so it slightly overestimates).
``--substeps`` / ``--solver`` time cheaper physics (as ``train.py``'s options; the file name then
ends in ``_s<N>_<IT>-<LS>``); ``--no-split`` skips the 0-update program (one compile, no split).
``--impl``: the physics (MuJoCo Warp's data sized for each seed count's largest batch; the file
name then ends in ``_warp``); every result records ``impl``, the commit and the overflow counts
(``physics_overflows``: episodes whose physics dropped contacts — nonzero means no measurement).
Writes ``train_throughput_<task>_<agent>_<card>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import choice_error, commit, timed_epochs, with_impl  # noqa: E402
from mjxa2 import agents  # noqa: E402
from mjxa2.cli import common as cli  # noqa: E402
from mjxa2.a2 import loop  # noqa: E402

THESIS_EPOCHS = {"block_stack": 101, "chest_push": 31, "chest_pick_and_place": 51}


def _timed_epoch(env, agent, cfg, seeds):
    r = timed_epochs(env, agent, cfg, seeds)
    state_bytes = sum(x.nbytes for x in jax.tree.leaves(r["state"]))
    return r["wall_s"], r["first_s"], r["env_steps"], state_bytes, r["metrics"]


def measure(env, agent, cfg, seeds, epochs, split=True):
    wall, first, steps, state_bytes, m = _timed_epoch(env, agent, cfg, seeds)
    wall0 = (_timed_epoch(env, agent, dataclasses.replace(cfg, updates_per_cycle=0), seeds)[0]
             if split else None)
    dev = jax.devices()[0]
    stats = dev.memory_stats() if dev.platform == "gpu" else None
    per_cycle = wall / cfg.cycles
    return {"seeds": seeds, "cycles_timed": cfg.cycles, "env_steps": steps,
            "wall_s": round(wall, 3), "env_steps_per_s": round(steps / wall, 1),
            "updates_per_s": round(seeds * cfg.cycles * cfg.updates_per_cycle / wall, 1),
            **({"collect_and_test_s": round(wall0, 3), "update_s": round(wall - wall0, 3),
                "update_step_ms": round(1e3 * (wall - wall0) / (cfg.cycles * cfg.updates_per_cycle),
                                        4)} if split else {}),
            "first_call_s_incl_compile": round(first, 2),
            "train_state_gb": round(state_bytes / 2**30, 3),
            "peak_gpu_gb": round(stats["peak_bytes_in_use"] / 2**30, 3) if stats else None,
            "thesis_schedule_min": round(epochs * 50 * per_cycle / 60, 1),
            "physics_overflows": int(np.sum(m["physics_overflows"])
                                     + np.sum(m["eval_physics_overflows"])),
            "finite_loss": bool(np.all(np.isfinite(np.asarray(m["loss"]))))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="block_stack")
    p.add_argument("--agent", default="sac")
    p.add_argument("--seeds", default="1,8,32,64")
    p.add_argument("--cycles", type=int, default=10)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny schedule (a check, not a number)")
    p.add_argument("--substeps", type=int, default=None, help="physics steps per control step")
    p.add_argument("--solver", default=None, metavar="IT/LS", help="solver / line-search iterations")
    p.add_argument("--solver-loop", default=None, metavar="LOOP",
                   help="while (MJX's, the default) or fixed (envs_mjx.gripper.fixed_solver)")
    p.add_argument("--no-split", action="store_true", help="skip the collection-only program")
    p.add_argument("--no-presample", action="store_true",
                   help="draw each update's mini-batch inside the update scan (RunConfig.presample)")
    p.add_argument("--impl", default="jax", help="physics: jax | warp | auto")
    p.add_argument("--jacobian", default="auto",
                   help="Jacobian layout: auto | dense | sparse (SceneConfig.jacobian)")
    a = p.parse_args(argv)
    err = choice_error("task", a.task, THESIS_EPOCHS) or choice_error("agent", a.agent, ("ddpg", "sac"))
    if err:
        print(err, file=sys.stderr)
        return 2
    from envs_mjx.gripper import scene
    try:
        solver = None if a.solver is None else scene.parse_solver(a.solver)
        physics = dataclasses.replace(
            scene.with_physics(envs_mjx.default_config(a.task).scene, a.substeps, solver,
                               solver_loop=a.solver_loop), jacobian=a.jacobian)
        impl = scene.resolve_impl(a.impl)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    small = {"episode_length": 4} if a.smoke else {}
    env = envs_mjx.make(a.task, scene=physics, **small)
    agent = agents.make(a.agent, env)
    cfg = (loop.RunConfig(cycles=1, episodes=2, updates_per_cycle=2, buffer_capacity=400,
                          test_episodes=2) if a.smoke
           else loop.RunConfig(cycles=a.cycles))
    cfg = dataclasses.replace(cfg, presample=not a.no_presample)
    seeds = [1] if a.smoke else [int(x) for x in a.seeds.split(",")]
    dev = jax.devices()[0]
    card = dev.device_kind.replace(" ", "_") if dev.platform == "gpu" else "cpu"
    result = {"task": a.task, "agent": a.agent, "device": dev.device_kind, "jax": jax.__version__,
              "date": time.strftime("%Y-%m-%d"), "schedule": dataclasses.asdict(cfg),
              "substeps": env.scene.substeps, "timestep": env.scene.timestep,
              "solver": [env.scene.iterations, env.scene.ls_iterations],
              "solver_loop": env.scene.solver_loop, "impl": impl, "commit": commit(),
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "jacobian": env.scene.jacobian,
              "loop": []}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = "" if a.substeps is None and solver is None else \
        f"_s{env.scene.substeps}_{env.scene.iterations}-{env.scene.ls_iterations}"
    tag += "_nopresample" if a.no_presample else ""
    tag += "_fixedloop" if env.scene.solver_loop == "fixed" else ""
    tag += "_warp" if impl == "warp" else ""
    tag += f"_jac-{a.jacobian}" if a.jacobian != "auto" else ""
    path = out / f"train_throughput_{a.task}_{a.agent}_{card}{tag}.json"
    for s in seeds:
        if impl == "warp":   # the data sized for this program's largest physics batch
            worlds = cli.physics_worlds({"members": [None] * s, "run": dataclasses.asdict(cfg)},
                                        env.num_subgoals)
            env = envs_mjx.make(a.task, scene=with_impl(physics, impl, worlds), **small)
        r = measure(env, agent, cfg, s, THESIS_EPOCHS[a.task], split=not a.no_split)
        result["loop"].append(r)
        print(json.dumps(r), flush=True)
        path.write_text(json.dumps(result, indent=1) + "\n")   # partial results survive a timeout
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

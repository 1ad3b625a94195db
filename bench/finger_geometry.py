"""The finger geometries' cost and solvability: the scripted controllers with each finger one
capsule, two capsules at x = ±0.0125 (the A2 tasks' wide pads) or the authors' box
(``SceneConfig.finger_shape="box"``), under MJX-JAX or MuJoCo Warp.

    python bench/finger_geometry.py [--fingers capsule,pads,box] [--tasks chest_pick_and_place]
                                    [--impl jax] [--envs 64] [--out bench/results]

For each task, finger geometry and physics implementation (``--impl``: comma-separated, jax,
warp or auto), one jitted program runs ``--envs`` resets and the task's scripted controller over
an episode (``solver_settings.scripted_program``; the same reset keys for every geometry). A
record gives the episodes that reach the final goal, those with a physics fault, the worlds
that ran out of MuJoCo Warp's contact room (``overflowed_worlds``), and the wall time of one
control step of the batch: the program's best of 3 calls after the compiling one, divided by
its steps (resets and the controller included). Each task keeps its other scene settings (the A2
tasks' ``A2_SCENE``). Every record names its ``impl``, the commit and the card. Writes
``finger_geometry_<card>_<impls>.json``, rewritten after each record; exits 1 when any world
overflowed (those records measure physics that dropped contacts), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs_mjx  # noqa: E402
from bench.common import card_name, choice_error, commit, finish, with_impl  # noqa: E402
from bench.solver_settings import scripted_program  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402

TASKS = ("block_stack", "chest_push", "chest_pick_and_place")
#: geometry name → (finger_shape, finger_pad_dx)
FINGERS = {"capsule": ("capsule", 0.0), "pads": ("capsule", scene.A2_SCENE.finger_pad_dx),
           "box": ("box", 0.0)}


def measure(env, n: int, reps: int = 3) -> dict:
    """Solved / faulted / overflowed episodes of ``n`` and the best of ``reps`` walls of the
    scripted program after its compiling call."""
    f = scripted_program(env, n)
    key = jax.random.PRNGKey(0)
    t = time.perf_counter()
    hit, fault, over = (np.asarray(x) for x in jax.block_until_ready(f(key)))
    first = time.perf_counter() - t
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(f(key))
        best = min(best, time.perf_counter() - t)
    steps = hit.shape[0]
    return {"envs": n, "control_steps": steps, "solved": int(hit.any(0).sum()),
            "physics_faults": int(fault.any(0).sum()), "overflowed_worlds": int(over.any(0).sum()),
            "batch_wall_s": round(best, 4), "step_wall_ms": round(1e3 * best / steps, 3),
            "first_call_s": round(first, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fingers", default="capsule,pads,box",
                   help=f"finger geometries, comma-separated: {', '.join(FINGERS)}")
    p.add_argument("--tasks", default="chest_pick_and_place",
                   help=f"comma-separated: {', '.join(TASKS)}")
    p.add_argument("--impl", default="jax", help="physics implementations, comma-separated: "
                                                 "jax, warp, auto")
    p.add_argument("--envs", type=int, default=64, help="scripted episodes per record")
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    a = p.parse_args(argv)
    fingers, tasks, impls = a.fingers.split(","), a.tasks.split(","), a.impl.split(",")
    errors = [choice_error("finger geometry", f, FINGERS) for f in fingers]
    errors += [choice_error("task", t, TASKS) for t in tasks]
    errors += [choice_error("--impl", i, scene.IMPLS) for i in impls]
    errors += [f"--envs must be >= 1, got {a.envs}" if a.envs < 1 else None]
    err = next((e for e in errors if e), None)
    if err:
        print(err, file=sys.stderr)
        return 2
    try:
        impls = [scene.resolve_impl(i) for i in impls]
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"finger_geometry_{card_name()}_{'-'.join(impls)}.json"
    records, overflowed = [], 0
    for task in tasks:
        base = envs_mjx.default_config(task).scene
        for name in fingers:
            shape, pad = FINGERS[name]
            cfg = scene.with_physics(base, finger_pad_dx=pad, finger_shape=shape)
            for impl in impls:
                env = envs_mjx.make(task, scene=with_impl(cfg, impl, a.envs))
                r = {"task": task, "fingers": name, "finger_shape": shape, "finger_pad_dx": pad,
                     "impl": env.scene.impl, **measure(env, a.envs),
                     "device": jax.devices()[0].device_kind, "jax": jax.__version__,
                     "commit": commit()}
                records.append(r)
                overflowed += r["overflowed_worlds"]
                print(json.dumps(r), flush=True)
                path.write_text(json.dumps(records, indent=1) + "\n")
    return finish(path, overflowed)


if __name__ == "__main__":
    sys.exit(main())

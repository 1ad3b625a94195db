"""Throughput of the GAM pipeline's three simulation stages (thesis ch. 6, issue 5's bench):

* ``scenes_per_s`` — drop-and-settle scene generation alone (``HookScene.batch_generator``);
* ``perceive_scenes_per_s`` — generation + multi-view ray cloud + antipodal grasps + closing
  the gripper on each of the 10 grasps (the recording's ``perceive`` program);
* ``stability_grasps_per_s`` — the 12-action stability test of recorded grasps;
* ``manip_env_steps_per_s`` — manipulation episodes from recorded grasps (3 CM actions and the
  lift) with a random policy, one env step = one action primitive (``move_steps`` +
  ``settle_steps`` physics steps).

    python bench/gam_throughput.py [--hooks 2C,3C,4C,3C+,3S] [--scenes 64,256] [--grasps 256,1024]
                                   [--out bench/results] [--smoke]

Each program is run twice with the same shapes: the first call compiles, the second is timed.
Writes ``gam_throughput_<card>.json`` (a list of records with the card and the sizes).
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

from bench.common import card_name  # noqa: E402
from mjxa2.gam import data as gam_data  # noqa: E402
from mjxa2.cli.gam import HOOKS  # noqa: E402


def _timed(fn, *args):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, first, time.perf_counter() - t


def measure(hooks: str, n_scenes: int, n_grasps: int, cfg: gam_data.RecordConfig) -> dict:
    scene, manip, perceive, _, _, stability, _ = gam_data.task_programs(hooks, cfg)
    key = jax.random.PRNGKey(0)
    _, c_gen, t_gen = _timed(scene.batch_generator(n_scenes), key)
    keys = jax.random.split(key, n_scenes)
    (settled, _, g, state, hook, held), c_per, t_per = _timed(perceive, keys)
    ok = np.asarray(held).reshape(-1)
    if not ok.any():
        raise RuntimeError(f"{hooks}: no held grasp in {n_scenes} scenes")
    idx = np.resize(np.nonzero(ok)[0], n_grasps)            # held grasps, repeated to size
    flat = {f: np.asarray(v).reshape((-1,) + v.shape[2:])[idx] for f, v in state.items()}
    hooks_of = np.asarray(hook).reshape(-1)[idx]
    stable, c_stab, t_stab = _timed(stability, flat, hooks_of)

    task = gam_data.FromRestart(manip)
    grasps = gam_data.restart_grasps({**flat, "hook": hooks_of})
    n_act = task.num_actions

    @jax.jit
    def episodes(grasps, key):
        def one(gr, k):
            _, o = task.rollout(gr, lambda obs, kk: jax.random.randint(kk, (), 0, n_act), k)
            return o.separated
        return jax.vmap(one)(grasps, jax.random.split(key, n_grasps))

    sep, c_man, t_man = _timed(episodes, grasps, key)
    steps = n_grasps * task.episode_steps
    return {"hooks": hooks, "scenes": n_scenes, "grasps": n_grasps,
            "scenes_per_s": round(n_scenes / t_gen, 2),
            "perceive_scenes_per_s": round(n_scenes / t_per, 2),
            "perceive_grasps_per_s": round(n_scenes * cfg.grasps_per_scene / t_per, 1),
            "stability_grasps_per_s": round(n_grasps / t_stab, 1),
            "manip_env_steps_per_s": round(steps / t_man, 1),
            "manip_episodes_per_s": round(n_grasps / t_man, 1),
            "physics_steps_per_action": manip.cfg.move_steps + manip.cfg.settle_steps,
            "settle_steps": scene.cfg.settle_steps,
            "compile_s": {"generate": round(c_gen - t_gen, 1), "perceive": round(c_per - t_per, 1),
                          "stability": round(c_stab - t_stab, 1),
                          "manip": round(c_man - t_man, 1)},
            "check": {"settled": float(np.mean(settled)), "held": float(ok.mean()),
                      "stable": float(np.mean(stable)), "random_separated": float(np.mean(sep))}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hooks", default=",".join(HOOKS))
    p.add_argument("--scenes", default="64,256", help="scenes per program")
    p.add_argument("--grasps", default="256,1024", help="grasps per program (as many as --scenes)")
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    p.add_argument("--smoke", action="store_true", help="tiny sizes (a check, not a number)")
    a = p.parse_args(argv)
    hooks = a.hooks.split(",")
    bad = [h for h in hooks if h not in HOOKS]
    scenes, grasps = [int(x) for x in a.scenes.split(",")], [int(x) for x in a.grasps.split(",")]
    if bad:
        print(f"unknown --hooks {bad[0]!r}; valid: {', '.join(HOOKS)}", file=sys.stderr)
        return 2
    if len(scenes) != len(grasps):
        print("--scenes and --grasps need as many values", file=sys.stderr)
        return 2
    cfg = gam_data.RecordConfig()
    if a.smoke:
        cfg = gam_data.RecordConfig(settle_steps=50, resolution=16, n_points=256, n_seeds=16,
                                    fast_compile=True)
    records = []
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"gam_throughput_{card_name()}.json"
    for h in hooks:
        for s, g in zip(scenes, grasps):
            r = {"device": jax.devices()[0].device_kind, "jax": jax.__version__,
                 "date": time.strftime("%Y-%m-%d"), **measure(h, s, g, cfg)}
            print(json.dumps(r), flush=True)
            records.append(r)
            if not a.smoke:
                path.write_text(json.dumps(records, indent=1))
    if not a.smoke:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

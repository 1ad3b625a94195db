"""The wide-pad experiment's cost and solvability: the ChestPickAndPlace scripted controller with
one capsule per finger (the default) and with two (``SceneConfig.finger_pad_dx``), 64 episodes
each: solved episodes and the wall of one jitted 50-step batch (``solver_settings.solved``).

    python bench/finger_pads_cost.py [--pads 0,0.0125] [--envs 64] [--out bench/results]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402

import envs_mjx  # noqa: E402
from solver_settings import solved  # noqa: E402

TASK = "chest_pick_and_place"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pads", default="0,0.0125", help="finger_pad_dx values (m), comma-separated")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    a = p.parse_args(argv)
    try:
        pads = [float(x) for x in a.pads.split(",")]
    except ValueError:
        p.error(f"--pads takes numbers (m), comma-separated, got {a.pads!r}")
    base = envs_mjx.default_config(TASK).scene
    recs = []
    path = Path(a.out) / f"finger_pads_cost_{jax.default_backend()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    for pad in pads:
        env = envs_mjx.make(TASK, scene=dataclasses.replace(base, finger_pad_dx=pad))
        ok, faults, wall = solved(env, a.envs)
        recs.append({"task": TASK, "finger_pad_dx": pad, "envs": a.envs, "solved": ok,
                     "physics_faults": faults, "batch_wall_s": round(wall, 3),
                     "device": jax.devices()[0].device_kind})
        print(json.dumps(recs[-1]), flush=True)
        path.write_text(json.dumps(recs, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

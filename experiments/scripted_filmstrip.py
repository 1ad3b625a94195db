"""Filmstrip of the scripted controllers: six frames of one episode per MJX task, from the reset to
the first step at the final goal, the goal drawn as translucent targets.

    python experiments/scripted_filmstrip.py [--out DIR]   (writes DIR/scripted_tasks.png; default docs/figures)
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjxa2.core import render  # noqa: E402  (first: headless GL settings before mujoco)

import jax  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

import envs_mjx  # noqa: E402

TASKS = ("chest_push", "chest_pick_and_place", "block_stack")


def strip(task: str, seed: int = 3) -> np.ndarray:
    env = envs_mjx.make(task)
    ep = render.rollout_states(env, key=jax.random.PRNGKey(seed), n_episodes=1, policy="scripted")
    hit = ep.success[:, 0]
    last = int(np.argmax(hit)) if hit.any() else len(hit) - 1
    ts = np.linspace(0, last, 6).round().astype(int)
    frames = render.render_frames(env.mj_model, ep.qpos[ts, 0], ep.mocap_pos[ts, 0],
                                  width=240, height=180,
                                  markers=render.goal_markers(env, ep.goal[0]))
    labels = [f"{task}  t={t}" + ("  goal" if hit[t] else "") for t in ts]
    print(task, "final goal at step", last if hit.any() else "never")
    return np.concatenate(list(render.label_frames(frames, labels)), axis=1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="output folder")
    a = p.parse_args()
    path = Path(a.out) / "scripted_tasks.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate([strip(t) for t in TASKS], axis=0)).save(path, optimize=True)
    print("wrote", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Filmstrip of the scripted controllers (docs/figures/scripted_tasks.png): python bench/scripted_filmstrip.py"""
import sys; from pathlib import Path; sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mjxa2 import render
import envs_mjx, jax, numpy as np
from PIL import Image
rows = []
for task in ("chest_push", "chest_pick_and_place", "block_stack"):
    env = envs_mjx.make(task)
    ep = render.rollout_states(env, key=jax.random.PRNGKey(3), n_episodes=1, policy="scripted")
    T = ep.qpos.shape[0] - 1
    first = int(np.argmax(ep.success[:, 0])) if ep.success[:, 0].any() else T
    ts = np.linspace(0, first, 6).round().astype(int)
    f = render.render_frames(env.mj_model, ep.qpos[ts, 0], ep.mocap_pos[ts, 0], camera="front",
                             width=240, height=180, markers=render.goal_markers(env, ep.goal[0]))
    f = render.label_frames(f, [f"{task}  t={t}" + ("  goal" if t == first and ep.success[t, 0] else "") for t in ts])
    rows.append(np.concatenate(list(f), axis=1))
    print(task, "solved at", first)
Image.fromarray(np.concatenate(rows, axis=0)).save(str(Path(__file__).resolve().parents[1] / "docs/figures/scripted_tasks.png"), optimize=True)

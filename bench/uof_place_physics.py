"""Does a physics setting make UOF's *place* subtask harder? The scripted controller of a
stacking task under the default physics and under ``--substeps`` / ``--solver`` settings:

* **margin** — per subtask, the closest m_L(s) gets to g_n(s) in a scripted test episode (the
  threshold is 0.02) and the parts of that residual (tip, finger width, blocks);
* **hold** — scripted until the place bit of m_H first holds, then no move, fingers closed
  (grip −1 or −0.6) for 10 steps: how many of them keep the bit;
* **shake** — scripted until the moved block is 0.03 m up, then 20 uniform random moves, fingers
  closed: in how many episodes the block is still between the fingers (‖tip − block‖ < 0.015);
* **lift** — the fingers put around the moved block with the tip ``dz`` above its centre
  (0 … 0.025 m; the grasp subtask's 0.02 threshold admits up to 0.02), closed 3 steps, then 4
  steps straight up at z action 0.5 or 1: in how many episodes the block is ≥ 0.03 m up and
  still where it was grasped (within 0.015 m relative to the tip).

    python bench/uof_place_physics.py [--task uof_task1] [--settings default,6:2/4] [--envs 48]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjxa2 import cli  # noqa: E402

GRIPS = (-1.0, -0.6)
DZ = (0.0, 0.01, 0.015, 0.0175, 0.02, 0.025)   # lift: the tip above the block centre at the grasp


def physics(setting: str):
    """``default`` or ``SUBSTEPS:IT/LS`` → the run config's ``physics``."""
    if setting == "default":
        return None
    substeps, solver = setting.split(":")
    return {"substeps": int(substeps), "solver": [int(v) for v in solver.split("/")]}


def margin(env, n, key):
    """Per subtask: the median over episodes of min_t ‖m_L − g_n‖ and of its parts there."""
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            return nxt, nxt.obs["achieved_goal"][:, None] - jax.vmap(env.subtask_goals)(nxt)
        return jax.lax.scan(body, s, None, length=env.config.test_episode_length)[1]
    diff = np.asarray(jax.jit(run)(key))                     # (T, n, I, G)
    dist = np.linalg.norm(diff, axis=-1)
    best = diff[dist.argmin(0), np.arange(n)[:, None], np.arange(diff.shape[2])]   # (n, I, G)
    med = lambda x: [round(float(v), 4) for v in np.median(x, axis=0)]
    return {"subtasks": list(env.subtask_names), "min_distance": med(dist.min(0)),
            "tip": med(np.linalg.norm(best[..., :3], axis=-1)), "tip_z": med(best[..., 2]),
            "width": med(best[..., 3]), "blocks": med(np.linalg.norm(best[..., 4:], axis=-1))}


def hold(env, n, key, grip, place, steps=10):
    """Steps (of ``steps``) that keep subtask ``place``'s bit once first reached, per episode."""
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(c, _):
            s, since = c
            held = since >= 0
            a = jax.vmap(env.scripted_action)(s)
            a = jnp.where(held[:, None], jnp.zeros_like(a).at[:, -1].set(grip), a)
            nxt = jax.vmap(env.step)(s, a)
            bit = jax.vmap(env.high_achieved_goal)(nxt)[:, place] > 0.5
            since = jnp.where(held, since + 1, jnp.where(bit, 0, -1))
            return (nxt, since), bit & held & (since <= steps)
        T = env.config.test_episode_length + steps
        (_, since), kept = jax.lax.scan(body, (s, -jnp.ones(n, jnp.int32)), None, length=T)
        return since >= steps, kept.sum(0)   # reached with its whole window inside the scan
    reached, kept = map(np.asarray, jax.jit(run)(key))
    return {"grip": grip, "reached": int(reached.sum()), "mean_steps_kept": float(kept.mean()),
            "all_kept": int((kept == steps).sum())}


def shake(env, n, key, grip, block, steps=20):
    """Episodes (of ``n``) whose lifted block is still held after ``steps`` random moves."""
    def run(key):
        k_reset, k_moves = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, n))
        pos = lambda s: jax.vmap(lambda st: env.block_pos(st.pipeline_state)[block])(s)
        rest = pos(s)[:, 2]

        def lift(c, _):
            s, up = c
            a = jax.vmap(env.scripted_action)(s)
            a = jnp.where(up[:, None], jnp.zeros_like(a).at[:, -1].set(grip), a)
            nxt = jax.vmap(env.step)(s, a)
            return (nxt, up | (pos(nxt)[:, 2] > rest + 0.03)), None
        (s, up), _ = jax.lax.scan(lift, (s, jnp.zeros(n, bool)), None,
                                  length=env.config.test_episode_length)

        def move(s, k):
            a = jax.random.uniform(k, (n, env.action_size), minval=-1.0, maxval=1.0)
            nxt = jax.vmap(env.step)(s, a.at[:, -1].set(grip))
            tip = jax.vmap(lambda st: env.tip_pos(st.pipeline_state))(nxt)
            return nxt, jnp.linalg.norm(tip - pos(nxt), axis=-1)
        dist = jax.lax.scan(move, s, jax.random.split(k_moves, steps))[1]
        return up, dist[-1] < 0.015
    up, kept = map(np.asarray, jax.jit(run)(key))
    return {"grip": grip, "lifted": int(up.sum()), "held_after": int((up & kept).sum())}


def lift(env, n, key, block, settings, close=3, steps=4):
    """Per ``(grip, dz, speed)`` of ``settings``: episodes (of ``n``) whose block, grasped
    ``dz`` above its centre and lifted at z action ``speed`` for ``steps`` steps, is ≥ 0.03 m
    up and within 0.015 m of where it was grasped (relative to the tip). One compiled program
    for all settings."""
    ga = env._gripper_qpos
    pos = lambda s: jax.vmap(lambda st: env.block_pos(st.pipeline_state)[block])(s)

    @jax.jit
    def run(grip, dz, speed):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def put(st):
            d = st.pipeline_state
            b = env.block_pos(d)[block]
            qpos = d.qpos.at[ga:ga + 3].set(b + jnp.array([0.0, 0.0, 1.0]) * dz)
            return st.replace(pipeline_state=env.physics_reset(qpos, env._sys(st.info["half"])))
        s = jax.vmap(put)(s)
        tip = lambda s: jax.vmap(lambda st: env.tip_pos(st.pipeline_state))(s)
        rest, grasp = pos(s)[:, 2], tip(s) - pos(s)
        a = jnp.zeros((n, env.action_size)).at[:, -1].set(grip)
        s = jax.lax.fori_loop(0, close, lambda i, s: jax.vmap(env.step)(s, a), s)
        up = a.at[:, 2].set(speed)
        s = jax.lax.fori_loop(0, steps, lambda i, s: jax.vmap(env.step)(s, up), s)
        kept = jnp.linalg.norm(tip(s) - pos(s) - grasp, axis=-1) < 0.015   # where it was grasped
        return jnp.sum(kept & (pos(s)[:, 2] > rest + 0.03))
    return [{"grip": g, "dz": dz, "speed": v, "held": int(run(g, dz, v))}
            for g, dz, v in settings]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="uof_task1")
    p.add_argument("--settings", default="default,6:2/4", help="default or SUBSTEPS:IT/LS, ...")
    p.add_argument("--envs", type=int, default=48)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    a = p.parse_args(argv)
    recs = []
    for setting in a.settings.split(","):
        env = cli.make_env({"task": a.task, "physics": physics(setting)})
        place = next(i for i, name in enumerate(env.subtask_names) if name.startswith("place"))
        block = int(env._block[place])
        key = jax.random.PRNGKey(0)
        rec = {"task": a.task, "setting": setting, "envs": a.envs,
               "margin": margin(env, a.envs, key),
               "hold": [hold(env, a.envs, key, g, place) for g in GRIPS],
               "shake": [shake(env, a.envs, key, g, block) for g in GRIPS],
               "lift": lift(env, a.envs, key, block, [(g, dz, v) for g in GRIPS
                                                       for dz in DZ for v in (0.5, 1.0)])}
        print(json.dumps(rec), flush=True)
        recs.append(rec)
    path = Path(a.out) / f"uof_place_physics_{a.task}_cpu.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(recs, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

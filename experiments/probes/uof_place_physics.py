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
  still where it was grasped (within 0.015 m relative to the tip); **lift_early** — the same
  with the lift starting after 1 or 2 closing steps (as a trained option does: it lifts the step
  after grasp is achieved, which needs the finger width only within the 0.02 threshold), and
  the median finger slack (width − block width) where the lift starts; **lift_moving** — the
  lift of 3 closing steps at z action 1 with a sideways x and / or y action of 0.5 or 1 (the
  trained option lifts while it moves to the target; the fingers close along y); **lift_weak**
  — straight and diagonal lifts with weak finger actions −0.3 … 0 (a trained option relaxes its
  fingers towards the goal width, the block's own: action 0, no squeeze).

    python experiments/probes/uof_place_physics.py [--task uof_task1] [--settings default,6:2/4,kp1000] [--envs 48]
                                          [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs_mjx.gripper import scene  # noqa: E402
from mjxa2.cli import common as cli  # noqa: E402

GRIPS = (-1.0, -0.6)
DZ = (0.0, 0.01, 0.015, 0.0175, 0.02, 0.025)   # lift: the tip above the block centre at the grasp
MOVES = ((0.5, 0, 1), (1, 0, 1), (0, 0.5, 1), (0, 1, 1), (1, 1, 1))   # lift_moving: x, y, z actions
WEAK = (-0.3, -0.2, -0.1, 0.0)   # lift_weak: finger actions; 0 targets the block's own width


def physics(setting: str):
    """``default``, ``SUBSTEPS:IT/LS``, ``kpKP`` or ``SUBSTEPS:IT/LS+kpKP`` → the run config's
    ``physics`` (ValueError on anything else)."""
    if setting == "default":
        return None
    out = {"substeps": None, "solver": None}
    for part in setting.split("+"):
        if part.startswith("kp"):
            out["finger_kp"] = float(part[2:])
            if not out["finger_kp"] > 0:
                raise ValueError(f"finger kp must be > 0, got {part!r}")
        else:
            substeps, solver = part.split(":")
            out.update(substeps=int(substeps), solver=list(scene.parse_solver(solver)))
    return out


def setting_of(physics: dict | None) -> str:
    """The inverse of :func:`physics`: a run config's ``physics`` as a setting string."""
    if not physics:
        return "default"
    parts = []
    if physics.get("substeps") is not None or physics.get("solver") is not None:
        it, ls = physics.get("solver") or (4, 8)
        parts.append(f"{physics.get('substeps') or 10}:{it}/{ls}")
    if physics.get("finger_kp") is not None:
        parts.append(f"kp{physics['finger_kp']:g}")
    return "+".join(parts)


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


def lift(env, n, key, block, settings, steps=4):
    """Per ``(grip, dz, move, close)`` of ``settings``: episodes (of ``n``) whose block,
    grasped ``dz`` above its centre by ``close`` closing steps and lifted by ``steps`` steps of
    the action ``move`` = (x, y, z) (x and y towards the workspace centre), is ≥ 0.03 m up and
    within 0.015 m of where it was grasped (relative to the tip), and the median finger slack
    (width − block width) where the lift starts. One compiled program for all settings."""
    ga = env.gripper_qpos
    pos = lambda s: jax.vmap(lambda st: env.block_pos(st.pipeline_state)[block])(s)

    @jax.jit
    def run(grip, dz, move, close):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def put(st):
            d = st.pipeline_state
            b = env.block_pos(d)[block]
            qpos = d.qpos.at[ga:ga + 3].set(b + jnp.array([0.0, 0.0, 1.0]) * dz)
            return st.replace(pipeline_state=env.physics_reset(qpos, env.sys_with_halves(st.info["half"])))
        s = jax.vmap(put)(s)
        tip = lambda s: jax.vmap(lambda st: env.tip_pos(st.pipeline_state))(s)
        rest, grasp = pos(s)[:, 2], tip(s) - pos(s)
        a = jnp.zeros((n, env.action_size)).at[:, -1].set(grip)
        s = jax.lax.fori_loop(0, close, lambda i, s: jax.vmap(env.step)(s, a), s)
        width = jax.vmap(lambda st: env.finger_width(st.pipeline_state)[0])(s)
        slack = jnp.median(width - 2.0 * jax.vmap(lambda st: st.info["half"][block, 1])(s))
        towards = jnp.sign((jnp.array(scene.WORKSPACE_LO) + jnp.array(scene.WORKSPACE_HI))[:2] / 2 - pos(s)[:, :2])    # (n, 2)
        up = a.at[:, :3].set(jnp.concatenate([towards * move[:2], jnp.full((n, 1), move[2])], 1))
        s = jax.lax.fori_loop(0, steps, lambda i, s: jax.vmap(env.step)(s, up), s)
        kept = jnp.linalg.norm(tip(s) - pos(s) - grasp, axis=-1) < 0.015   # where it was grasped
        return jnp.sum(kept & (pos(s)[:, 2] > rest + 0.03)), slack
    out = [(g, dz, v, c, run(g, dz, jnp.array(v, float), c)) for g, dz, v, c in settings]
    return [{"grip": g, "dz": dz, "move": list(v), "close": c, "held": int(h),
             "slack_at_lift": round(float(sl), 4)} for g, dz, v, c, (h, sl) in out]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="uof_task1")
    p.add_argument("--settings", default="default,6:2/4",
                   help="comma-separated: default, SUBSTEPS:IT/LS, kpKP, SUBSTEPS:IT/LS+kpKP")
    p.add_argument("--envs", type=int, default=48)
    p.add_argument("--out", default="runs/probes", help="output folder")
    a = p.parse_args(argv)
    try:
        settings = {setting: physics(setting) for setting in a.settings.split(",")}
    except ValueError:
        p.error(f"--settings takes default, SUBSTEPS:IT/LS, kpKP or SUBSTEPS:IT/LS+kpKP, "
                f"comma-separated (e.g. default,6:2/4,kp1000), got {a.settings!r}")
    recs = []
    for setting, phys in settings.items():
        env = cli.make_env({"task": a.task, "physics": phys})
        place = next(i for i, name in enumerate(env.subtask_names) if name.startswith("place"))
        block = int(env.subtask_block[place])
        key = jax.random.PRNGKey(0)
        rec = {"task": a.task, "setting": setting, "envs": a.envs,
               "margin": margin(env, a.envs, key),
               "hold": [hold(env, a.envs, key, g, place) for g in GRIPS],
               "shake": [shake(env, a.envs, key, g, block) for g in GRIPS],
               "lift": lift(env, a.envs, key, block, [(g, dz, (0, 0, v), 3) for g in GRIPS
                                                       for dz in DZ for v in (0.5, 1.0)]),
               "lift_early": lift(env, a.envs, key, block, [(g, dz, (0, 0, 1), c)
                                                             for g in GRIPS
                                                             for dz in (0.0, 0.01)
                                                             for c in (1, 2)]),
               "lift_moving": lift(env, a.envs, key, block, [(g, 0.0, m, 3) for g in GRIPS
                                                              for m in MOVES]),
               "lift_weak": lift(env, a.envs, key, block, [(g, 0.0, m, c) for g in WEAK
                                                            for m, c in (((0, 0, 1), 3),
                                                                         ((1, 1, 1), 3),
                                                                         ((1, 1, 1), 1))])}
        print(json.dumps(rec), flush=True)
        recs.append(rec)
    tag = "" if a.settings == "default,6:2/4" else "_" + a.settings.translate(
        str.maketrans(":/,+", "--__"))
    path = Path(a.out) / f"uof_place_physics_{a.task}{tag}_cpu.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(recs, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

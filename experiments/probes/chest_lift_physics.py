"""Can a held block be lifted to ChestPickAndPlace's third subgoal (block and tip at the chest
top, z 0.3, finger width 0.03) the way a learnt policy would try it? The scripted controller of
``chest_pick_and_place`` under the default physics and under ``--substeps`` / ``--solver``
settings:

* **margin** — per subgoal, the closest the achieved goal gets to it (median over scripted
  episodes; the threshold is 0.03) and the episodes in which it comes within the threshold;
* **lift** — scripted until the *pick* subgoal is first achieved (as a policy in demonstration
  mode, which is handed the next subgoal at that step), then ``steps`` steps of a fixed action:
  straight up at z action 1 or 0.5, or straight at the chest top (the move clipped to the
  action box, a policy's greedy line), each with finger actions −1 (squeeze), −0.6, −0.3 or
  −0.143 (the target width 0.03: the block's own, no squeeze); the episodes whose block is
  still between the fingers (‖tip − block‖ < 0.02) and ≥ 0.05 m up, and those that achieve
  the third subgoal at some step of the move;
* **off_centre_grasp** — the fingers put around the resting block with the tip ``dx`` off its
  centre along x (across the closing direction, 0 … 2 cm) or ``dz`` above it (0 … 2 cm): the
  *pick* subgoal's 0.03 threshold admits such grasps, and trained policies make them
  (``experiments/probes/chest_grip_probe.py``); closed 3 steps (finger action −1 or −0.6), then 4 steps
  straight up at z action 1: the episodes whose block is ≥ 0.03 m up and still where it was
  grasped (within 0.015 m relative to the tip).

A setting ``…+padDX`` gives each finger two capsules at x = ±DX (``train.py --finger-pad DX``).

    python experiments/probes/chest_lift_physics.py [--settings default,6:2/4,pad0.0125] [--envs 48] [--out DIR]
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

from envs_mjx.core import where_batch  # noqa: E402
from mjxa2.cli import common as cli  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from uof_place_physics import physics  # noqa: E402

TASK = "chest_pick_and_place"
GRIPS = (-1.0, -0.6, -0.3, -1.0 + 0.03 / 0.035)   # the last targets the block's width (0.03)
MOVES = ("up1", "up0.5", "to_top")
OFFSETS = tuple((0.0, dz) for dz in (0.0, 0.01, 0.015, 0.0175, 0.0185, 0.02)) + tuple(
    (dx, 0.0) for dx in (0.005, 0.01, 0.0125, 0.015, 0.0175, 0.02))   # (dx, dz)
PICK, ABOVE = 1, 2                                   # subgoal indices: open, pick, above, drop


def setting_of(setting: str) -> dict | None:
    """``[PHYSICS][+padDX]`` → the run config's ``physics`` (``padDX``: ``finger_pad_dx``, as
    ``train.py --finger-pad DX``; alone it keeps the default physics). ValueError else."""
    parts = setting.split("+")
    pads = [x for x in parts if x.startswith("pad")]
    phys = physics("+".join(x for x in parts if not x.startswith("pad")) or "default")
    if not pads:
        return phys
    pad = float(pads[-1][3:])
    if len(pads) > 1 or not 0 < pad <= 0.03:
        raise ValueError(f"bad pad in {setting!r}")
    return {"substeps": None, "solver": None, **(phys or {}), "finger_pad_dx": pad}


def margin(env, n, key):
    """Per subgoal: median over episodes of min_t ‖ag − g_i(s_t)‖, and episodes within 0.03."""
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            g = jax.vmap(env.subgoals)(nxt)                           # (n, I, G)
            return nxt, jnp.linalg.norm(nxt.obs["achieved_goal"][:, None] - g, axis=-1)
        return jax.lax.scan(body, s, None, length=env.episode_length)[1]
    d = np.asarray(jax.jit(run)(key)).min(0)                          # (n, I)
    return {"min_distance": [round(float(v), 4) for v in np.median(d, 0)],
            "within_threshold": [int(v) for v in (d < 0.03).sum(0)]}


def lift(env, n, key, steps=8):
    """Per (move, grip): episodes (of ``n``) that reached pick, whose block is still held and
    ≥ 0.05 m up after ``steps`` steps of the move, and that achieved the third subgoal."""
    T = env.episode_length
    top_of = lambda st: env.top(st.info["chest_pos"])

    @jax.jit
    def run(move, grip):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def scripted(c, _):            # until pick is achieved, then hold the state
            s, done = c
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            nxt = where_batch(~done, nxt, s)
            g = jax.vmap(env.subgoals)(nxt)[:, PICK]
            return (nxt, done | env.goal_achieved(nxt.obs["achieved_goal"], g)), None
        (s, picked), _ = jax.lax.scan(scripted, (s, jnp.zeros(n, bool)), None, length=T)
        block = lambda s: jax.vmap(lambda st: env.object_pos(st.pipeline_state, "block"))(s)
        tip = lambda s: jax.vmap(lambda st: env.tip_pos(st.pipeline_state))(s)
        z0 = block(s)[:, 2]

        def act(s):
            straight = jnp.clip((jax.vmap(top_of)(s) - tip(s)) / env.scene.max_move, -1, 1)
            up = jnp.zeros_like(straight).at[:, 2].set(jnp.where(move == 1, 0.5, 1.0))
            xyz = jnp.where(move == 2, straight, up)
            return jnp.concatenate([xyz, jnp.full((n, 1), grip)], 1)

        def body(c, _):
            s, hit = c
            nxt = jax.vmap(env.step)(s, act(s))
            g = jax.vmap(env.subgoals)(nxt)[:, ABOVE]
            return (nxt, hit | env.goal_achieved(nxt.obs["achieved_goal"], g)), None
        (s, hit), _ = jax.lax.scan(body, (s, jnp.zeros(n, bool)), None, length=steps)
        held = (jnp.linalg.norm(tip(s) - block(s), axis=-1) < 0.02) & (block(s)[:, 2] > z0 + 0.05)
        return jnp.sum(picked), jnp.sum(picked & held), jnp.sum(picked & hit)
    out = []
    for m, name in enumerate(MOVES):
        for g in GRIPS:
            picked, held, hit = map(int, run(jnp.int32(m), jnp.float32(g)))
            out.append({"move": name, "grip": round(g, 3), "picked": picked, "held_up": held,
                        "above_chest_reached": hit})
    return out


def off_centre_grasp(env, n, key, close=3, steps=4):
    """Per (grip, dx, dz): episodes (of ``n``) whose block, grasped with the tip at its centre
    + (dx, 0, dz), is ≥ 0.03 m up and where it was grasped after ``steps`` steps straight up."""
    ga = env.gripper_qpos
    block = lambda s: jax.vmap(lambda st: env.object_pos(st.pipeline_state, "block"))(s)
    tip = lambda s: jax.vmap(lambda st: env.tip_pos(st.pipeline_state))(s)

    @jax.jit
    def run(grip, dx, dz):
        s = jax.vmap(env.reset)(jax.random.split(key, n))

        def put(st):
            b = env.object_pos(st.pipeline_state, "block")
            qpos = st.pipeline_state.qpos.at[ga:ga + 3].set(b + jnp.array([dx, 0.0, dz]))
            return st.replace(pipeline_state=env.physics_reset(qpos))
        s = jax.vmap(put)(s)
        z0, grasp = block(s)[:, 2], tip(s) - block(s)
        a = jnp.zeros((n, env.action_size)).at[:, -1].set(grip)
        s = jax.lax.fori_loop(0, close, lambda i, s: jax.vmap(env.step)(s, a), s)
        s = jax.lax.fori_loop(0, steps, lambda i, s: jax.vmap(env.step)(s, a.at[:, 2].set(1.0)), s)
        kept = jnp.linalg.norm(tip(s) - block(s) - grasp, axis=-1) < 0.015
        return jnp.sum(kept & (block(s)[:, 2] > z0 + 0.03))
    return [{"grip": g, "dx": dx, "dz": dz,
             "held": int(run(jnp.float32(g), jnp.float32(dx), jnp.float32(dz)))}
            for g in (-1.0, -0.6) for dx, dz in OFFSETS]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--settings", default="default,6:2/4",
                   help="comma-separated: default, SUBSTEPS:IT/LS, kpKP, padDX, or parts "
                        "joined by + (e.g. 6:2/4+pad0.0125)")
    p.add_argument("--envs", type=int, default=48)
    p.add_argument("--out", default="runs/probes", help="output folder")
    a = p.parse_args(argv)
    try:
        settings = {setting: setting_of(setting) for setting in a.settings.split(",")}
    except ValueError:
        p.error(f"--settings takes default, SUBSTEPS:IT/LS, kpKP, padDX or such parts joined "
                f"by + (e.g. default,6:2/4,pad0.0125), comma-separated, got {a.settings!r}")
    recs = []
    path = Path(a.out) / f"chest_lift_physics_{jax.default_backend()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    for setting, phys in settings.items():
        env = cli.make_env({"task": TASK, "physics": phys})
        key = jax.random.PRNGKey(0)
        rec = {"task": TASK, "setting": setting, "envs": a.envs,
               "margin": margin(env, a.envs, key), "lift": lift(env, a.envs, key),
               "off_centre_grasp": off_centre_grasp(env, a.envs, key)}
        recs.append(rec)
        print(json.dumps(rec), flush=True)
        path.write_text(json.dumps(recs, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

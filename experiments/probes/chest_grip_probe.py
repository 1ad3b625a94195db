"""What does a trained ChestPickAndPlace policy do with a held block? For every member of a run's
checkpoint, greedy (test-policy) episodes:

* **chain** — the demonstration-mode test of the loop (subgoals handed over in order as each is
  achieved, no exploration): per subgoal, the episodes that reach it; where the tip and the
  fingers are when the third subgoal (block and tip at the chest top) is handed over (median
  ‖tip − block‖, its z part, |x| and |y| parts — the fingers close along y — and the finger
  width); and while it is in force, the
  policy's mean finger action, the share of its steps with a finger action ≤ −0.3 (what a
  straight lift needs to hold the block, ``experiments/probes/chest_lift_physics.py``), the share with the
  block between the fingers (‖tip − block‖ < 0.02, width < 0.036) and the highest the block
  gets above the table;
* **handoff** — the scripted controller until *pick* is achieved (a firm grasp, finger action
  −1), then the policy with the third subgoal for ``--steps`` steps: the same numbers, and the
  episodes whose block is still held at the end and those that achieve the third subgoal.

    python experiments/probes/chest_grip_probe.py RUN [--episodes 30] [--steps 20] [--out FILE.json]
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
from mjxa2.core import checkpoint, runfiles  # noqa: E402
from mjxa2.a2 import loop  # noqa: E402

PICK, ABOVE = 1, 2
TABLE_Z = 0.175     # a block's centre on the table


def _summary(grip, held, block_z, mask):
    """Means over the (episode, step) entries of ``mask``."""
    n = max(int(mask.sum()), 1)
    rise = np.where(mask, block_z - TABLE_Z, -np.inf).max(axis=-1)
    seen = mask.any(axis=-1)
    return {"steps": int(mask.sum()),
            "mean_finger_action": round(float((grip * mask).sum() / n), 3),
            "finger_action_le_-0.3": round(float(((grip <= -0.3) & mask).sum() / n), 3),
            "block_held": round(float((held & mask).sum() / n), 3),
            "median_max_block_rise": round(float(np.median(rise[seen])), 4) if seen.any() else None}


def make_probe(env, agent, key, E, steps):
    """``agent_state -> record``; its two programs compile once for every member."""
    I, T = env.num_subgoals, env.episode_length
    rollout = loop.make_rollout(env, agent)
    sub = jax.vmap(env.subgoals)

    def parts(ag):
        block, tip, width = ag[..., 1:4], ag[..., 4:7], ag[..., 7]
        return (jnp.linalg.norm(tip - block, axis=-1) < 0.02) & (width < 0.036), block[..., 2]

    @jax.jit
    def chain(agent_state):
        ro = rollout(agent_state, key, jnp.ones(E, bool), jnp.zeros(E, jnp.int32))
        held, bz = parts(ro.achieved_goal[:, 1:])
        valid = jnp.arange(T)[None] < ro.length[:, None]
        reached = (ro.last_idx[:, None] > jnp.arange(I)[None]).at[:, I - 1].set(ro.reached_final)
        above = valid & (ro.goal_idx == ABOVE)
        ag0 = ro.achieved_goal[jnp.arange(E), jnp.argmax(above, axis=1)]   # at the handover
        gap = ag0[:, 4:7] - ag0[:, 1:4]
        return ro.action[..., 3], held, bz, above, reached, gap, ag0[:, 7]

    @jax.jit
    def handoff(agent_state):
        k_reset, k_act = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, E))

        def scripted(c, _):
            s, done = c
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            nxt = where_batch(~done, nxt, s)
            hit = env.goal_achieved(nxt.obs["achieved_goal"], sub(nxt)[:, PICK])
            return (nxt, done | hit), None
        (s, picked), _ = jax.lax.scan(scripted, (s, jnp.zeros(E, bool)), None, length=T)

        def body(c, k):
            s, hit = c
            a = agent.act(agent_state, s.obs["observation"], sub(s)[:, ABOVE], k, None)
            nxt = jax.vmap(env.step)(s, a)
            ag = nxt.obs["achieved_goal"]
            held, bz = parts(ag)
            hit = hit | env.goal_achieved(ag, sub(nxt)[:, ABOVE])
            return (nxt, hit), (a[:, 3], held, bz)
        (s, hit), (grip, held, bz) = jax.lax.scan(body, (s, jnp.zeros(E, bool)),
                                                  jax.random.split(k_act, steps))
        return picked, hit, grip.T, held.T, bz.T

    return lambda agent_state: _record(chain(agent_state), handoff(agent_state))


def _record(chain_out, handoff_out):
    grip, held, bz, mask, reached, gap, width = map(np.asarray, chain_out)
    handed = mask.any(axis=1)
    med = lambda x: round(float(np.median(x[handed])), 4) if handed.any() else None
    out = {"chain": {"reached": [int(v) for v in reached.sum(0)],
                     "at_handover": {"tip_block_distance": med(np.linalg.norm(gap, axis=-1)),
                                     "tip_above_block": med(gap[:, 2]),
                                     "tip_block_abs_x": med(np.abs(gap[:, 0])),
                                     "tip_block_abs_y": med(np.abs(gap[:, 1])),
                                     "finger_width": med(width)},
                     "while_above_chest": _summary(grip, held, bz, mask)}}
    picked, hit, grip, held, bz = map(np.asarray, handoff_out)
    mask = np.broadcast_to(picked[:, None], grip.shape)
    out["handoff"] = {"picked": int(picked.sum()), "above_chest_reached": int((hit & picked).sum()),
                      "held_at_end": int((held[:, -1] & picked).sum()),
                      "steps": _summary(grip, held, bz, mask)}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--out", default=None, help="JSON file (default: RUN/grip_probe.json)")
    a = p.parse_args(argv)
    run = Path(a.run)
    if not checkpoint.has_checkpoint(run):
        p.error(f"{run} has no checkpoint ({checkpoint.CHECKPOINT})")
    cfg = runfiles.load_config(run)
    if cfg.get("task") != "chest_pick_and_place":
        p.error(f"{run} is a {cfg.get('task')} run; this probe takes chest_pick_and_place runs")
    if a.episodes < 1 or a.steps < 1:
        p.error("--episodes and --steps must be >= 1")
    env = cli.make_env(cfg)
    agent, state = cli.load_a2_checkpoint(run, cfg, env)
    epoch = int(np.asarray(state.epoch)[0])
    recs = []
    probe = make_probe(env, agent, jax.random.PRNGKey(0), a.episodes, a.steps)
    for m, member in enumerate(cfg["members"]):
        agent_state = jax.tree.map(lambda x: x[m], state.agent)
        rec = {"member": member, "epoch": epoch,
               **probe(agent_state)}
        recs.append(rec)
        print(json.dumps(rec), flush=True)
    path = Path(a.out) if a.out else run / "grip_probe.json"
    path.write_text(json.dumps(recs, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

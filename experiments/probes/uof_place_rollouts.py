"""How a UOF run's option does on *place* in its own training episodes:
``python experiments/probes/uof_place_rollouts.py RUN [--physics default|6:2/4|kp1000] [--greedy]``.

From the run's checkpoint, each member's demonstrated training rollout (every episode follows
the chain grasp → place → end, end goal only) with the run's low-level exploration (AE from
the saved success rates; ``--greedy``: none), under the run's physics or, with ``--physics``,
another one (does the policy place better under dynamics it was not trained on?). Per member,
of the episodes whose grasp subtask was achieved:

* **outcome** — placed; never lifted the moved block (1 cm); lifted and **dropped** it (tip −
  block moved ≥ 0.015 from where grasp was achieved, and the block back on the table) — of
  those, how many with the fingers commanded open at the step it left them, how many slid out
  downwards (7.5 mm or more), how many were within 1 cm of another block; carried at the end;
  other;
* **why** — the tip's height above the block centre where grasp was achieved and its |x|, |y|
  off the centre (medians, dropped vs kept episodes; the grasp threshold 0.02 admits up to 2 cm;
  the fingers close along y, so |x| is how far along the block's faces they hold it), the steps
  from then to the one the block left the fingers (0: the first place step), that step's z and
  sideways ‖(x, y)‖ actions (and the sideways one while carrying), the finger action while
  carrying and, in dropped episodes, one step before the loss and at it (−1 closed, 0 the
  block's width), the finger slack (width − block width; ≈ 0 squeezing it) where grasp was
  achieved, one step before the loss and at it, and the moved block's tilt (degrees off flat)
  where grasp was achieved and one step before the loss;
* **place** — median steps from grasp to place, and at the place step closest to g_place the
  median ‖m_L − g_place‖ (threshold 0.02) and its parts (tip, width, moved and other blocks).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

HELD = 0.015    # tip − block farther than this from where grasp was achieved: off the fingers
ON_TABLE, LIFTED = 0.005, 0.01  # block z above its rest on the table: back down; lifted
NEAR = 0.01                     # centre distance beyond touching: "at the other block"


def tilt_deg(quat):
    """Degrees between the world z axis and the nearest of a box's axes (0: flat on a face)."""
    w, x, y, z = np.moveaxis(np.asarray(quat), -1, 0)
    row = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])
    return np.degrees(np.arccos(np.clip(np.abs(row).max(0), 0.0, 1.0)))


def classify(out, env, place: int, block: int) -> dict:
    """Per-episode place outcome of one member's rollout ``out`` (arrays, (E, T, ...)); with
    ``obs_all`` (the stacking observation: gripper 8, then 16 per block with its quaternion at
    6:10) also the moved block's tilt."""
    from envs_mjx.gripper import scene

    option, achieved = np.asarray(out["option"]), np.asarray(out["achieved"])
    ag = np.asarray(out["ag_all"])[:, 1:]                   # m_L after each step
    goal = np.asarray(out["goal"])                          # the chosen option's g_L
    tip, pos = ag[..., :3], ag[..., 4 + 3 * block:7 + 3 * block]
    in_place = option == place
    reached = in_place.any(1)
    e = np.arange(option.shape[0])
    start = np.where(reached, in_place.argmax(1), 0)         # the step after grasp was achieved
    t_grasp = np.maximum(start - 1, 0)                       # the step grasp was achieved
    grasp = (tip - pos)[e, t_grasp]                          # tip − block there
    held = np.linalg.norm(tip - pos - grasp[:, None], axis=-1) < HELD
    rest = scene.TABLE_Z + env.block_half()[block, 2]
    on_table, up = pos[..., 2] < rest + ON_TABLE, pos[..., 2] > rest + LIFTED
    done = in_place & achieved
    placed = done.any(1)
    first_done = np.where(placed, done.argmax(1), option.shape[1])
    t = np.arange(option.shape[1])[None]
    before = in_place & (t < first_done[:, None])
    was_up = np.maximum.accumulate(before & up, axis=1)
    lifted = was_up[:, -1] & reached & ~placed
    dropped = lifted & (before & was_up & ~held & on_table).any(1)
    carried = lifted & ~dropped & held[:, -1] & up[:, -1]
    lost = before & was_up & ~held                          # the step the block left the fingers
    t_lost = lost.argmax(1)
    t_before = np.maximum(t_lost - 1, 0)                     # the step before
    action = np.asarray(out["action"])
    grip = action[..., -1]
    opened = grip[e, t_lost] > 0
    carrying = before & was_up & held
    blocks = ag[..., 4:].reshape(*ag.shape[:2], -1, 3)
    gap = np.linalg.norm(np.delete(blocks, block, axis=2) - pos[..., None, :], axis=-1).min(-1)
    near = gap[e, t_before] < 2 * env.block_half()[block, 0] + NEAR
    slid = tip[e, t_lost, 2] - pos[e, t_lost, 2] - grasp[:, 2]
    fell = slid > HELD / 2                                    # it left them downwards
    grasp_dz = grasp[:, 2]                                   # tip above the block centre
    dz_action = action[e, t_lost, 2]
    xy_action = np.linalg.norm(action[..., :2], axis=-1)     # sideways speed
    # finger width (pad to pad) minus the block's width: ≈ 0 squeezing it, > 0 the fingers apart
    slack = ag[..., 3] - 2 * env.block_half()[block, 1]
    kept = reached & ~dropped
    tilt = None
    if "obs_all" in out:
        q0 = 8 + 16 * block + 6
        tilt = tilt_deg(np.asarray(out["obs_all"])[:, 1:, q0:q0 + 4])   # after each step
    dist = np.where(in_place, np.linalg.norm(ag - goal, axis=-1), np.inf)
    best = dist.argmin(1)
    diff = (ag - goal)[e, best]
    others = np.delete(diff[:, 4:].reshape(len(e), -1, 3), block, axis=1).reshape(len(e), -1)
    med_of = lambda x: round(float(np.median(x)), 4) if x.size else None
    med = lambda x: round(float(np.median(x[reached])), 4) if reached.any() else None
    return {"grasped": int(reached.sum()), "placed": int(placed.sum()),
            "never_lifted": int((reached & ~placed & ~lifted).sum()),
            "dropped": int(dropped.sum()), "dropped_fingers_opening": int((dropped & opened).sum()),
            "dropped_at_other_block": int((dropped & near).sum()),
            "dropped_fell_below": int((dropped & fell).sum()),
            "grasp_tip_above_centre": {
                "dropped": med_of(grasp_dz[dropped]),
                "kept": med_of(grasp_dz[kept])},
            "block_tilt_deg": None if tilt is None else {
                "at_grasp_dropped": med_of(tilt[e, t_grasp][dropped]),
                "at_grasp_kept": med_of(tilt[e, t_grasp][kept]),
                "before_loss": med_of(tilt[e, t_before][dropped]),
                "carrying_kept": med_of(tilt[carrying & ~dropped[:, None]])},
            "grasp_tip_off_centre_xy": {            # |x|, |y| of tip − block at the grasp
                "dropped": [med_of(np.abs(grasp[dropped, i])) for i in (0, 1)],
                "kept": [med_of(np.abs(grasp[kept, i])) for i in (0, 1)]},
            "z_action_when_lost": med_of(dz_action[dropped]),
            "xy_action": {"when_lost": med_of(xy_action[e, t_lost][dropped]),   # ‖(a_x, a_y)‖
                          "carrying": med_of(xy_action[carrying])},
            "finger_slack": {                       # width − block width, median (m)
                "at_grasp_dropped": med_of(slack[e, t_grasp][dropped]),
                "at_grasp_kept": med_of(slack[e, t_grasp][kept]),
                "before_loss": med_of(slack[e, t_before][dropped]),
                "at_loss": med_of(slack[e, t_lost][dropped])},
            "steps_from_grasp_to_loss": med_of((t_lost - start)[dropped]),
            "carried": int(carried.sum()),
            "median_grip_carrying": med_of(grip[carrying]),
            "grip_dropped": {"before_loss": med_of(grip[e, t_before][dropped]),
                             "at_loss": med_of(grip[e, t_lost][dropped])},
            "lifted_other": int((lifted & ~dropped & ~carried).sum()),
            "median_steps_to_place": (int(np.median((first_done - start)[placed]))
                                      if placed.any() else None),
            "closest": {"distance": med(dist[e, best]),
                        "tip": med(np.linalg.norm(diff[:, :3], axis=-1)),
                        "width": med(np.abs(diff[:, 3])),
                        "moved_block": med(np.linalg.norm(diff[:, 4 + 3 * block:7 + 3 * block],
                                                          axis=-1)),
                        "other_blocks": med(np.linalg.norm(others, axis=-1))}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--physics", default=None,
                   help="default | SUBSTEPS:IT/LS | kpKP | SUBSTEPS:IT/LS+kpKP (default: the run's)")
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--greedy", action="store_true", help="no exploration noise")
    p.add_argument("--out", default=None, help="JSON-lines file to append the record to")
    args = p.parse_args(argv)
    import eval as ev
    import jax
    import jax.numpy as jnp
    from mjxa2.cli import common as cli
    from mjxa2.uof import framework as uof, runs
    from uof_place_physics import physics, setting_of

    try:
        other = None if args.physics is None else physics(args.physics)
    except ValueError:
        p.error(f"--physics takes default, SUBSTEPS:IT/LS, kpKP or both joined by + (e.g. 6:2/4, "
                f"kp1000, 6:2/4+kp1000), got {args.physics!r}")
    run = Path(args.run)
    cfg, env, state, task, low, high, _ = ev.load_uof_run(run)
    trained = cfg.get("physics")
    setting = args.physics or setting_of(trained)
    if args.physics is not None:
        env = cli.make_env({"task": cfg["task"], "physics": other})
        task, low, high, _, _ = runs.from_config(cfg, env)
    place = next(i for i, name in enumerate(env.subtask_names) if name.startswith("place"))
    block = int(env.subtask_block[place])
    rollout = jax.jit(uof.make_rollout(task, low, high, env.episode_length, False))
    epoch = int(np.asarray(state.epoch)[0])
    rec = {"run": str(run), "epoch": epoch, "physics": setting, "episodes": args.episodes,
           "exploration": "none" if args.greedy else "the run's",
           "trained_physics": trained or "default", "members": []}
    for m, member in enumerate(cfg["members"]):
        one = lambda t: jax.tree.map(lambda x: x[m], t)
        ex = (None if args.greedy else
              low.exploration(state.success[m], state.env_steps[m], state.hp.adaptive[m] > 0.5))
        out = rollout(one(state.low), one(state.high), jax.random.PRNGKey(args.seed),
                      jnp.ones(args.episodes, bool), ex, None, False)
        r = {"seed": member["seed"], **classify(out, env, place, block)}
        rec["members"].append(r)
        print(f"{run.name} epoch {epoch}, seed {r['seed']}, physics {setting}"
              f"{', greedy' if args.greedy else ''}: of {r['grasped']}/{args.episodes} grasped, "
              f"placed {r['placed']}, dropped {r['dropped']} (fell below the fingers "
              f"{r['dropped_fell_below']}); grasp tip above the block centre "
              f"{r['grasp_tip_above_centre']}", flush=True)
        print("  " + json.dumps(r), flush=True)
    if args.out:
        with open(args.out, "a") as f:
            f.write(json.dumps(rec) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

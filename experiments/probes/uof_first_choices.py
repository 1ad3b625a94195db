"""Which subtask the greedy high level of a UOF run picks first, and how often it never
switches: ``python experiments/probes/uof_first_choices.py RUN [--episodes 30] [--seed 7]``.

Runs the run's test rollout (greedy, the end-subtask goal, no demonstrations) from its
checkpoint, per member, and prints the histogram of the first high-level choice over the
subtask names and the share of episodes whose first option is never achieved (the rollout
only chooses again once the current option's goal is reached). Then, for the universal
high level, its values at the reset states: Q(s0, g_H of subtask j, ·), the min of the twin
heads averaged over the episodes, one row per subtask goal j (the greedy first choice for
that goal is the row's largest; all near the clip floor −T: no signal yet)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=7)
    args = p.parse_args(argv)
    import eval as ev
    from mjxa2.uof import framework as uof
    import jax
    import jax.numpy as jnp

    run = Path(args.run)
    cfg, env, state, task, low, high, ucfg = ev.load_uof_run(run)
    rollout = jax.jit(uof.make_rollout(task, low, high, ucfg.test_steps, ucfg.separated))
    names = getattr(env, "subtask_names", [str(i) for i in range(task.num_options)])
    print(f"{run}: epoch {int(np.asarray(state.epoch)[0])}, {args.episodes} greedy test episodes "
          f"of {ucfg.test_steps} steps per member")
    for i, member in enumerate(cfg["members"]):
        one = lambda t: jax.tree.map(lambda x: x[i], t)
        out = rollout(one(state.low), one(state.high), jax.random.PRNGKey(args.seed),
                      jnp.zeros(args.episodes, bool))
        first = np.asarray(out["option"])[:, 0]
        stuck = ~np.asarray(out["achieved"]).any(axis=1)
        hist = ", ".join(f"{n}: {int(c)}" for n, c in zip(names, np.bincount(first, minlength=len(names))))
        print(f"member {i} {member}: first choice {hist}; first option never achieved in "
              f"{stuck.mean():.2f}; success {np.asarray(out['high_success']).mean():.2f}")
        if ucfg.separated or task.subtask_high_goal is None:
            continue
        s0 = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(args.seed), args.episodes))
        obs = s0.obs["observation"]
        for j, name in enumerate(names):
            g = jax.vmap(task.subtask_high_goal)(s0, jnp.full(args.episodes, j))
            q = np.asarray(high.q_values(one(state.high), obs, g)).mean(axis=0)
            print(f"  Q(s0, g_H of {name} {np.asarray(g[0]).astype(int).tolist()}, ·): "
                  + "  ".join(f"{n} {v:6.1f}" for n, v in zip(names, q)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

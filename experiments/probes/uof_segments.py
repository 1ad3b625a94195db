"""What the option segments of a UOF run's training episodes are made of:
``python experiments/probes/uof_segments.py RUN [--episodes 64] [--seed 0] [--member 0]``.

From the run's checkpoint, one member's demonstrated training rollout (every episode follows
its abstract demonstration, no exploration noise), with each episode's high-level goal sampled
among its chain's subtasks and with the end goal only: per option, the segments chosen and how
many of them start where the option's goal already holds (each such choice runs one low-level
step; they get no replay row, Algorithm 2's "while not low level goal
achieved" running no step for them)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--member", type=int, default=0)
    args = p.parse_args(argv)
    import eval as ev
    from mjxa2.uof import framework as uof
    import jax
    import jax.numpy as jnp

    run = Path(args.run)
    cfg, env, state, task, low, high, ucfg = ev.load_uof_run(run)
    one = lambda t: jax.tree.map(lambda x: x[args.member], t)
    names = getattr(env, "subtask_names", [str(i) for i in range(task.num_options)])
    print(f"{run}: epoch {int(np.asarray(state.epoch)[0])}, member {args.member} "
          f"{cfg['members'][args.member]}, {args.episodes} demonstrated training episodes of "
          f"{env.episode_length} steps")
    for sample in (True, False):
        rollout = jax.jit(uof.make_rollout(task, low, high, env.episode_length, False))
        out = rollout(one(state.low), one(state.high), jax.random.PRNGKey(args.seed),
                      jnp.ones(args.episodes, bool), sample_goals=sample)
        starts = np.asarray(out["new"]).copy()
        starts[:, 0] = True
        option, pre = np.asarray(out["option"]), np.asarray(out["pre_achieved"])
        print(f"high-level goal {'sampled among the chain' if sample else 'the end subtask'}: "
              f"{starts.sum() / args.episodes:.1f} segments per episode, high-level success "
              f"{np.asarray(out['high_success']).mean():.2f}")
        for i, name in enumerate(names):
            mine = starts & (option == i)
            print(f"  {name}: {int(mine.sum())} segments, {int((mine & pre).sum())} of them "
                  f"chosen where its goal already held")
    return 0


if __name__ == "__main__":
    sys.exit(main())

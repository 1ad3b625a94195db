"""Abstract demonstrations: which episodes are demonstrated, the subgoal schedule, and the
trajectory rows an episode leaves in the replay buffer (thesis 4.2.3, Algorithm 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

VARIANTS = ("vanilla", "ad", "adae")


def uses_demos(variant: str) -> bool:
    return variant in ("ad", "adae")


def uses_adaptive_exploration(variant: str) -> bool:
    return variant == "adae"


def demo_mask(num_episodes: int, eta: jax.Array) -> jax.Array:
    """Which of a cycle's episodes are demonstrated: the last ``round(η M2)`` of them, as the
    authors' code does (η = 0.75, M2 = 16 → 12 episodes)."""
    n_demo = jnp.round(eta * num_episodes).astype(jnp.int32)
    return jnp.arange(num_episodes) >= num_episodes - n_demo


def initial_subgoal(demo: jax.Array, num_subgoals: int) -> jax.Array:
    """Index of the first desired goal: subgoal 0 when demonstrated, else the final goal."""
    return jnp.where(demo, 0, num_subgoals - 1).astype(jnp.int32)


def advance_subgoal(idx: jax.Array, achieved: jax.Array, demo: jax.Array, num_subgoals: int):
    """On reaching the current subgoal of a demonstrated episode, move to the next one."""
    return jnp.where(demo & achieved & (idx < num_subgoals - 1), idx + 1, idx).astype(jnp.int32)


def episode_rows(goal_idx: jax.Array, goals: jax.Array, length: jax.Array,
                 num_subgoals: int, extrapolate: bool = True):
    """Trajectory rows of one episode from its per-step subgoal index.

    Args:
      goal_idx: ``(T,)`` index of the subgoal pursued at each step (non-decreasing).
      goals: ``(T, goal_size)`` desired goal at each step.
      length: valid steps L.
      extrapolate: trajectory extrapolation (thesis 4.2.3): each row starts at 0, so the steps
        that reached earlier subgoals are relabelled to the later one; otherwise rows are the
        disjoint segments.
    Returns ``(start[R], end[R], goal[R, g], n_rows)`` with R = ``num_subgoals``; row r covers
    subgoal ``goal_idx[0] + r``. An episode of length 0 (dropped, e.g. a physics fault) has no
    row.
    """
    t = jnp.arange(goal_idx.shape[0])
    valid = t < length
    first = goal_idx[0]
    last = goal_idx[jnp.maximum(length - 1, 0)]
    n_rows = jnp.where(length > 0, last - first + 1, 0)
    r = jnp.arange(num_subgoals)
    k = first + r
    # end of the segment of subgoal k: one past the last valid step that pursued it
    in_seg = (goal_idx[None, :] == k[:, None]) & valid[None, :]
    seg_end = jnp.max(jnp.where(in_seg, t[None, :] + 1, 0), axis=1)
    seg_start = jnp.concatenate([jnp.zeros((1,), seg_end.dtype), seg_end[:-1]])
    start = jnp.zeros_like(seg_end) if extrapolate else seg_start
    goal = goals[jnp.maximum(seg_end - 1, 0)]
    ok = r < n_rows
    return (jnp.where(ok, start, 0).astype(jnp.int32), jnp.where(ok, seg_end, 0).astype(jnp.int32),
            jnp.where(ok[:, None], goal, 0.0), n_rows.astype(jnp.int32))

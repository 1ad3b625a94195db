"""Universal option framework (thesis ch. 5, Algorithm 2): the pieces shared by its levels.

The low level is one goal-conditioned policy (the universal option) whose goal is the subgoal of
the subtask chosen by the high level. Its episodes are stored whole in the replay buffer with one
trajectory row per *option segment* — the steps during which one high-level action was in force
— so that HER (``future``) relabels a step only with goals achieved later in the same segment
and never across an option boundary (the authors sample their 4 hindsight goals within each
segment; original-code-notes.md, UOF).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def segment_rows(new_segment: jax.Array, goal: jax.Array, length: jax.Array, max_rows: int):
    """Trajectory rows ``(start_k, end_k, subgoal_k)`` of one episode's option segments.

    ``new_segment[t]`` (T,) is True where a high-level action is chosen at step t (step 0
    always starts one), ``goal[t]`` (T, G) is the low-level goal in force at step t, ``length``
    the valid steps. Segment k covers transitions ``[start_k, end_k)``, ``end_k`` being the
    next start (or ``length``). Returns ``row_start (R,), row_end (R,), row_goal (R, G),
    n_rows``; segments beyond ``max_rows`` are dropped, so ``max_rows`` should bound the
    options per episode.
    """
    t = jnp.arange(new_segment.shape[0])
    starts = (new_segment | (t == 0)) & (t < length)
    seg = jnp.cumsum(starts) - 1
    n = jnp.sum(starts)
    at = jnp.where(starts, seg, max_rows)              # out of range: dropped
    row_start = jnp.full(max_rows, length, jnp.int32).at[at].set(t, mode="drop")
    ends_of = jnp.where(starts & (seg >= 1), seg - 1, max_rows)   # a start ends the previous
    row_end = jnp.full(max_rows, length, jnp.int32).at[ends_of].set(t, mode="drop")
    row_goal = jnp.zeros((max_rows, goal.shape[-1]), goal.dtype).at[at].set(goal, mode="drop")
    return row_start, row_end, row_goal, jnp.minimum(n, max_rows).astype(jnp.int32)

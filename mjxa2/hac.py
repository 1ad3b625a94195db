"""The HAC baseline's high-level transitions (Levy et al., 2019; thesis 5.4.3, Fig. 5.8).

HAC's high level proposes a *continuous* subgoal — a point of the low-level goal space — and the
low level has H steps to reach it. Three kinds of high-level transitions make the level learn
while the level below is still changing:

* **hindsight action**: the action stored is the low-level goal actually *achieved* after the
  H steps, not the one proposed, so the transition is as if the low level were optimal;
* **hindsight goal**: HER on the high level's own goal (done by the replay buffer's rows);
* **subgoal testing**: with probability λ the low level runs without noise; if it then misses
  the proposed subgoal, a transition with the *proposed* action, reward −H and no bootstrap is
  added, so that unreachable subgoals look bad.

Values are clipped to [−H, 0] (Levy et al.). As in the thesis, demonstrated episodes propose
the correct next subgoal (abstract demonstrations), for a fair comparison with UOF.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

SUBGOAL_TEST_PROB = 0.3   # λ of Levy et al.


class HighStep(NamedTuple):
    """One high-level decision of HAC and its outcome after the low level's attempts."""
    obs: jax.Array            # s
    goal: jax.Array           # g_H, the high level's desired goal
    proposed: jax.Array       # subgoal proposed by the high level
    achieved: jax.Array       # low-level goal achieved when the attempts ended
    next_obs: jax.Array       # s'
    reward: jax.Array         # high-level reward of s' under g_H (0 reached, −1 otherwise)
    testing: jax.Array        # subgoal-testing decision (low level ran greedily)
    subgoal_reached: jax.Array


class HighTransitions(NamedTuple):
    obs: jax.Array
    goal: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    discount: jax.Array
    weight: jax.Array         # 0 for a transition that does not exist


def transitions(step: HighStep, horizon: int) -> HighTransitions:
    """The hindsight-action transition and the subgoal-testing penalty of one step, stacked
    on a new leading axis of 2 (the penalty has weight 0 unless a test failed)."""
    goal_reached = step.reward >= 0
    hindsight = HighTransitions(step.obs, step.goal, step.achieved, step.reward, step.next_obs,
                                1.0 - goal_reached.astype(jnp.float32),
                                jnp.ones_like(step.reward))
    failed_test = step.testing & ~step.subgoal_reached
    penalty = HighTransitions(step.obs, step.goal, step.proposed,
                              jnp.full_like(step.reward, -float(horizon)), step.next_obs,
                              jnp.zeros_like(step.reward), failed_test.astype(jnp.float32))
    return jax.tree.map(lambda a, b: jnp.stack([a, b]), hindsight, penalty)


def choose_testing(key: jax.Array, shape=()) -> jax.Array:
    """Whether each high-level step tests its subgoal (probability λ)."""
    return jax.random.uniform(key, shape) < SUBGOAL_TEST_PROB

"""Abstract demonstrations (rows, schedule) and the exploration formulas of Eq. 4.7–4.11."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxa2.a2 import demos as a2
from mjxa2.core import explore


def test_demo_mask_follows_the_authors_code():
    m = np.asarray(a2.demo_mask(16, jnp.float32(0.75)))
    assert m.sum() == 12 and not m[:4].any() and m[4:].all()
    assert np.asarray(a2.demo_mask(16, jnp.float32(0.0))).sum() == 0
    assert np.asarray(a2.demo_mask(16, jnp.float32(1.0))).sum() == 16


def test_subgoal_schedule():
    demo = jnp.array([True, True, False])
    idx = a2.initial_subgoal(demo, 3)
    np.testing.assert_array_equal(idx, [0, 0, 2])
    idx = a2.advance_subgoal(idx, jnp.array([True, False, True]), demo, 3)
    np.testing.assert_array_equal(idx, [1, 0, 2])
    idx = a2.advance_subgoal(jnp.array([2, 2, 2]), jnp.ones(3, bool), demo, 3)
    np.testing.assert_array_equal(idx, [2, 2, 2])  # the final subgoal stays


def rows(idx, length, extrapolate, num_subgoals=3):
    idx = jnp.asarray(idx, jnp.int32)
    goals = jnp.stack([idx, -idx], -1).astype(jnp.float32)
    s, e, g, n = a2.episode_rows(idx, goals, jnp.int32(length), num_subgoals, extrapolate)
    n = int(n)
    return [(int(s[r]), int(e[r]), tuple(np.asarray(g[r]).tolist())) for r in range(n)], np.asarray(s[n:])


def test_trajectory_extrapolation_rows():
    # subgoal 0 for steps 0-2, subgoal 1 for 3-6, subgoal 2 for 7-9
    idx = [0, 0, 0, 1, 1, 1, 1, 2, 2, 2]
    got, rest = rows(idx, 10, True)
    assert got == [(0, 3, (0, 0)), (0, 7, (1, -1)), (0, 10, (2, -2))]
    got, _ = rows(idx, 10, False)
    assert got == [(0, 3, (0, 0)), (3, 7, (1, -1)), (7, 10, (2, -2))]
    # terminated after 8 steps; plain episode on the final goal
    got, _ = rows(idx, 8, True)
    assert got == [(0, 3, (0, 0)), (0, 7, (1, -1)), (0, 8, (2, -2))]
    got, rest = rows([2] * 10, 10, True)
    assert got == [(0, 10, (2, -2))] and np.all(rest == 0)
    # an episode that never left subgoal 0
    got, _ = rows([0] * 10, 6, True)
    assert got == [(0, 6, (0, 0))]


def test_polyak_success_eq_4_7():
    S = jnp.array([0.0, 0.5, 1.0])
    s = jnp.array([1.0, 1.0, 0.0])
    np.testing.assert_allclose(explore.update_success(S, s, 0.3), [0.3, 0.65, 0.7])
    np.testing.assert_allclose(explore.update_success(S, s, 0.3, "mean"), s)
    with pytest.raises(ValueError, match="valid: polyak, mean"):
        explore.update_success(S, s, 0.3, "median")


def test_exploration_formulas():
    S = jnp.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(explore.adaptive_epsilon(S), [1.0, 0.525, 0.05])      # Eq. 4.8
    eps, sigma = explore.adaptive_gaussian(S)                                        # Eq. 4.10
    np.testing.assert_allclose(eps, [0.2, 0.1, 0.0])
    np.testing.assert_allclose(sigma, [0.05, 0.025, 0.0])
    np.testing.assert_allclose(explore.adaptive_std(jnp.array([2.0, 2.0, 2.0]), S), [2.0, 1.0, 0.0])
    np.testing.assert_allclose(explore.exp_decay_epsilon(0), 1.0)
    np.testing.assert_allclose(explore.exp_decay_epsilon(5e5), 0.05 + 0.95 / np.e, rtol=1e-6)
    np.testing.assert_allclose(explore.exp_decay_epsilon(1e8), 0.05, rtol=1e-6)


def test_epsilon_greedy_frequencies():
    q = jnp.tile(jnp.array([0.0, 1.0, 0.0]), (20000, 1))
    a = np.asarray(explore.epsilon_greedy(jax.random.PRNGKey(0), q, 0.3))
    # greedy action 1 with prob 0.7 + 0.3/3
    assert abs((a == 1).mean() - 0.8) < 0.01 and abs((a == 0).mean() - 0.1) < 0.01
    assert np.all(np.asarray(explore.epsilon_greedy(jax.random.PRNGKey(1), q, 0.0)) == 1)


def test_plain_mean_is_polyak_with_rate_one():
    """Fig. 4.7's "no Polyak averaging" is τ_S = 1, so it sweeps as a grid leaf."""
    S, s = jnp.array([0.2, 0.9]), jnp.array([0.6, 0.1])
    np.testing.assert_allclose(explore.update_success(S, s, 1.0), explore.update_success(S, s, 0.3, "mean"))

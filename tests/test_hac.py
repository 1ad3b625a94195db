"""HAC's high-level transitions (Levy et al., 2019)."""

import jax
import jax.numpy as jnp
import numpy as np

from mjxa2 import hac


def _step(testing, reached, reward):
    return hac.HighStep(obs=jnp.ones((2, 3)), goal=jnp.zeros((2, 4)),
                        proposed=jnp.full((2, 4), 0.5), achieved=jnp.full((2, 4), 0.1),
                        next_obs=2 * jnp.ones((2, 3)), reward=jnp.array(reward, jnp.float32),
                        testing=jnp.array(testing), subgoal_reached=jnp.array(reached))


def test_hindsight_action_stores_the_achieved_subgoal():
    tr = hac.transitions(_step([False, False], [False, True], [-1.0, 0.0]), horizon=10)
    np.testing.assert_allclose(tr.action[0], 0.1)        # achieved, not proposed
    np.testing.assert_allclose(tr.reward[0], [-1.0, 0.0])
    np.testing.assert_allclose(tr.discount[0], [1.0, 0.0])  # reaching g_H ends the bootstrap
    np.testing.assert_allclose(tr.weight[1], 0.0)         # no test, no penalty


def test_a_failed_subgoal_test_is_penalised_with_the_proposed_action():
    tr = hac.transitions(_step([True, True], [False, True], [-1.0, -1.0]), horizon=10)
    np.testing.assert_allclose(tr.weight[1], [1.0, 0.0])  # only the missed subgoal
    np.testing.assert_allclose(tr.action[1], 0.5)
    np.testing.assert_allclose(tr.reward[1], -10.0)
    np.testing.assert_allclose(tr.discount[1], 0.0)


def test_testing_probability():
    p = float(jnp.mean(hac.choose_testing(jax.random.PRNGKey(0), (20000,))))
    assert abs(p - 0.3) < 0.02

"""GIOL (thesis Eq. 5.4–5.5): the option value upon arrival and the update."""

import jax
import jax.numpy as jnp
import numpy as np

from mjxa2.agents import giol


def _batch(n=4, obs=3, goal=2, seed=0):
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    return giol.HighTransition(
        obs=jax.random.normal(k[0], (n, obs)), goal=jnp.round(jax.random.uniform(k[1], (n, goal))),
        action=jnp.arange(n) % 3, reward=-jnp.ones(n).at[0].set(0.0),
        option_done=jnp.array([0.0, 1.0, 0.0, 1.0])[:n],
        next_obs=jax.random.normal(k[2], (n, obs)), discount=jnp.ones(n))


def test_target_equals_hand_computed_value():
    b = _batch()
    # twin target heads over 3 options for 4 transitions
    q1 = jnp.array([[-1.0, -2.0, -3.0], [-4.0, -0.5, -6.0], [-2.0, -2.0, -1.0], [-9.0, -8.0, -70.0]])
    q2 = q1 + jnp.array([[0.5, -0.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -0.5], [0.0, 0.0, 0.0]])
    y = giol.giol_target(b, jnp.stack([q1, q2]), gamma=0.9, value_clip=(-50.0, 0.0))
    # min twin: [-1,-2.5,-3], [-4,-0.5,-6], [-2,-2,-1.5], [-9,-8,-70]; actions 0,1,2,0
    # b=0 -> q(s',a); b=1 -> max_a' q(s',a')
    u = np.array([-1.0, -0.5, -1.5, -8.0])
    r = np.array([0.0, -1.0, -1.0, -1.0])
    np.testing.assert_allclose(y, np.clip(r + 0.9 * u, -50, 0), rtol=1e-6)
    # clipping: a huge negative arrival value stays at -T
    y2 = giol.giol_target(b._replace(option_done=jnp.zeros(4)), jnp.stack([q1, q1]) * 10, 0.9,
                          (-25.0, 0.0))
    assert float(y2[3]) == -25.0


def test_update_reduces_td_loss_on_a_fixed_batch():
    agent = giol.make_giol(3, 2, 3, giol.GIOLConfig(hidden=(32, 32)))
    state = agent.init(jax.random.PRNGKey(1))
    b = _batch(n=64, seed=2)._replace(action=jnp.arange(64) % 3,
                                      option_done=(jnp.arange(64) % 2).astype(jnp.float32),
                                      reward=-(jnp.arange(64) % 2).astype(jnp.float32),
                                      discount=jnp.zeros(64))   # y = r: a fixed target
    loss0 = agent.td_loss(state.params, state.target_params, state.norm, b)[0]
    step = jax.jit(agent.update)
    for _ in range(100):
        state, m = step(state, b)
    loss1 = agent.td_loss(state.params, state.target_params, state.norm, b)[0]
    assert float(loss1) < 0.5 * float(loss0)
    greedy = agent.act(state, b.obs, b.goal, None)
    assert greedy.shape == (64,) and greedy.dtype == jnp.int32
    # q_values: what the greedy policy maximises, nearer the fixed target than before training
    np.testing.assert_array_equal(greedy, jnp.argmax(agent.q_values(state, b.obs, b.goal), -1))
    error = lambda s: np.mean(np.abs(np.asarray(agent.q_values(s, b.obs, b.goal))[
        np.arange(64), np.asarray(b.action)] - np.asarray(b.reward)))
    assert error(state) < 0.6 * error(agent.init(jax.random.PRNGKey(1)))


def test_epsilon_decays_per_episode():
    """Thesis 5.4.1 / the authors' ExpDecayGreedy: ε = 0.02 + 0.98·exp(−k / 30000)."""
    agent = giol.make_giol(3, 2, 3)
    eps = agent.epsilon(jnp.array([0.0, 30000.0, 60000.0, 1e6]))
    np.testing.assert_allclose(eps, [1.0, 0.02 + 0.98 / np.e, 0.02 + 0.98 / np.e ** 2, 0.02],
                               rtol=1e-5)

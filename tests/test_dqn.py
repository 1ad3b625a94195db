"""Goal-conditioned DQN: the TD update learns known Q-values and lowers the loss."""

import jax
import jax.numpy as jnp
import numpy as np

from mjxa2.core import normalizer
from mjxa2.agents import dqn
from mjxa2.core.replay import Transition


def batch(key, n=128, discount=0.0):
    k1, k2, k3 = jax.random.split(key, 3)
    obs = jax.random.normal(k1, (n, 4))
    goal = jax.random.normal(k2, (n, 2))
    action = jax.random.randint(k3, (n,), 0, 3)
    reward = jnp.where(action == 1, 0.0, -1.0)  # action 1 reaches the goal
    return Transition(obs=obs, action=action, reward=reward, next_obs=obs, goal=goal,
                      discount=jnp.full((n,), discount))


def train(agent, state, b, steps):
    step = jax.jit(agent.update)
    for _ in range(steps):
        state, m = step(state, b)
    return state, m


def test_probe_q_values_terminal():
    """One-step probe (terminal): Q(s, g, 1) → 0 and Q(s, g, a≠1) → −1."""
    agent = dqn.make_dqn(4, 2, 3)
    b = batch(jax.random.PRNGKey(0))
    state = agent.init(jax.random.PRNGKey(1))
    state = state.replace(norm=normalizer.update(state.norm, jnp.concatenate([b.obs, b.goal], -1)))
    loss0 = float(agent.td_loss(state.params, state.target_params, state.norm, b)[0])
    state, m = train(agent, state, b, 400)
    assert float(m["loss"]) < loss0 / 10
    q = agent_q(agent, state, b)
    a = np.asarray(b.action)
    np.testing.assert_allclose(q[np.arange(len(a)), a], np.asarray(b.reward), atol=0.1)
    greedy = np.asarray(agent.act(state, b.obs, b.goal, jax.random.PRNGKey(2), 0.0))
    assert np.mean(greedy == 1) > 0.9


def agent_q(agent, state, b):
    from mjxa2.core.nets import QNetwork
    x = jnp.concatenate([b.obs, b.goal], -1)   # raw inputs unless config.normalize
    if agent.config.normalize:
        x = normalizer.normalize(state.norm, x)
    return np.asarray(QNetwork(hidden=agent.config.hidden, out=3).apply(state.params, x))


def test_bootstrapped_target_is_clipped():
    """With bootstrapping, targets lie in [−50, 0] whatever the target net says."""
    agent = dqn.make_dqn(4, 2, 3)
    b = batch(jax.random.PRNGKey(3), discount=1.0)
    state = agent.init(jax.random.PRNGKey(4))
    zero = jax.tree.map(jnp.zeros_like, state.params)  # Q ≡ 0

    def with_bias(v):
        t = jax.tree.map(jnp.zeros_like, state.target_params)
        t["params"]["Dense_3"]["bias"] = jnp.full((3,), v)
        return t

    # target net +100: y = clip(r + 98, ·) = 0 → loss 0; −1000: y = −50 → Huber(50) = 49.5
    np.testing.assert_allclose(float(agent.td_loss(zero, with_bias(100.0), state.norm, b)[0]), 0.0)
    np.testing.assert_allclose(float(agent.td_loss(zero, with_bias(-1000.0), state.norm, b)[0]), 49.5)
    # and without clipping pressure the target is r + γ max Q⁻: −1 + 0.98·(−10)
    y = -1.0 + 0.98 * -10.0
    loss = float(agent.td_loss(zero, with_bias(-10.0), state.norm, b)[0])
    expect = np.mean(np.where(np.asarray(b.action) == 1, abs(0.98 * -10.0) - 0.5, abs(y) - 0.5))
    np.testing.assert_allclose(loss, expect, rtol=1e-5)


def test_learning_rate_is_a_leaf():
    agent = dqn.make_dqn(4, 2, 3)
    states = jax.vmap(agent.init)(jax.random.split(jax.random.PRNGKey(0), 2), jnp.array([1e-3, 0.0]))
    b = batch(jax.random.PRNGKey(5))
    new, _ = jax.vmap(agent.update, in_axes=(0, None))(states, b)
    moved = jax.tree.map(lambda a, c: np.abs(np.asarray(a - c)).max(axis=tuple(range(1, a.ndim))),
                         new.params, states.params)
    flat = np.stack(jax.tree.leaves(moved))
    assert np.all(flat[:, 0] > 0) and np.all(flat[:, 1] == 0)  # lr 0 leaves the params fixed

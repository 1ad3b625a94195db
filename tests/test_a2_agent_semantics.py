"""The A2 authors' network settings: orthogonal init with gain 1 on every layer
(DRL_Implementation ``networks_mlp.orthogonal_init``) for DQN, DDPG and SAC, and the DQN's raw
(unnormalised) inputs (``dqn_her_ta2.py`` never applies its normaliser). Each test fails on the
setting it replaces (gain √2, flax's lecun init, normalised DQN inputs)."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxa2 import agents
from mjxa2.agents import dqn


def kernels(params):
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    return [np.asarray(v) for p, v in leaves if "kernel" in jax.tree_util.keystr(p)]


def singular_values(params):
    return np.concatenate([np.linalg.svd(k, compute_uv=False) for k in kernels(params)])


@pytest.mark.parametrize("name", ["ddpg", "sac"])
def test_a2_actor_critic_layers_are_orthogonal_with_gain_one(name):
    env = types.SimpleNamespace(discrete=False, obs_size=5, goal_size=3, action_size=2)
    agent = agents.make(name, env)
    st = agent.init(jax.random.PRNGKey(0))
    for params in (st.actor, st.critic):
        s = singular_values(params)
        assert len(s) > 8
        np.testing.assert_allclose(s, 1.0, atol=1e-4)   # gain √2 gives singular values √2


def test_dqn_layers_are_orthogonal_with_gain_one():
    a = dqn.make_dqn(9, 2, 3)
    np.testing.assert_allclose(singular_values(a.init(jax.random.PRNGKey(0)).params), 1.0,
                               atol=1e-4)
    old = dqn.make_dqn(9, 2, 3, dqn.DQNConfig(init="lecun"))
    assert not np.allclose(singular_values(old.init(jax.random.PRNGKey(0)).params), 1.0, atol=0.1)
    with pytest.raises(ValueError, match="valid"):
        dqn.make_dqn(9, 2, 3, dqn.DQNConfig(init="bogus"))


@pytest.mark.parametrize("normalize", [False, True])
def test_dqn_inputs_are_raw_unless_normalize(normalize):
    """The greedy action / Q-values do not depend on the normaliser's statistics by default."""
    a = dqn.make_dqn(9, 2, 3, dqn.DQNConfig(normalize=normalize))
    st = a.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, 9)) * 3 + 2
    goal = jax.random.normal(jax.random.PRNGKey(2), (64, 2))
    seen = a.observe(st, obs[:, None] * 5 + 7, jnp.broadcast_to(goal[:, None] * 5, (64, 1, 2)),
                     jnp.ones((64, 1), bool))
    q0 = a.td_loss(st.params, st.params, st.norm, _batch(obs, goal))[1]
    q1 = a.td_loss(st.params, st.params, seen.norm, _batch(obs, goal))[1]
    assert (float(q0) == float(q1)) != normalize


def _batch(obs, goal):
    from mjxa2.core.replay import Transition
    n = obs.shape[0]
    return Transition(obs=obs, action=jnp.zeros(n, jnp.int32), reward=-jnp.ones(n),
                      next_obs=obs, goal=goal, discount=jnp.ones(n))


@pytest.mark.parametrize("param", ["alpha", "log_alpha"])
def test_sac_tunes_alpha_itself_by_default(param):
    """The authors' Adam step moves α by the learning rate (first Adam step = lr·sign); on
    log α it moves α by exp(±lr) − 1 instead."""
    from mjxa2.agents import sac
    from mjxa2.core.replay import Transition
    lr = 0.1
    a = sac.make_sac(5, 3, 2, sac.SACConfig(learning_rate=lr, alpha_param=param))
    st = a.init(jax.random.PRNGKey(0))
    n = 32
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    b = Transition(obs=jax.random.normal(k1, (n, 5)), action=jnp.zeros((n, 2)),
                   reward=-jnp.ones(n), next_obs=jax.random.normal(k2, (n, 5)),
                   goal=jnp.zeros((n, 3)), discount=jnp.ones(n))
    _, m = a.update(st, b, jax.random.PRNGKey(2), delayed=True)
    step = abs(float(m["alpha"]) - 1.0)
    if param == "alpha":
        assert sac.SACConfig().alpha_param == "alpha"
        np.testing.assert_allclose(step, lr, rtol=1e-4)
    else:
        assert abs(step - lr) > 0.004

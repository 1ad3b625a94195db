"""DDPG and SAC: updates lower the TD loss on a fixed batch, the actor climbs the critic,
ε-Gaussian and the SAC std scaling behave as Eq. 4.9–4.11 say, and both run vmapped in the
loop on a continuous probe task."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from envs_mjx.core import GoalEnv, State
from mjxa2.core import explore
from mjxa2.a2 import loop, sweep
from mjxa2.agents import ddpg, sac
from mjxa2.core.replay import Transition

MAKERS = {"ddpg": ddpg.make_ddpg, "sac": sac.make_sac}


def batch(key, n=128):
    k = jax.random.split(key, 4)
    obs = jax.random.normal(k[0], (n, 5))
    action = jax.random.uniform(k[1], (n, 2), minval=-1, maxval=1)
    goal = jax.random.normal(k[2], (n, 3))
    reward = -jnp.ones(n)
    return Transition(obs=obs, action=action, reward=reward, next_obs=obs, goal=goal,
                      discount=jnp.zeros(n))  # terminal: Q(s, a) → −1 exactly


@pytest.mark.parametrize("name", ["ddpg", "sac"])
def test_update_fits_a_fixed_batch(name):
    agent = MAKERS[name](5, 3, 2)
    state = agent.init(jax.random.PRNGKey(0))
    b = batch(jax.random.PRNGKey(1))
    step = jax.jit(agent.update)
    loss0 = None
    for i in range(150):
        state, m = step(state, b, jax.random.PRNGKey(i))
        loss0 = float(m["loss"]) if loss0 is None else loss0
    assert float(m["loss"]) < loss0 / 10, (loss0, float(m["loss"]))
    np.testing.assert_allclose(float(m["q"]), -1.0, atol=0.1)


def test_ddpg_actor_climbs_the_critic():
    """With the critic frozen, actor steps raise min(Q1, Q2)(s, π(s))."""
    agent = ddpg.make_ddpg(5, 3, 2)
    state = agent.init(jax.random.PRNGKey(2))
    b = batch(jax.random.PRNGKey(3))
    grad = jax.jit(jax.grad(agent.actor_loss))
    l0 = float(agent.actor_loss(state.actor, state.critic, state, b))
    pa = state.actor
    for _ in range(50):
        pa = jax.tree.map(lambda p, g: p - 1e-2 * g, pa, grad(pa, state.critic, state, b))
    assert float(agent.actor_loss(pa, state.critic, state, b)) < l0


def test_sac_temperature_is_tuned():
    agent = sac.make_sac(5, 3, 2)
    state = agent.init(jax.random.PRNGKey(4))
    b = batch(jax.random.PRNGKey(5))
    step = jax.jit(agent.update)
    for i in range(40):
        state, m = step(state, b, jax.random.PRNGKey(i))
    assert float(m["alpha"]) != 1.0 and np.isfinite(float(m["alpha"]))
    assert int(state.steps) == 40


def test_epsilon_gaussian_eq_4_9():
    a = jnp.full((20000, 2), 0.5)
    out = np.asarray(explore.epsilon_gaussian(jax.random.PRNGKey(0), a, 0.2, 0.05))
    noisy = np.all(np.abs(out - 0.5) < 0.3, axis=1)
    assert abs(noisy.mean() - (0.8 + 0.2 * 0.3 ** 2)) < 0.02  # uniform lands near 0.5 too
    assert abs(np.std(out[noisy][:, 0]) - 0.05) < 0.01
    assert np.all(np.abs(out) <= 1.0)
    det = np.asarray(explore.epsilon_gaussian(jax.random.PRNGKey(1), a, 0.0, 0.0))
    np.testing.assert_allclose(det, 0.5)


def test_adaptive_exploration_parameters():
    S = jnp.array([0.0, 0.5, 1.0])
    eps, sigma = ddpg.make_ddpg(5, 3, 2).exploration(S, 0, jnp.bool_(True))
    np.testing.assert_allclose(eps, [0.2, 0.1, 0.0]); np.testing.assert_allclose(sigma, [0.05, 0.025, 0.0])
    eps, sigma = ddpg.make_ddpg(5, 3, 2).exploration(S, 0, jnp.bool_(False))
    np.testing.assert_allclose(eps, 0.2); np.testing.assert_allclose(sigma, 0.05)
    agent = sac.make_sac(5, 3, 2)
    np.testing.assert_allclose(agent.exploration(S, 0, jnp.bool_(True)), [1.0, 0.5, 0.0])
    state = agent.init(jax.random.PRNGKey(0))
    obs, goal = jnp.ones((4, 5)), jnp.ones((4, 3))
    mean_action = agent.act(state, obs, goal, None)
    # std scaled to 0 (a mastered subgoal, Eq. 4.11) is the mean action
    np.testing.assert_allclose(agent.act(state, obs, goal, jax.random.PRNGKey(1), jnp.zeros(4)),
                               mean_action, atol=1e-6)
    assert not np.allclose(agent.act(state, obs, goal, jax.random.PRNGKey(1), jnp.ones(4)), mean_action)


@struct.dataclass
class _Point:
    pos: jax.Array
    waypoint: jax.Array
    goal: jax.Array


class PointChain(GoalEnv):
    """Test-only continuous probe: a point moved by 0.1·a in the unit square; subgoals: a
    waypoint, then the goal."""

    obs_size, goal_size, num_subgoals, num_actions, distance_threshold = 2, 2, 2, 0, 0.1
    episode_length = 12
    action_size = 2
    backend = "jax"

    def __init__(self):
        super().__init__(None)

    def _state(self, p):
        obs = {"observation": p.pos, "achieved_goal": p.pos, "desired_goal": p.goal}
        zero = jnp.float32(0.0)
        return State(pipeline_state=p, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def reset(self, key):
        k1, k2, k3 = jax.random.split(key, 3)
        return self._state(_Point(*(jax.random.uniform(k, (2,)) for k in (k1, k2, k3))))

    def step(self, state, action):
        p = state.pipeline_state
        p = p.replace(pos=jnp.clip(p.pos + 0.1 * action, 0.0, 1.0))
        return self._state(p).replace(reward=self.compute_reward(p.pos, p.goal))

    def subgoals(self, state):
        return jnp.stack([state.pipeline_state.waypoint, state.pipeline_state.goal])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ddpg", "sac"])
def test_runs_vmapped_in_the_loop(name):
    """Several members (seeds × variants) in one program; once hung in the twin critics'
    batched orthogonal initialisation on the CPU (see loop.vmapped)."""
    env = PointChain()
    agent = MAKERS[name](env.obs_size, env.goal_size, env.action_size)
    cfg = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=4, batch_size=16,
                         buffer_capacity=1200, test_episodes=4)
    init, epoch = loop.vmapped(env, agent, cfg)
    ms = sweep.members([0, 1], {"variant": ["ad", "adae"]}, {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3})
    ts, m = epoch(init(*sweep.member_inputs(ms)))
    assert ts.buffer.action.shape[-1] == 2 and ts.buffer.action.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(m["loss"]))) and m["subgoal_success"].shape == (4, 2)
    stored = np.asarray(ts.buffer.action[:, :8])
    assert np.all(np.abs(stored) <= 1.0) and stored.std() > 0.05
    p = jax.tree.leaves(ts.agent.actor)[0]
    assert not np.allclose(p[0], p[1])  # members start from their own keys


@pytest.mark.slow
def test_sac_delayed_actor_blocks_match_the_per_step_rule():
    """The loop's blocks of ``delay`` steps (actor pass only on the first, chosen at trace
    time) give the same training as deciding ``steps % delay == 0`` inside every step."""
    env = PointChain()
    agent = sac.make_sac(env.obs_size, env.goal_size, env.action_size)
    per_step = agent._replace(config=object())   # no ``delay``: the loop takes blocks of 1
    cfg = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=6, batch_size=16,
                         buffer_capacity=1200, test_episodes=4)
    ms = sweep.members([3], {}, {"variant": "adae", "eta": 0.75, "tau_s": 0.3, "lr": 1e-3})
    out = []
    for a in (agent, per_step):
        init, epoch = loop.vmapped(env, a, cfg)
        out.append(epoch(init(*sweep.member_inputs(ms)))[0].agent)
    assert int(out[0].steps[0]) == 12
    for x, y in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64),
                                   rtol=1e-4, atol=1e-5)


@pytest.mark.slow
def test_presampled_batches_train_as_per_update_draws():
    """Drawing a cycle's mini-batches in one batched call before the updates (the default)
    trains exactly as drawing one per update: the buffer is fixed during the update phase and
    each update keeps its own key (SAC: blocks of 2 steps, so the block layout is covered)."""
    env = PointChain()
    agent = sac.make_sac(env.obs_size, env.goal_size, env.action_size)
    cfg = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=6, batch_size=16,
                         buffer_capacity=1200, test_episodes=4)
    ms = sweep.members([5], {}, {"variant": "adae", "eta": 0.75, "tau_s": 0.3, "lr": 1e-3})
    out = []
    for presample in (True, False):
        init, epoch = loop.vmapped(env, agent, dataclasses.replace(cfg, presample=presample))
        out.append(epoch(init(*sweep.member_inputs(ms)))[0].agent)
    for x, y in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64),
                                   rtol=1e-4, atol=1e-5)

"""Physics faults: a step that breaks the state (NaN, ±inf, an absurd position) is discarded,
its episode is counted in ``physics_faults`` and kept out of the replay buffer, the
normaliser and ``env_steps``, and training carries on."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from envs_mjx.core import GoalEnv, State
from mjxa2.a2 import loop, sweep
from mjxa2.agents import ddpg

CFG = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=4, batch_size=16,
                     buffer_capacity=2000, test_episodes=4,
                     buffer_count="slots")   # every good episode kept: the counts below
HP = {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3}


@struct.dataclass
class _Point:
    pos: jax.Array
    waypoint: jax.Array
    goal: jax.Array
    t: jax.Array         # steps taken
    fault_at: jax.Array  # the step that breaks the state (never when ≥ T)
    bad: jax.Array       # what that step writes into the position: NaN, inf or 1e6


class FaultyPoint(GoalEnv):
    """The PointChain probe of test_actor_critic.py (a point moved by 0.1·a in the unit
    square; subgoals: a waypoint, then the goal) whose episodes break, with probability
    ``p_fault``, at a step drawn at reset from ``[first, T)``."""

    obs_size, goal_size, num_subgoals, num_actions = 2, 2, 2, 0
    episode_length = 12
    action_size = 2
    backend = "jax"

    def __init__(self, p_fault=0.5, first=2, distance_threshold=0.1):
        super().__init__(None)
        self.p_fault, self.first, self.distance_threshold = p_fault, first, distance_threshold

    def _state(self, p):
        obs = {"observation": p.pos, "achieved_goal": p.pos, "desired_goal": p.goal}
        zero = jnp.float32(0.0)
        return State(pipeline_state=p, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def reset(self, key):
        k = jax.random.split(key, 6)
        T = self.episode_length
        fault_at = jax.random.randint(k[3], (), self.first, T)
        fault_at = jnp.where(jax.random.bernoulli(k[4], self.p_fault), fault_at, T)
        bad = jnp.array([jnp.nan, jnp.inf, 1e6], jnp.float32)[jax.random.randint(k[5], (), 0, 3)]
        return self._state(_Point(*(jax.random.uniform(k[i], (2,)) for i in range(3)),
                                  t=jnp.int32(0), fault_at=fault_at, bad=bad))

    def step(self, state, action):
        p = state.pipeline_state
        pos = jnp.clip(p.pos + 0.1 * action, 0.0, 1.0)
        p = p.replace(pos=jnp.where(p.t == p.fault_at, p.bad, pos), t=p.t + 1)
        return self._state(p).replace(reward=self.compute_reward(p.pos, p.goal))

    def subgoals(self, state):
        return jnp.stack([state.pipeline_state.waypoint, state.pipeline_state.goal])


def make_agent(env):
    return ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                          ddpg.DDPGConfig(hidden=(32, 32)))


def run(env, epochs=2, seeds=(1, 2)):  # seed 0 draws no fault in its first epoch
    init, epoch = loop.vmapped(env, make_agent(env), CFG)
    ts = init(*sweep.member_inputs(sweep.members(list(seeds), {"variant": ["adae"]}, HP)))
    ms = []
    for _ in range(epochs):
        ts, m = epoch(ts)
        ms.append(jax.tree.map(np.asarray, m))
    return jax.tree.map(np.asarray, ts), ms


def test_default_physics_fault():
    env = FaultyPoint()
    s = env.reset(jax.random.PRNGKey(0))
    assert not env.physics_fault(s)
    for bad in (jnp.nan, jnp.inf, -jnp.inf, 2e4, -2e4):
        obs = dict(s.obs, desired_goal=s.obs["desired_goal"].at[1].set(bad))
        assert env.physics_fault(s.replace(obs=obs)), bad
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), 3))
    states = states.replace(obs=dict(states.obs, observation=states.obs["observation"].at[1, 0].set(jnp.nan)))
    np.testing.assert_array_equal(jax.vmap(env.physics_fault)(states), [False, True, False])


def test_rollout_freezes_a_faulted_env_at_its_last_good_state():
    env = FaultyPoint(distance_threshold=10.0)  # every good step reaches every goal
    agent = make_agent(env)
    E = 32
    rollout = jax.jit(lambda a, k: loop.make_rollout(env, agent)(
        a, k, jnp.zeros(E, bool), jnp.ones(E, jnp.int32)))
    ro = jax.tree.map(np.asarray, rollout(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1)))
    fault_at = ro.first_state.pipeline_state.fault_at
    f = ro.faulted
    assert 0 < f.sum() < E
    np.testing.assert_array_equal(f, fault_at < env.episode_length)
    np.testing.assert_array_equal(ro.length, np.where(f, fault_at, env.episode_length))
    assert not ro.terminal.any() and ro.reached.all()  # reached on the good steps before
    for x in (ro.obs, ro.achieved_goal, ro.action):
        assert np.all(np.isfinite(x)) and np.all(np.abs(x) <= 1.0)
    # frozen: every observation after the fault is the last good one
    i = np.flatnonzero(f)[0]
    np.testing.assert_array_equal(ro.obs[i, fault_at[i]:], np.broadcast_to(
        ro.obs[i, fault_at[i]], ro.obs[i, fault_at[i]:].shape))


@pytest.mark.slow
def test_faulted_episodes_are_counted_and_dropped():
    env = FaultyPoint()
    ts, ms = run(env)
    T, per_epoch = env.episode_length, CFG.cycles * CFG.episodes
    faults = np.array([m["physics_faults"] for m in ms])  # (epochs, members)
    assert faults.dtype.kind == "i" and np.all(faults > 0) and np.all(faults < per_epoch)
    assert np.any([m["eval_physics_faults"] for m in ms])
    for m in ms:
        for k in ("loss", "q", "success", "train_success", "subgoal_success"):
            assert np.all(np.isfinite(m[k])), k
    # no episode terminates, so each good one adds exactly T steps, each faulted one none
    steps = np.array([m["env_steps"] for m in ms])
    np.testing.assert_array_equal(steps, np.cumsum(per_epoch - faults, axis=0) * T)
    assert np.all(np.diff(steps, axis=0) > 0)
    b = ts.buffer
    filled = np.arange(b.length.shape[1]) < b.n_filled[:, None]
    np.testing.assert_array_equal(b.n_filled, 2 * per_epoch)
    np.testing.assert_array_equal((b.length == 0) & filled, (b.n_rows == 0) & filled)
    np.testing.assert_array_equal(np.sum((b.length == 0) & filled, axis=1), faults.sum(0))
    np.testing.assert_array_equal(b.length.sum(1), steps[-1])
    for x in (b.obs, b.achieved_goal, b.action, b.row_goal):
        assert np.all(np.isfinite(x)) and np.all(np.abs(x) <= 1.0)
    # the normaliser saw the T + 1 states of each good episode only
    count = ts.agent.norm.count  # brax's UInt64
    np.testing.assert_array_equal(np.asarray(count.hi, np.int64) * 2**32 + np.asarray(count.lo),
                                  (2 * per_epoch - faults.sum(0)) * (T + 1))
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(ts.agent))


def test_fault_free_run_reports_no_fault():
    _, ms = run(FaultyPoint(p_fault=0.0), epochs=1, seeds=(1,))
    assert int(ms[0]["physics_faults"][0]) == 0 and int(ms[0]["eval_physics_faults"][0]) == 0
    # the overflow counters exist in every epoch's metrics (nonzero only under MuJoCo Warp)
    assert int(ms[0]["physics_overflows"][0]) == 0 == int(ms[0]["eval_physics_overflows"][0])
    assert int(ms[0]["env_steps"][0]) == CFG.cycles * CFG.episodes * FaultyPoint.episode_length


@pytest.mark.slow
def test_all_faulted_training_carries_on_and_evaluation_fails():
    """Every episode breaks on its second step, after reaching every goal on its first: no
    row ever enters the buffer, so no gradient step is taken, and every test is a failure."""
    env = FaultyPoint(p_fault=1.0, first=1, distance_threshold=10.0)
    init, epoch = loop.vmapped(env, make_agent(env), CFG)
    ts0 = jax.tree.map(np.asarray, init(*sweep.member_inputs(sweep.members([0], {}, HP))))
    ts, m = epoch(jax.tree.map(jnp.asarray, ts0))
    assert int(m["physics_faults"][0]) == CFG.cycles * CFG.episodes
    # final-goal, chain and direct tests of the first subgoal: every one faulted
    assert int(m["eval_physics_faults"][0]) == (env.num_subgoals + 1) * CFG.test_episodes
    assert int(m["env_steps"][0]) == 0 and int(ts.buffer.cum_rows[0, -1]) == 0
    assert float(m["success"][0]) == 0.0 and float(m["train_success"][0]) == 0.0
    np.testing.assert_array_equal(m["subgoal_success"][0], 0.0)
    np.testing.assert_array_equal(m["direct_subgoal_success"][0], 0.0)
    for new, old in zip(jax.tree.leaves(ts.agent.actor), jax.tree.leaves(ts0.agent.actor)):
        np.testing.assert_array_equal(new, old)


class FarGoalPoint(FaultyPoint):
    """No fault, and a final goal outside the unit square the point is clipped to: the
    waypoint can be reached, the goal never."""

    def reset(self, key):
        state = super().reset(key)
        p = state.pipeline_state.replace(goal=jnp.full(2, 2.0, jnp.float32))
        return self._state(p)


@pytest.mark.slow
@pytest.mark.parametrize("subgoal_eval", loop.SUBGOAL_EVALS)
def test_direct_tests_give_each_subgoal_alone(subgoal_eval):
    """A policy that walks to whatever goal it is given: the waypoint given alone is reached
    in every test, the unreachable final goal never; the chain tests reach the waypoint and
    stop there. ``direct_mean_success`` (the authors' logged test success) is their mean."""
    env = FarGoalPoint(p_fault=0.0)
    agent = make_agent(env)
    agent = agent._replace(act=lambda st, obs, goal, k, explore: jnp.clip(10 * (goal - obs), -1, 1))
    cfg = dataclasses.replace(CFG, subgoal_eval=subgoal_eval)
    init, epoch = loop.vmapped(env, agent, cfg)
    ts = init(*sweep.member_inputs(sweep.members([0], {"variant": ["adae"]}, HP)))
    _, m = epoch(ts)
    np.testing.assert_array_equal(m["direct_subgoal_success"][0], [1.0, 0.0])
    assert float(m["direct_mean_success"][0]) == 0.5 and float(m["success"][0]) == 0.0
    want = [1.0, 0.0]   # chain: the waypoint, then the goal; direct: the same as above
    np.testing.assert_array_equal(m["subgoal_success"][0], want)
    assert int(m["eval_physics_faults"][0]) == 0


class KickPoint(FarGoalPoint):
    """FarGoalPoint started within reach of its waypoint, 8 steps long; with ``kick``, a step
    from the waypoint throws the point 0.5 away per coordinate, and a walker needs 5 steps to
    come back: it achieves the waypoint on fewer than 3 of the 8 steps."""

    episode_length = 8

    def __init__(self, kick):
        super().__init__(p_fault=0.0)
        self.kick = kick

    def reset(self, key):
        state = super().reset(key)
        p = state.pipeline_state
        return self._state(p.replace(pos=p.waypoint + 0.05 * jnp.sign(0.5 - p.waypoint)))

    def step(self, state, action):
        p = state.pipeline_state
        nxt = super().step(state, action)
        away = jnp.where(p.waypoint > 0.5, p.waypoint - 0.5, p.waypoint + 0.5)
        at = self.goal_achieved(p.pos, p.waypoint) & self.kick
        q = nxt.pipeline_state
        return self._state(q.replace(pos=jnp.where(at, away, q.pos))).replace(reward=nxt.reward)


@pytest.mark.slow
@pytest.mark.parametrize("kick", [False, True])
def test_authors_success_needs_the_goal_on_three_steps(kick):
    """The authors' test success (the goal achieved on ≥ 3 steps): a walker that holds the
    waypoint scores it 1.0 by both rules; one that is kicked off it each time it arrives achieves
    it on fewer than 3 of the 8 steps: 1.0 for ours (any step), 0.0 for the authors'."""
    env = KickPoint(kick)
    agent = make_agent(env)
    agent = agent._replace(act=lambda st, obs, goal, k, explore: jnp.clip(10 * (goal - obs), -1, 1))
    init, epoch = loop.vmapped(env, agent, CFG)
    _, m = epoch(init(*sweep.member_inputs(sweep.members([0], {"variant": ["adae"]}, HP))))
    np.testing.assert_array_equal(m["direct_subgoal_success"][0], [1.0, 0.0])
    np.testing.assert_array_equal(m["authors_subgoal_success"][0], [0.0 if kick else 1.0, 0.0])
    assert float(m["authors_mean_success"][0]) == (0.0 if kick else 0.5)

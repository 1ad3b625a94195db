"""HAC baseline (Levy et al., 2019): its high-level rows and the two-level loop."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_uof import PointChain, assert_restores_as_the_same_program  # noqa: E402

from mjxa2.uof import hac, framework as uof  # noqa: E402
from mjxa2.agents import ddpg  # noqa: E402


def _toy():
    env = PointChain()
    env.goal_bounds = (jnp.zeros(2), jnp.ones(2))
    return env


def test_segment_transitions_hindsight_action_goal_and_penalty():
    env = _toy()
    T = 4
    # one episode, segments [0, 2) and [2, 4); the point walks 0.0, 0.1, 0.2, 0.3, 0.4 in x
    xs = jnp.array([0.0, 0.1, 0.2, 0.3, 0.4])
    ag = jnp.stack([xs, jnp.zeros(5)], -1)[None]
    out = {"new": jnp.array([[True, False, True, False]]), "goal": jnp.zeros((1, T, 2)),
           "obs_all": jnp.concatenate([ag, jnp.zeros((1, 5, 4))], -1), "ag_all": ag,
           "prop": jnp.full((1, T, 2), 0.5), "testing": jnp.array([[True, True, False, False]]),
           "reached": jnp.zeros((1, T), bool), "final": jnp.array([[0.4, 0.0]])}
    tr, ok = hac.segment_transitions(out, jax.random.PRNGKey(0), env, horizon=6,
                                     to_action=lambda g: g)
    ok = np.asarray(ok).reshape(3, T)
    assert ok[0].tolist() == [True, True, False, False]          # two segments
    a = np.asarray(tr.action).reshape(3, T, 2)
    np.testing.assert_allclose(a[0, :2, 0], [0.2, 0.4])          # achieved, not proposed
    r = np.asarray(tr.reward).reshape(3, T)
    np.testing.assert_allclose(r[0, :2], [-1.0, 0.0])            # the 2nd reaches the goal
    np.testing.assert_allclose(np.asarray(tr.discount).reshape(3, T)[0, :2], [1.0, 0.0])
    # hindsight goal: a later (or the same) segment's achieved subgoal, reward recomputed
    g = np.asarray(tr.goal).reshape(3, T, 2)
    assert g[1, 0, 0] in (0.2, 0.4) and g[1, 1, 0] == 0.4 and r[1, 1] == 0.0
    # penalty only for the tested, missed first segment: proposed action, −H, no bootstrap
    assert ok[2].tolist() == [True, False, False, False]
    np.testing.assert_allclose(a[2, 0], 0.5)
    assert r[2, 0] == -6.0 and float(np.asarray(tr.discount).reshape(3, T)[2, 0]) == 0.0


import pytest  # noqa: E402  (here, not above: the marker alone needs it)


@pytest.mark.slow
def test_hac_trains_both_levels_on_the_toy_task(tmp_path):
    env = _toy()
    task = uof.chain_task(env)
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(hidden=(32, 32)))
    high = ddpg.make_ddpg(env.obs_size, env.goal_size, env.goal_size,
                          ddpg.DDPGConfig(hidden=(32, 32), value_clip=(-12.0, 0.0)))
    cfg = hac.HACConfig(horizon=6, cycles=10, episodes=8, low_updates=20, high_updates=20,
                        batch_size=64, buffer_capacity=4000, test_episodes=16, test_steps=12)
    init, epoch = hac.vmapped(task, low, high, cfg)
    st = init(jax.random.split(jax.random.PRNGKey(0), 1),
              jax.tree.map(lambda x: x[None], uof.params(eta=0.5)))
    first = None
    for _ in range(5):
        st, m = epoch(st)
        first = float(m["success"][0]) if first is None else first
    assert np.isfinite(float(m["high_loss"][0])) and int(st.high_buffer.n[0]) > 0
    assert float(m["success"][0]) > max(0.5, first + 0.3), (first, m["success"])
    assert_restores_as_the_same_program(st, tmp_path)


def test_every_goal_test_asks_each_subtask_goal_in_turn():
    """The authors' HAC test: each subtask's low-level goal (at reset) as the desired goal,
    success if achieved at any step. A scripted low level walks to its subgoal; a high level
    that proposes the desired goal succeeds on every goal, one that always proposes landmark A
    on "at A" (and on "at B" only where the walk to A passes B)."""
    env = _toy()
    task = uof.chain_task(env)
    walk = lambda ls, obs, g, k, ex: jnp.clip((g - obs[:, :2]) / 0.12, -1, 1)
    walker = type("Walk", (), {"act": staticmethod(walk)})
    cfg = hac.HACConfig(horizon=6, test_episodes=16, test_steps=20)
    to_action = hac.action_maps(env)[1]
    proposals = {"desired": lambda hs, obs, g, k, ex: to_action(g),
                 "A": lambda hs, obs, g, k, ex: to_action(obs[:, 2:4])}
    m = {name: jax.jit(hac.make_evaluate(task, walker, type("Fixed", (), {"act": staticmethod(f)}),
                                         cfg))(None, None, jax.random.PRNGKey(0))
         for name, f in proposals.items()}
    np.testing.assert_allclose(m["desired"]["success_by_goal"], [1.0, 1.0])
    assert float(m["desired"]["success"]) == 1.0
    by_goal = np.asarray(m["A"]["success_by_goal"])
    assert by_goal[0] == 1.0 and by_goal[1] < 0.5, by_goal
    np.testing.assert_allclose(m["A"]["success_all_goals"], by_goal.mean())
    # the low-level test: the demonstrated chain (cut at each goal) whatever the high level
    for name in proposals:
        np.testing.assert_allclose(m[name]["low_success_by_goal"], [1.0, 1.0])
        assert float(m[name]["low_success"]) == 1.0


def _walk_and_test(task, walk):
    """HAC's tests of a scripted low level ``walk`` under a high level that proposes the
    desired goal itself."""
    to_action = hac.action_maps(task.env)[1]
    walker = type("Walk", (), {"act": staticmethod(walk)})
    high = type("Fixed", (), {"act": staticmethod(lambda hs, obs, g, k, ex: to_action(g))})
    cfg = hac.HACConfig(horizon=6, test_episodes=16, test_steps=20)
    return hac.make_evaluate(task, walker, high, cfg)(None, None, jax.random.PRNGKey(0))


def test_every_goal_test_rereads_the_goal_from_the_state():
    """The asked-for goal is the subtask's goal in the current state at every step: a goal
    0.3 to the walker's right of wherever it stands is never reached by walking to it (read
    once at reset it would be, by the same walk, in most episodes)."""
    env = _toy()
    base = uof.chain_task(env)
    right = jnp.array([0.3, 0.0])
    task = base._replace(option_goals=lambda s: base.option_goals(s).at[0].set(
        s.obs["achieved_goal"] + right))
    m = _walk_and_test(task, lambda ls, obs, g, k, ex: jnp.clip((g - obs[:, :2]) / 0.12, -1, 1))
    assert float(m["success_by_goal"][0]) == 0.0 and float(m["success_by_goal"][1]) == 1.0


def test_a_test_episode_that_faults_after_its_goal_fails():
    """A walker whose action turns NaN once it stands on landmark B: the goal "at B" is
    achieved, then the state faults; that test episode counts as a failure."""
    env = _toy()
    task = uof.chain_task(env)

    def walk(ls, obs, g, k, ex):
        on_b = jnp.linalg.norm(obs[:, :2] - obs[:, 4:6], axis=-1) < env.distance_threshold
        return jnp.where(on_b[:, None], jnp.nan, jnp.clip((g - obs[:, :2]) / 0.12, -1, 1))
    m = _walk_and_test(task, walk)
    # "at A" faults only where the walk to A crosses B; every "at B" episode faults
    assert float(m["success_by_goal"][0]) > 0.5
    assert float(m["success_by_goal"][1]) == 0.0 and float(m["success"]) == 0.0


def test_testing_probability():
    p = float(jnp.mean(hac.choose_testing(jax.random.PRNGKey(0), (20000,))))
    assert abs(p - 0.3) < 0.02

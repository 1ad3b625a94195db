"""The A2 authors' replay semantics (DRL_Implementation ``HindsightReplayBuffer`` with
``terminate_on_achieve``): stored-transition capacity, draws uniform over the stored HER
copies, future goals from t + 2, and the discount of achieved transitions. Each test fails on
the rule it replaces (``buffer_count="slots"``, ``by="rows"``, ``future_from=1``,
``terminal="env"``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxa2.core import replay
from tests.test_replay import G, T, decode, make_episodes, reward_fn


def one_row_buffer(L=10, terminal=False):
    b = replay.init(capacity=4 * T, episode_length=T, obs_size=1, goal_size=G, max_rows=1)
    return replay.insert(b, make_episodes([1], [L], [[(0, L)]], terminal=[terminal]))


def draw(buf, n=20000, seed=0, **kw):
    f = jax.jit(lambda k: replay.sample(buf, k, n, reward_fn, "future", 4, **kw))
    return jax.tree.map(np.asarray, f(jax.random.PRNGKey(seed)))


def is_relabelled(batch):
    return batch.goal[:, 0] >= 0      # row goals are (−id, r), achieved goals (id, t)


def test_stored_count_is_originals_plus_k_copies_of_the_first_L_minus_k():
    start = jnp.array([[0, 0, 0]]); end = jnp.array([[3, 7, 10]])
    # rows of 3, 7, 10 transitions: 3 + 0, 7 + 4·3, 10 + 4·6
    assert int(replay.stored_count(start, end, jnp.array([3]), 4)[0]) == 3 + 19 + 34
    assert int(replay.stored_count(start, end, jnp.array([1]), 4)[0]) == 3


def test_authors_draw_weighs_transitions_by_their_stored_copies():
    """``by="authors"``: t < L − k is stored 1 + k times (k of them relabelled), the last k
    steps once and never relabelled; ``by="rows"`` draws t uniformly (fails this test)."""
    b = draw(one_row_buffer(), by="authors")
    _, t = decode(None, b)
    freq = np.bincount(t, minlength=T) / len(t)
    np.testing.assert_allclose(freq[:6], 5 / 34, atol=0.01)
    np.testing.assert_allclose(freq[6:], 1 / 34, atol=0.006)
    rel = is_relabelled(b)
    assert not rel[t >= 6].any()
    np.testing.assert_allclose(rel[t < 6].mean(), 0.8, atol=0.02)
    old = draw(one_row_buffer(), by="rows")
    assert np.bincount(decode(None, old)[1], minlength=T)[6:].sum() / len(t) > 0.3


def test_future_goals_start_two_steps_ahead():
    """The authors' copy of transition t takes the achieved goal stored with a transition
    ind ∈ [t+1, L−1], i.e. the state ind + 1 ∈ [t+2, L]; the HER-paper window starts at t+1."""
    for by in ("authors", "rows"):
        b = draw(one_row_buffer(), by=by, future_from=2)
        _, t = decode(None, b)
        rel = is_relabelled(b) & (t < 6)
        g_t = b.goal[rel, 1].astype(int)
        assert np.all(g_t >= t[rel] + 2) and np.all(g_t <= 10) and np.any(g_t == t[rel] + 2)
    old = draw(one_row_buffer(), by="rows", future_from=1)
    _, t = decode(None, old)
    rel = is_relabelled(old)
    assert np.any(old.goal[rel, 1].astype(int) == t[rel] + 1)


def test_achieved_transitions_are_terminal():
    """``terminal="achieved"`` (the authors' DDPG/SAC: stored done ``1 − goal_achieved``, HER
    copies ``d = 0 if r == 0``): discount 0 exactly where the reward is 0; ``env``: never here."""
    buf = one_row_buffer()
    b = draw(buf, by="authors", terminal="achieved")
    assert (b.reward == 0).any()
    np.testing.assert_array_equal(b.discount == 0, b.reward == 0)
    env = draw(buf, by="authors", terminal="env")
    assert np.all(env.discount == 1)


def test_dqn_rule_ends_originals_at_the_last_step_and_copies_on_achievement():
    """The authors' DQN stores ``1 − done`` for its own transitions (gym's time limit is a done)
    and ``d = 0 if r == 0`` for the HER copies."""
    b = draw(one_row_buffer(), by="authors", terminal="dqn")
    _, t = decode(None, b)
    rel = is_relabelled(b)
    np.testing.assert_array_equal(b.discount[~rel] == 0, t[~rel] == 9)
    np.testing.assert_array_equal(b.discount[rel] == 0, b.reward[rel] == 0)
    assert (b.discount[~rel] == 0).any() and (b.discount[rel] == 0).any()


def test_stored_capacity_keeps_only_the_newest_episodes_within_it():
    """With ``stored_capacity`` a full episode counts 10 + 4·6 = 34 stored transitions, so 80
    keep the newest two of four; without it all four slots stay."""
    ids = [[1], [2], [3], [4]]
    for cap, expect in ((80, {3, 4}), (None, {1, 2, 3, 4})):
        b = replay.init(capacity=4 * T, episode_length=T, obs_size=1, goal_size=G, max_rows=1)
        for i in ids:
            b = replay.insert(b, make_episodes(i, [T], [[(0, T)]]), stored_capacity=cap, k=4)
        s = draw(b, n=2048, by="authors")
        assert set(np.unique(decode(None, s)[0])) == expect
        assert int(b.n_filled) == len(expect)
    # the newest slot stays even when it alone exceeds the capacity
    b = replay.insert(replay.init(4 * T, T, 1, G, 1), make_episodes([1], [T], [[(0, T)]]),
                      stored_capacity=5, k=4)
    assert int(b.cum_rows[-1]) == 1


@pytest.mark.parametrize("bad", [dict(by="bogus"), dict(terminal="bogus")])
def test_bad_choices_name_the_valid_ones(bad):
    with pytest.raises(ValueError, match="valid"):
        replay.sample(one_row_buffer(), jax.random.PRNGKey(0), 4, reward_fn, **bad)

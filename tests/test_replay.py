"""Replay rows and HER relabelling: goals come from the right window of the right row."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxa2.core import replay

T, G = 10, 2


def reward_fn(ag, g):
    return (jnp.linalg.norm(ag - g, axis=-1) < 1e-6).astype(jnp.float32) - 1.0


def make_episodes(ids, lengths, rows, terminal=None):
    """Episodes whose achieved goal at t is (episode id, t); rows: per episode a list of
    (start, end) with goal (−id, r)."""
    E, R = len(ids), max(len(r) for r in rows)
    t = np.arange(T + 1, dtype=np.float32)
    ag = np.stack([np.stack([np.full(T + 1, i, np.float32), t], -1) for i in ids])
    start = np.zeros((E, R), np.int32)
    end = np.zeros((E, R), np.int32)
    goal = np.zeros((E, R, G), np.float32)
    for e, rs in enumerate(rows):
        for r, (a, b) in enumerate(rs):
            start[e, r], end[e, r], goal[e, r] = a, b, (-ids[e], r)
    return replay.Episodes(
        obs=jnp.asarray(ag[..., :1] * 1000 + ag[..., 1:]), achieved_goal=jnp.asarray(ag),
        action=jnp.asarray(np.tile(np.arange(T, dtype=np.int32), (E, 1))),
        length=jnp.asarray(lengths, jnp.int32),
        terminal=jnp.asarray(terminal if terminal is not None else [False] * E),
        row_start=jnp.asarray(start), row_end=jnp.asarray(end), row_goal=jnp.asarray(goal),
        n_rows=jnp.asarray([len(r) for r in rows], jnp.int32))


@pytest.fixture(scope="module")
def buf():
    b = replay.init(capacity=4 * T, episode_length=T, obs_size=1, goal_size=G, max_rows=3)
    # episode 1: one row (0, 10); episode 2: extrapolated rows (0,3) (0,7) (0,10);
    # episode 3: disjoint segments (0,4) (4,6); length 6, terminal
    eps = make_episodes([1, 2, 3], [10, 10, 6],
                        [[(0, 10)], [(0, 3), (0, 7), (0, 10)], [(0, 4), (4, 6)]],
                        terminal=[False, False, True])
    return replay.insert(b, eps)


def rows_of(buf, slot):
    n = int(buf.n_rows[slot])
    return [(int(buf.row_start[slot, r]), int(buf.row_end[slot, r])) for r in range(n)]


def draw(buf, strategy, n=4096, seed=0):
    f = jax.jit(lambda k: replay.sample(buf, k, n, reward_fn, strategy, 4))
    return jax.tree.map(np.asarray, f(jax.random.PRNGKey(seed)))


def decode(buf, batch):
    """Slot, t from the synthetic obs; the row the sample came from is not observable, so
    check the goal against the union of the episode's row windows containing t."""
    ep = (batch.obs[:, 0] // 1000).astype(int)
    t = (batch.obs[:, 0] % 1000).astype(int)
    return ep, t


def test_insert_layout(buf):
    assert int(buf.n_filled) == 3 and int(buf.ptr) == 3
    assert rows_of(buf, 1) == [(0, 3), (0, 7), (0, 10)]
    np.testing.assert_array_equal(buf.cum_rows[:4], [1, 4, 6, 6])


def test_rows_are_sampled_uniformly(buf):
    slot, start, end, goal = jax.jit(lambda k: replay.sample_rows(buf, k, 60000))(jax.random.PRNGKey(3))
    counts = np.bincount(np.asarray(slot) * 10 + np.asarray(-goal[:, 1]).astype(int) * -1, minlength=30)
    freq = counts[counts > 0] / 60000
    assert len(freq) == 6 and np.allclose(freq, 1 / 6, atol=0.01)


def test_transitions_are_sampled_uniformly_over_what_the_rows_cover(buf):
    """``by="transitions"`` (the UOF authors' flat memory): every covered (slot, row, t) as
    likely as any other, so a row weighs its length; t always lies in its row."""
    n = 120000
    slot, start, end, goal, t = map(np.asarray, jax.jit(
        lambda k: replay.sample_transitions(buf, k, n))(jax.random.PRNGKey(4)))
    assert ((start <= t) & (t < end)).all()
    row = goal[:, 1].astype(int)
    covered = {(s, r, u) for s in range(3) for r, (a, b) in enumerate(rows_of(buf, s))
               for u in range(a, b)}                       # 10 + (3 + 7 + 10) + (4 + 2) = 36
    drawn = list(zip(slot.tolist(), row.tolist(), t.tolist()))
    assert set(drawn) == covered
    counts = np.bincount([sorted(covered).index(d) for d in drawn[:20000]], minlength=36)
    assert np.allclose(counts / 20000, 1 / 36, atol=0.01)
    # the batch the learner sees: episode 3's short segment (4, 6) gets 2 of 36 draws, not 1 / 6
    batch = jax.tree.map(np.asarray, jax.jit(lambda k: replay.sample(
        buf, k, 30000, reward_fn, "future", 4, by="transitions"))(jax.random.PRNGKey(5)))
    ep, tt = decode(buf, batch)
    assert abs(np.mean((ep == 3) & (tt >= 4)) - 2 / 36) < 0.01


@pytest.mark.parametrize("strategy", replay.STRATEGIES)
def test_her_windows_and_rewards(buf, strategy):
    b = draw(buf, strategy)
    ep, t = decode(buf, b)
    slot = ep - 1
    np.testing.assert_array_equal(b.next_obs[:, 0], b.obs[:, 0] + 1)      # consecutive
    np.testing.assert_array_equal(b.action, t)                             # right action
    np.testing.assert_allclose(b.reward, np.asarray(reward_fn(jnp.stack([ep, t + 1], -1).astype(jnp.float32), b.goal)))
    original = b.goal[:, 0] < 0
    # ~20 % keep their row's own goal (k = 4)
    assert 0.16 < original.mean() < 0.24
    for i in np.flatnonzero(original)[:300]:
        r = int(b.goal[i, 1])
        s, e = rows_of(buf, slot[i])[r]
        assert s <= t[i] < e, "transition outside the window of the row whose goal it has"
    rel = ~original
    g_ep, g_t = b.goal[rel, 0].astype(int), b.goal[rel, 1].astype(int)
    if strategy == "random":
        assert set(np.unique(g_ep)) == {1, 2, 3}
        lengths = np.array([10, 10, 6])
        assert np.all(g_t <= lengths[g_ep - 1])
        return
    assert np.all(g_ep == ep[rel]), "relabelled goal from another episode"
    for i, gt in zip(np.flatnonzero(rel)[:600], g_t[:600]):
        windows = [(s, e) for s, e in rows_of(buf, slot[i]) if s <= t[i] < e]
        if strategy == "future":
            assert any(t[i] + 1 <= gt <= e for s, e in windows)
        elif strategy == "final":
            assert any(gt == e for s, e in windows)
        else:
            assert any(s <= gt <= e for s, e in windows)
    if strategy == "future":  # the whole future window is used, including its end
        assert g_t.max() == 10 and np.any(g_t == t[rel] + 1)


def test_terminal_only_on_last_step_of_terminal_episode(buf):
    b = draw(buf, "future", n=8192)
    ep, t = decode(buf, b)
    expect = (ep == 3) & (t == 5)
    np.testing.assert_array_equal(b.discount == 0.0, expect)
    assert expect.any()


def test_ring_overwrites_oldest():
    b = replay.init(capacity=2 * T, episode_length=T, obs_size=1, goal_size=G, max_rows=1)
    for ids in ([1], [2], [3]):
        b = replay.insert(b, make_episodes(ids, [T], [[(0, T)]]))
    assert int(b.ptr) == 1 and int(b.n_filled) == 2
    np.testing.assert_array_equal(b.achieved_goal[:, 0, 0], [3, 2])
    s = draw(b, "future", n=512)
    assert set(np.unique(s.obs[:, 0] // 1000).astype(int)) == {2, 3}


def test_capacity_is_in_transitions():
    b = replay.init(capacity=1_000_000, episode_length=40, obs_size=9, goal_size=2, max_rows=3)
    assert b.num_slots == 25_000 and b.obs.shape == (25_000, 41, 9)


def test_dropped_episode_has_no_row_and_is_never_sampled():
    """A dropped episode (length 0, e.g. a physics fault) gets no trajectory row from
    ``a2.episode_rows``, and the rows of its neighbours are all that sampling sees."""
    from mjxa2.a2 import demos as a2
    idx, goals = jnp.array([0, 0, 1, 1, 2, 2, 2, 2, 2, 2]), jnp.ones((T, G))
    start, end, goal, n = a2.episode_rows(idx, goals, jnp.int32(0), 3)
    assert int(n) == 0 and not np.any(start) and not np.any(end) and not np.any(goal)
    assert int(a2.episode_rows(idx, goals, jnp.int32(3), 3)[3]) == 2  # unchanged otherwise
    b = replay.init(capacity=4 * T, episode_length=T, obs_size=1, goal_size=G, max_rows=2)
    b = replay.insert(b, make_episodes([1, 2, 3, 4], [0, 10, 0, 5], [[], [(0, 10)], [], [(0, 5)]]))
    np.testing.assert_array_equal(b.cum_rows, [0, 1, 1, 2])
    for strategy in ("future", "final", "episode"):
        s = draw(b, strategy, n=2048)
        ep, t = decode(b, s)
        assert set(np.unique(ep)) == {2, 4} and np.all(t < np.where(ep == 2, 10, 5))

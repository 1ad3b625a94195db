"""UOF building blocks: option-segment rows and segment HER (thesis 5.3)."""

import jax
import jax.numpy as jnp
import numpy as np

from mjxa2 import replay, uof


def test_segment_rows_of_a_hand_made_episode():
    new = jnp.array([1, 0, 0, 1, 0, 1, 1, 0, 0, 1], bool)   # step 9 is past the length
    goal = jnp.arange(10, dtype=jnp.float32)[:, None] * 10
    start, end, g, n = uof.segment_rows(new, goal, jnp.int32(9), max_rows=6)
    assert int(n) == 4
    np.testing.assert_array_equal(start[:4], [0, 3, 5, 6])
    np.testing.assert_array_equal(end[:4], [3, 5, 6, 9])
    np.testing.assert_array_equal(g[:4, 0], [0, 30, 50, 60])
    # more segments than rows: the first max_rows are kept, the last one ends at the next start
    start, end, g, n = uof.segment_rows(new, goal, jnp.int32(9), max_rows=2)
    assert int(n) == 2 and end.tolist() == [3, 5]


def test_segment_her_never_relabels_across_an_option_boundary():
    T, E = 12, 8
    key = jax.random.PRNGKey(0)
    new = jax.random.uniform(key, (E, T)) < 0.3
    length = jnp.full(E, T, jnp.int32)
    # achieved goal at state t is t itself; the desired goal of a segment is −1 − its start
    ag = jnp.broadcast_to(jnp.arange(T + 1, dtype=jnp.float32)[None, :, None], (E, T + 1, 1))
    seg_goal = jnp.broadcast_to(-1.0 - jnp.arange(T, dtype=jnp.float32)[None, :, None], (E, T, 1))
    rows = jax.vmap(lambda n_, g_, l_: uof.segment_rows(n_, g_, l_, T))(new, seg_goal, length)
    seg_goal = -1.0 - rows[0][..., None].astype(jnp.float32)
    ep = replay.Episodes(obs=ag, achieved_goal=ag, action=jnp.zeros((E, T), jnp.int32),
                         length=length, terminal=jnp.zeros(E, bool), row_start=rows[0],
                         row_end=rows[1], row_goal=seg_goal, n_rows=rows[3])
    buf = replay.insert(replay.init(E * T, T, 1, 1, T), ep)
    b = replay.sample(buf, jax.random.PRNGKey(1), 4096, lambda a, g: -jnp.any(a != g, -1).astype(jnp.float32))
    t, g = np.asarray(b.obs[:, 0]).astype(int), np.asarray(b.goal[:, 0])
    # which episode each sample came from is not returned; check against every episode that
    # contains a segment consistent with (t, g) — a cross-boundary goal fits none of them
    starts, ends, nrows = map(np.asarray, (rows[0], rows[1], rows[3]))
    relabelled = g >= 0
    assert 0.6 < relabelled.mean() < 0.9                 # k = 4 → 0.8 relabelled
    for ti, gi in zip(t, g):
        ok = False
        for e in range(E):
            k = np.searchsorted(starts[e, :nrows[e]], ti, side="right") - 1
            s, en = starts[e, k], ends[e, k]
            ok |= (gi == -1.0 - s) if gi < 0 else (ti + 1 <= gi <= en)
        assert ok, (ti, gi)


def test_memory_table_counts_the_real_bytes():
    from mjxa2 import memory
    params = {"w": jnp.zeros((256, 256)), "b": jnp.zeros(256)}
    buf = replay.init(1000, 10, 5, 2, 3)
    assert memory.tree_bytes(params) == (256 * 256 + 256) * 4
    expect = memory.tree_bytes(buf)
    assert expect == sum(x.nbytes for x in jax.tree.leaves(buf)) > 100 * 11 * 5 * 4
    text = memory.table({"low": {"params": params, "replay": buf}, "high": {"params": params}})
    assert text.splitlines()[-1].split()[1] == f"{2 * memory.tree_bytes(params) / 2**20:.2f}"

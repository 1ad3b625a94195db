"""GAP model and MAGF filters (thesis 6.3.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxa2 import gap


def test_auc_matches_hand_values():
    assert gap.auc([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1]) == 0.75
    assert gap.auc([1, 2, 3], [0, 1, 1]) == 1.0
    assert gap.auc([0.5, 0.5], [0, 1]) == 0.5              # a tie counts one half
    assert np.isnan(gap.auc([1, 2], [1, 1]))


def test_filters_keep_exactly_the_grasps_beyond_their_thresholds():
    pred = gap.Labels(separated=jnp.array([0.2, 0.6, 0.9, 0.7]), dropped=jnp.zeros(4),
                      movement=jnp.array([0.001, 0.05, 0.002, 0.02]))
    assert gap.keep(pred, "I", y1_min=0.6).tolist() == [False, True, True, True]
    assert gap.keep(pred, "II", y3_max=0.02).tolist() == [True, False, True, True]
    assert gap.keep(pred, "III", 0.6, 0.02).tolist() == [False, False, True, True]
    with pytest.raises(ValueError, match="valid: I, II, III"):
        gap.keep(pred, "IV")


def test_gap_learns_the_consequences_of_synthetic_grasps():
    """Labels that depend on the grasp: height separates, a feature drops, x moves; the
    feature, like a point-cloud encoding, is a (noisy) function of the geometry."""
    n = 4096
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    pos = jax.random.uniform(k[0], (n, 3), minval=-0.1, maxval=0.1)
    rot = jnp.broadcast_to(jnp.eye(3), (n, 3, 3))
    w = jax.random.normal(k[1], (3, 256))
    feat = jnp.tanh(10.0 * pos @ w) + 0.1 * jax.random.normal(k[2], (n, 256))
    x = gap.grasp_input(pos, rot, feat)
    labels = gap.Labels(separated=(pos[:, 2] > 0).astype(jnp.float32),
                        dropped=(feat[:, 0] > 0.3).astype(jnp.float32),
                        movement=10.0 * jnp.abs(pos[:, 0]))   # O(1), as in cm
    cfg = gap.GAPConfig(hidden=(64, 64), batch_size=256, steps=400)
    params, losses = gap.train(jax.random.PRNGKey(1), x[:3072], jax.tree.map(lambda a: a[:3072], labels), cfg)
    assert float(losses[-20:].mean()) < 0.5 * float(losses[:20].mean())
    pred = gap.predict(params, x[3072:], cfg)
    held = jax.tree.map(lambda a: np.asarray(a[3072:]), labels)
    assert gap.auc(pred.separated, held.separated) > 0.95
    assert gap.auc(pred.dropped, held.dropped) > 0.9
    err = np.mean(np.abs(np.asarray(pred.movement) - held.movement))
    assert err < 0.5 * np.mean(np.abs(held.movement - held.movement.mean()))

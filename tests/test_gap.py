"""GAP model, MAGF filters and Algorithm 3 (thesis 6.3.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx.hooks.hook_manip import Grasp, HookManip, Outcome
from mjxa2.gam import gap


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


# --- Algorithm 3 (mjxa2.gam.magf) on a stand-in task ------------------------------------------------
class _Toy:
    """Episodes decided by the grasp value v = ``grasp.data``: separated when the policy picks
    action 1 and v > 0, dropped when v < −0.5, the others move by |v| / 10."""

    def rollout(self, grasp, policy, key):
        v = grasp.data
        a = policy(jnp.atleast_1d(v), key)
        z = jnp.zeros((), bool)
        return None, Outcome((a == 1) & (v > 0), v < -0.5, jnp.abs(v) / 10, z, z, jnp.zeros(()))

    label_grasps = HookManip.label_grasps


def _toy_setup(n=64):
    """A data set's arrays (the grasp value v in ``value``), GAP's inputs, a briefly trained GAP
    and a greedy policy (action 1 unless v ≤ −0.2)."""
    k = jax.random.split(jax.random.PRNGKey(3), 3)
    v = np.asarray(jax.random.uniform(k[0], (n,), minval=-1.0, maxval=1.0))
    arrays = {"tip": np.stack([v, 0 * v, 0 * v], -1), "rot": np.broadcast_to(np.eye(3), (n, 3, 3)),
              "feature": np.asarray(jax.random.normal(k[1], (n, 256))), "value": v,
              "hook": np.zeros(n, np.int32), "scene": np.arange(n) // 4}
    x = gap.grasp_input(arrays["tip"], arrays["rot"], arrays["feature"])
    cfg = gap.GAPConfig(hidden=(16,), batch_size=16, steps=5)
    labels = gap.Labels(*(jax.random.uniform(kk, (n,)) for kk in jax.random.split(k[2], 3)))
    params, _ = gap.train(jax.random.PRNGKey(0), x, labels, cfg)
    policy = lambda obs: (obs[0] > -0.2).astype(jnp.int32)
    return arrays, Grasp(data=jnp.asarray(v), hook=jnp.zeros(n, jnp.int32)), x, cfg, params, policy


def test_algorithm3_equals_running_only_the_kept_grasps():
    from mjxa2.gam import magf
    _, grasps, x, cfg, params, policy = _toy_setup()
    toy = _Toy()
    run = jax.jit(magf.make_algorithm3(toy, policy, cfg, batch_size=16))
    pred = gap.predict(params, x, cfg)
    y1, y3 = float(jnp.median(pred.separated)), float(jnp.median(pred.movement))
    metrics, _ = run(params, grasps, x, y1, y3)
    n = len(x)
    kept = {"all": np.ones(n, bool), **{s: np.asarray(gap.keep(pred, s, y1, y3))
                                         for s in gap.STRATEGIES}}
    assert 0 < kept["III"].sum() < kept["I"].sum() < n         # the filters bite
    for f in magf.FILTERS:
        alone = toy.label_grasps(policy, jax.tree.map(lambda a: a[kept[f]], grasps))
        m = metrics[f]
        assert int(m["kept"]) == kept[f].sum()
        assert float(m["discarded"]) == pytest.approx(1 - kept[f].mean())
        for k in ("separated", "dropped", "movement"):
            assert float(m[k]) == pytest.approx(float(np.mean(getattr(alone, k))), abs=1e-6)
    metrics, _ = run(params, grasps, x, 2.0, -1.0)              # nothing passes
    assert run._cache_size() == 1                                # thresholds are traced
    assert int(metrics["III"]["kept"]) == 0 and np.isnan(float(metrics["III"]["separated"]))
    assert int(metrics["all"]["kept"]) == n


def test_filter_stage_runs_the_policy_on_the_held_out_grasps(tmp_path, monkeypatch):
    """``train.py gam --stage filter``: Algorithm 3's episodes on the held-out scenes' grasps,
    their agreement with the GAP labels (one label changed: one disagreement)."""
    import json

    from flax import serialization

    from mjxa2.cli import gam as cli_gam
    from mjxa2.gam import data as gam_data
    arrays, grasps, x, cfg, params, policy = _toy_setup()
    toy = _Toy()
    monkeypatch.setattr(cli_gam, "_task", lambda out, actions, *a, **k: (None, toy, arrays, None))
    monkeypatch.setattr(cli_gam, "_load_policy", lambda out, manip, pcfg: policy)
    monkeypatch.setattr(gam_data, "FromRestart", lambda manip: manip)
    monkeypatch.setattr(gam_data, "restart_grasps", lambda a, index: Grasp(
        data=jnp.asarray(a["value"][index]), hook=jnp.asarray(a["hook"][index])))
    lab = {k: np.array(v) for k, v in toy.label_grasps(policy, grasps)._asdict().items()}
    (tmp_path / cli_gam.GAP).write_bytes(serialization.msgpack_serialize(jax.device_get(params)))
    (tmp_path / "config.json").write_text(json.dumps({"hooks": "2C", "policy": {
        "actions": "cm"}, "gap": {"hidden": [16], "test_split": 0.25, "label_batch": 8}}))
    _, test = cli_gam._split(arrays["scene"], 0.25, 0)
    config = {"seed": 0, "record": {"fast_compile": True}, "policy": {}, "gap": {},
              "filter": {"y1_min": 0.5, "y3_max": 0.0}}
    for flip, agree in ((False, 1.0), (True, 1 - 1 / test.sum())):
        if flip:
            i = np.flatnonzero(test)[0]
            lab["separated"][i] = ~lab["separated"][i]
        np.savez(tmp_path / cli_gam.LABELS, **lab)
        res = cli_gam.stage_filter(tmp_path, config, lambda *a: None)
        assert res["grasps"] == test.sum() and res["labels_agree"] == pytest.approx(agree)
    v = np.asarray(grasps.data)[test]
    assert res["all"]["separated"] == pytest.approx(np.mean(v > 0))   # policy picks 1 for v > 0
    pred = gap.predict(params, x[test], cfg)
    for s in gap.STRATEGIES:
        assert res[s]["kept"] == int(np.sum(gap.keep(pred, s, 0.5, 0.0)))
    saved = json.loads((tmp_path / cli_gam.METRICS).read_text())["filter"]["I"]
    assert saved == pytest.approx(res["I"], abs=1e-6)


class _ToyOverflowing(_Toy):
    """:class:`_Toy` whose episodes from grasps with v > 0.5 overflowed (MuJoCo Warp)."""

    def rollout(self, grasp, policy, key):
        _, o = super().rollout(grasp, policy, key)
        return None, o._replace(overflow=grasp.data > 0.5)


def test_algorithm3_leaves_overflowed_episodes_out_of_the_rates():
    """Kept / discarded are GAP's decisions; the rates are over the kept episodes whose physics
    did not overflow, ``physics_overflows`` counts the kept ones that did."""
    from mjxa2.gam import magf
    _, grasps, x, cfg, params, policy = _toy_setup()
    toy = _ToyOverflowing()
    metrics, out = jax.jit(magf.make_algorithm3(toy, policy, cfg, batch_size=16))(
        params, grasps, x, 0.0, 1.0)
    v = np.asarray(grasps.data)
    sound = v <= 0.5
    np.testing.assert_array_equal(np.asarray(out.overflow), ~sound)
    m = metrics["all"]
    assert int(m["kept"]) == len(v) and int(m["physics_overflows"]) == int((~sound).sum()) > 0
    alone = _Toy().label_grasps(policy, jax.tree.map(lambda a: a[sound], grasps))
    for k in ("separated", "dropped", "movement"):
        assert float(m[k]) == pytest.approx(float(np.mean(getattr(alone, k))), abs=1e-6)

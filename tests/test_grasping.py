"""Task-agnostic grasps from a partial point cloud (CPU): the cloud lies on the hooks' boxes and
not on the table, the antipodal grasps touch the hook within the opening, the best grasp of each
scene lifts its hook through :meth:`HookScene.grasp` + :meth:`HookScene.lift`, and the PointNet
feature is 256-d with a decreasing self-supervised loss (thesis 6.3.1)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs_mjx.hooks import hook_scene as hooks
from envs_mjx.gripper.scene import TABLE_Z
from mjxa2.gam import camera, grasp_sampler, pointnet

R = np.sqrt(0.5)
FLAT = np.array([R, -R, 0.0, 0.0])          # lying flat, arms along +y
UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])    # arms up
INVERTED = np.array([0.0, 1.0, 0.0, 0.0])   # arms down, resting on them
CENTRE = np.array(hooks.CENTRE)
CAM = camera.CameraConfig(resolution=32, fov=24.0)
GRASP = grasp_sampler.GraspConfig(n_points=1024, n_seeds=96)   # every valid point of these clouds
FAR = CENTRE + [0.6, 0.6, 0.0075]           # out of the cameras' view


def yawed(quat, yaw):
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]), quat)
    return out


def scene_qpos(s, rng):
    """Four single-hook scenes (flat, upright, inverted, flat; random yaw and offset; hook 1 far
    away) and two "2C" scenes with both hooks free, apart."""
    q0, qs = jnp.asarray(s.mj_model.qpos0), []
    for quat, z in ((FLAT, 0.0075), (UPRIGHT, 0.0075), (INVERTED, 0.0435), (FLAT, 0.0075)):
        xy = rng.uniform(-0.03, 0.03, 2)
        qs.append(s.set_hooks(q0, jnp.array([CENTRE + [*xy, z], FAR]),
                              jnp.array([yawed(quat, rng.uniform(0, 2 * np.pi)), UPRIGHT])))
    for a, b in (((FLAT, 0.0075), (UPRIGHT, 0.0075)), ((INVERTED, 0.0435), (FLAT, 0.0075))):
        pos = [CENTRE + [-0.04, -0.04, a[1]], CENTRE + [0.04, 0.04, b[1]]]
        quat = [yawed(a[0], rng.uniform(0, 2 * np.pi)), yawed(b[0], rng.uniform(0, 2 * np.pi))]
        qs.append(s.set_hooks(q0, jnp.array(pos), jnp.array(quat)))
    return jnp.stack(qs)


@pytest.fixture(scope="module")
def pipeline():
    """One compiled, vmapped program over the six scenes: cloud → 10 grasps → the best one
    executed (grasp, lift) on the hook its contacts lie on."""
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    keep, exclude = camera.hook_geoms(s), camera.gripper_bodies(s)
    body, hook_body = jnp.asarray(s.mj_model.geom_bodyid), jnp.asarray(s.hook_body)
    qs = scene_qpos(s, np.random.default_rng(0))

    def run(q, key):
        d = mjx.kinematics(s.sys, mjx.make_data(s.sys).replace(qpos=q))   # poses only
        cloud = camera.point_cloud(s.sys, d, keep, exclude, CAM)
        cands = grasp_sampler.candidates(key, cloud.points, cloud.normals, cloud.valid, GRASP)
        g = grasp_sampler.select(cands, 10, GRASP)         # = antipodal_grasps(key, …, cfg=GRASP)
        near = jnp.argmin(jnp.where(cloud.valid, jnp.linalg.norm(
            cloud.points - g.contacts[0, 0], axis=-1), jnp.inf))
        hook = jnp.argmax(body[cloud.geom[near]] == hook_body)   # the label, not the generator's
        res = s.lift(s.grasp(d, g.tip[0], g.quat[0]), hook)
        return d, cloud, g, hook, res.replace(data=None), cands

    out = jax.jit(jax.vmap(run))(qs, jax.random.split(jax.random.PRNGKey(0), len(qs)))
    return (s, keep) + out


def box_distance(s, d, i, geom, p):
    """Distance of ``p`` from the surface of box ``geom`` of scene ``i`` (+ outside, − inside)."""
    local = np.asarray(d.geom_xmat[i, geom]).T @ (p - np.asarray(d.geom_xpos[i, geom]))
    q = np.abs(local) - s.mj_model.geom_size[geom]
    return np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0)


def surface_distance(s, keep, d, i, p):
    """Distance of ``p`` from the nearest hook box surface of scene ``i``."""
    return min(abs(box_distance(s, d, i, g, p)) for g in keep)


@pytest.mark.slow
def test_point_cloud_lies_on_the_hooks(pipeline):
    s, keep, d, cloud, *_ = pipeline
    valid = np.asarray(cloud.valid)
    assert valid.shape == (6, len(CAM.views) * CAM.resolution ** 2)
    assert np.all(valid.sum(1) > 80), valid.sum(1)
    for i in range(6):
        pts, nrm = np.asarray(cloud.points[i])[valid[i]], np.asarray(cloud.normals[i])[valid[i]]
        geom = np.asarray(cloud.geom[i])[valid[i]]
        assert np.all(np.isin(geom, keep))                       # no table, no gripper
        assert pts[:, 2].min() > TABLE_Z                         # … nothing at table height
        for p, n, g in zip(pts[::7], nrm[::7], geom[::7]):
            assert abs(box_distance(s, d, i, g, p)) < 1e-5       # on the hit box's surface
            assert box_distance(s, d, i, g, p + 1e-3 * n) > 5e-4  # the normal points outwards
            rot = np.asarray(d.geom_xmat[i, g])                  # … from the face p lies on
            local, nl = rot.T @ (p - np.asarray(d.geom_xpos[i, g])), rot.T @ n
            k = np.argmax(np.abs(nl))
            assert abs(nl[k]) > 0.9999
            assert abs(local[k] - np.sign(nl[k]) * s.mj_model.geom_size[g, k]) < 1e-5
    # single-hook scenes: every point on hook 0; the 2C scenes see both hooks
    hook_of = np.asarray(s.mj_model.geom_bodyid)[np.asarray(cloud.geom)]
    assert np.all((hook_of[:4] == s.hook_body[0]) | ~valid[:4])
    for i in (4, 5):
        assert set(hook_of[i][valid[i]]) == set(s.hook_body.tolist())


@pytest.mark.slow
def test_grasps_touch_the_hook_within_the_opening(pipeline):
    s, keep, d, cloud, g, *_ = pipeline
    assert np.all(np.asarray(cloud.valid).sum(1) <= GRASP.n_points)
    pts = [np.asarray(p)[v] for p, v in zip(cloud.points, cloud.valid)]
    valid = np.asarray(g.valid)
    assert valid.shape == (6, 10) and np.all(valid.sum(1) >= 5), valid.sum(1)
    width = np.asarray(g.width)[valid]
    assert np.all(width > 0.004) and np.all(width < 0.066)
    score = np.asarray(g.score)
    assert np.all(np.diff(np.where(valid, score, -1.0), axis=1) <= 1e-6)   # best first
    for i in range(6):
        for j in np.flatnonzero(valid[i]):
            for c in np.asarray(g.contacts[i, j]):
                assert surface_distance(s, keep, d, i, c) < 1e-5
            r = np.asarray(g.rot[i, j])
            np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-5)
            assert np.linalg.det(r) > 0.99 and r[2, 2] >= 0.0           # never from below
            m = np.zeros(9)
            mujoco.mju_quat2Mat(m, np.asarray(g.quat[i, j], np.float64))
            np.testing.assert_allclose(m.reshape(3, 3), r, atol=1e-5)
            # the contacts lie between the open fingers, about the closing axis
            loc = (np.asarray(g.contacts[i, j]) - np.asarray(g.tip[i, j])) @ r
            assert np.all(np.abs(loc[:, 1]) < 0.035) and np.all(np.abs(loc[:, 0]) < 0.006)
            # no cloud point inside an open finger (capsule bounding boxes)
            loc = (pts[i] - np.asarray(g.tip[i, j])) @ r
            inside = (np.abs(loc[:, 0]) < 0.008) & (loc[:, 2] > -0.013) & (loc[:, 2] < 0.033)
            assert not np.any(inside & (np.abs(loc[:, 1]) > 0.035) & (np.abs(loc[:, 1]) < 0.051))


@pytest.mark.slow
def test_best_grasp_lifts_its_hook(pipeline):
    hook, res = pipeline[-3], pipeline[-2]
    success = np.asarray(res.success)
    print("lift success of the best generated grasp:", success.astype(int), success.mean())
    assert success.sum() >= 5, (success, np.asarray(res.rise), np.asarray(hook))
    assert np.all(np.asarray(hook)[:4] == 0)


def test_mat_to_quat_matches_mujoco():
    qs = np.random.default_rng(1).normal(size=(50, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    mats = np.zeros((50, 9))
    for q, m in zip(qs, mats):
        mujoco.mju_quat2Mat(m, q)
    out = jax.jit(jax.vmap(grasp_sampler.mat_to_quat))(jnp.asarray(mats.reshape(-1, 3, 3), jnp.float32))
    np.testing.assert_allclose(np.asarray(out), qs * np.sign(qs[:, :1]), atol=1e-5)


@pytest.mark.slow
def test_encoder_features_and_pretext_loss(pipeline):
    cloud, g, cands = pipeline[3], pipeline[4], pipeline[-1]
    cfg = pointnet.EncoderConfig(steps=40, batch=16, n_crop=32, grasp_cfg=GRASP)
    params, losses = jax.jit(lambda k, c, g: pointnet.train_encoder(k, c, g, cfg))(
        jax.random.PRNGKey(0), cloud, cands)
    losses = np.asarray(losses)
    assert losses.shape == (40, 4) and np.all(np.isfinite(losses))
    assert losses[-10:, 0].mean() < 0.8 * losses[:10, 0].mean(), losses[:, 0]
    feats = jax.jit(lambda g: pointnet.features(params, cloud.points[0], cloud.valid[0], g, cfg))
    f = feats(jax.tree_util.tree_map(lambda x: x[0], g))
    assert f.shape == (10, 256) and bool(jnp.all(jnp.isfinite(f)))
    assert bool(jnp.any(f != 0)) and float(jnp.std(f[:, :8], axis=0).max()) > 0   # grasps differ
    assert jax.eval_shape(feats, g).shape == (6, 10, 256)

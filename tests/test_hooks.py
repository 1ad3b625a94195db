"""GAM hook scenes on MJX (CPU): hook geometry and keypoints, dropped scenes that settle without
interpenetration, and the lift test on a free hook and on an interlocked pair (thesis 6.3.3)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs_mjx.hooks import hook_scene as hooks
from envs_mjx.gripper.scene import TABLE_Z

N = 4
R = np.sqrt(0.5)
FLAT = np.array([R, -R, 0.0, 0.0])      # −90° about x: the hook lies flat, arms along +y
INVERTED = np.array([0.0, 1.0, 0.0, 0.0])  # 180° about x: arms down
CENTRE = np.array(hooks.CENTRE)


def hook_contacts(s: hooks.HookScene, qpos) -> list[float]:
    """Distances of the hook–hook contacts MuJoCo (C) finds at ``qpos``: an independent check
    of MJX's box–box collisions."""
    m, d = s.mj_model, mujoco.MjData(s.mj_model)
    d.qpos[:] = np.asarray(qpos)
    mujoco.mj_forward(m, d)
    hook = set(s.hook_body.tolist())
    return [c.dist for c in d.contact[:d.ncon]
            if m.geom_bodyid[c.geom1] in hook and m.geom_bodyid[c.geom2] in hook]


@pytest.fixture(scope="module")
def dropped():
    """N settled "3C" scenes from one compiled, vmapped generator."""
    s = hooks.HookScene(hooks.HookConfig(task="3C"))
    q, d = jax.jit(jax.vmap(lambda k: (s.drop_qpos(k), s.generate(k))))(
        jax.random.split(jax.random.PRNGKey(0), N))
    return s, q, d


@pytest.fixture(scope="module")
def lifted():
    """The lift test, one compiled program, on "2C" scenes with hook 0 lying flat and grasped
    top-down at its bar centre: (free) hook 1 far away; (interlocked) hook 1 upside down astride
    hook 0's right arm, its left arm standing inside hook 0's opening; (tilted) the free scene
    grasped with the gripper rolled 30° about its local x (the bar's axis)."""
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    a = CENTRE + [0.0, 0.0, 0.007]
    q0 = jnp.asarray(s.mj_model.qpos0)
    free = s.set_hooks(q0, jnp.array([a, CENTRE + [0.12, 0.12, 0.007]]), jnp.array([FLAT, FLAT]))
    lock = s.set_hooks(q0, jnp.array([a, CENTRE + [0.068, 0.025, 0.0435]]),
                       jnp.array([FLAT, INVERTED]))

    up = jnp.array([1.0, 0, 0, 0])
    tilt = jnp.array([np.cos(np.pi / 12), np.sin(np.pi / 12), 0, 0])

    def run(q, quat):
        d = s.grasp(s.make_state(q), jnp.asarray(a, jnp.float32), quat)
        return d.qpos[s.finger_qpos], s.lift(d, 0).replace(data=None)

    fingers, res = jax.jit(jax.vmap(run))(jnp.stack([free, lock, free]), jnp.stack([up, up, tilt]))
    return s, (free, lock), fingers, res


def test_hook_geometry():
    for task, (kind, n) in hooks.TASKS.items():
        s = hooks.HookScene(hooks.HookConfig(task=task))
        m = s.mj_model
        parts = hooks.HOOK_PARTS[kind]
        assert s.n_hooks == n and len(s.hook_body) == n
        mass = 0.02 + 0.01 * (len(parts) - 1)
        np.testing.assert_allclose(m.body_mass[s.hook_body], mass, rtol=1e-6)
        assert np.all(m.geom_type[np.isin(m.geom_bodyid, s.hook_body)] == mujoco.mjtGeom.mjGEOM_BOX)
    # extents (hook frame): C x ±0.05, z −0.007…0.043; C+ up to 0.053; S x ±0.025, z ±0.071
    for kind, lo, hi in (("C", (-0.05, -0.007), (0.05, 0.043)),
                         ("C+", (-0.05, -0.007), (0.05, 0.053)),
                         ("S", (-0.025, -0.071), (0.025, 0.071))):
        h = np.array([p[0] for p in hooks.HOOK_PARTS[kind]])
        c = np.array([p[1] for p in hooks.HOOK_PARTS[kind]])
        np.testing.assert_allclose((c - h).min(0)[[0, 2]], lo, atol=1e-9)
        np.testing.assert_allclose((c + h).max(0)[[0, 2]], hi, atol=1e-9)
    # keypoints sit on inner faces: the C arms' (x = 0.043 − 0.007), the S end bars' (0.064 − 0.007)
    assert hooks.KEYPOINTS["C"][1] == (0.036, 0.0, 0.018)
    assert hooks.KEYPOINTS["S"][2] == (0.0, 0.0, 0.057)
    assert [len(hooks.KEYPOINTS[k]) for k in ("C", "C+", "S")] == [3, 5, 4]


def test_keypoints_at_known_pose():
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    m, d = s.mj_model, mujoco.MjData(s.mj_model)
    p0, p1 = np.array([-0.5, 0.05, 0.2]), np.array([-0.6, -0.05, 0.17])
    rz = np.array([R, 0.0, 0.0, R])                    # 90° about z: local x → world y
    d.qpos[:] = np.asarray(s.set_hooks(jnp.asarray(m.qpos0), jnp.array([p0, p1]),
                                       jnp.array([rz, FLAT])))
    mujoco.mj_kinematics(m, d)
    kp = np.asarray(s.keypoints(mjx.put_data(m, d)))
    assert kp.shape == (2, 3, 3)
    np.testing.assert_allclose(kp[0], p0 + np.array([[0, 0, 0], [0, 0.036, 0.018],
                                                     [0, -0.036, 0.018]]), atol=1e-6)
    np.testing.assert_allclose(kp[1], p1 + np.array([[0, 0, 0], [0.036, 0.018, 0],
                                                     [-0.036, 0.018, 0]]), atol=1e-6)


@pytest.mark.slow
def test_dropped_scenes_settle(dropped):
    s, _, d = dropped
    assert d.qpos.shape[0] == N and bool(jnp.all(jnp.isfinite(d.qpos)))
    speed = np.asarray(jax.vmap(s.hook_speed)(d))
    assert bool(jnp.all(jax.vmap(s.settled)(d))), speed   # max |qvel| < 0.2 m/s, rad/s
    pos = np.asarray(jax.vmap(s.hook_pos)(d))
    assert np.all(pos[..., 2] > TABLE_Z) and np.all(pos[..., 2] < TABLE_Z + 0.1)
    assert np.all(np.abs(pos[..., :2] - CENTRE[:2]) < 0.15)    # in the GAM workspace
    assert np.ptp(pos[:, 0, 0]) > 1e-3                         # scenes differ
    # no interpenetration: MJX's deepest contact and MuJoCo's own hook–hook contacts
    assert float(jnp.max(jax.vmap(s.penetration)(d))) < 2e-3
    contacts = [hook_contacts(s, q) for q in d.qpos]
    assert min(sum(contacts, [0.0])) > -2e-3
    # dropped together, hooks often end up touching (30–31 of 32 "3C" scenes at other seeds)
    assert sum(min(c + [1.0]) < 0.0 for c in contacts) >= N // 2


@pytest.mark.slow
def test_drop_placement_is_collision_free(dropped):
    s, q, _ = dropped
    for qi in q:
        assert min(hook_contacts(s, qi) + [1.0]) > 0.0
    z = np.asarray(q)[:, s.hook_qpos + 2]
    np.testing.assert_allclose(z[:, 0], TABLE_Z + 0.1, atol=1e-6)  # the first at the drop height
    assert np.all(z[:, 1:] >= TABLE_Z + 0.1 - 1e-6) and np.all(z < TABLE_Z + 0.45)


@pytest.mark.slow
def test_lift_free_hook_succeeds(lifted):
    _, _, fingers, res = lifted
    assert np.all(np.asarray(fingers[:2]) < 0.0075)      # closed on the 0.014 m bar
    assert np.all(np.asarray(fingers[2]) < 0.01)         # … across it, rolled 30° (≤ 0.0096)
    for i in (0, 2):                                     # top-down and rolled 30°
        assert bool(res.success[i]) and not bool(res.dropped[i]) and not bool(res.carried[i])
        assert float(res.rise[i, 0]) > 0.12 and abs(float(res.rise[i, 1])) < 1e-3


@pytest.mark.slow
def test_lift_interlocked_pair_fails(lifted):
    s, (_, lock), _, res = lifted
    assert min(hook_contacts(s, lock) + [1.0]) > -1e-3   # the pair starts touching at most
    assert not bool(res.success[1]) and bool(res.carried[1]) and not bool(res.dropped[1])
    assert float(res.rise[1, 1]) > s.cfg.carry_threshold

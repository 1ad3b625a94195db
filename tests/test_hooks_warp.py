"""The GAM hook scenes under both physics implementations (CPU): MJX-JAX's path is the one the
other hook tests pin (and bitwise the values recorded below); under MuJoCo Warp (warp-lang's CPU
kernels, skipped without warp-lang) the contact reads — deepest penetration, hook-to-hook
distance, both fingers on a hook — pick each world's contacts out of the shared pool and agree
with MJX-JAX's on the same states, the pool is sized from the batch and an undersized one is
reported as an overflow, by the data and by an episode's outcome."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs_mjx.gripper import scene
from envs_mjx.gripper.scene import FINGER_MAX
from envs_mjx.hooks import hook_manip as hm
from envs_mjx.hooks import hook_scene as hooks
from mjxa2.gam import data as gam_data

pytestmark = pytest.mark.slow   # MJX models of every task / MuJoCo Warp kernels

R = np.sqrt(0.5)
FLAT = np.array([R, -R, 0.0, 0.0])
INVERTED = np.array([0.0, 1.0, 0.0, 0.0])
UP = np.array([1.0, 0.0, 0.0, 0.0])
CENTRE = np.array(hooks.CENTRE)
needs_warp = pytest.mark.skipif(not scene.warp_available(), reason="needs warp-lang")

# MJX-JAX outputs of the program in test_jax_path_is_unchanged, recorded from the code before the
# physics implementation became an option (float32 values; XLA at tests/conftest.py's
# --xla_backend_optimization_level=0, which the values depend on)
SETTLED_QPOS = [-0.5199999809265137, 2.6328619189344704e-13, 0.7598823308944702, 1.0,
    1.495906697124294e-11, 0.0, 0.0, 0.03486671671271324, 0.03486671671271324, -0.5389602184295654,
    0.001669563353061676, 0.22703838348388672, 0.29195305705070496, 0.013520990498363972,
    0.9198124408721924, 0.2617742419242859, -0.520759105682373, 0.00480780191719532,
    0.26703837513923645, -0.23906369507312775, -0.005660698749125004, -0.8797380328178406,
    -0.4109470248222351]
SETTLED_PENETRATION = [0.0]
GRASP_QPOS = [-0.5199999809265137, -2.0926595417462834e-13, 0.1669221967458725, 1.0, 0.0, 0.0, 0.0,
    0.008838634938001633, 0.008838634938001633, -0.5199999809265137, -3.753137036710541e-07,
    0.16679738461971283, 0.7071262001991272, -0.7070874571800232, -1.418964390431654e-10,
    -1.5488825499954118e-10, -0.5, -4.440901356719632e-20, 0.18764559924602509, 0.7071068286895752,
    -0.7071068286895752, 0.0, 0.0]
STEP_OBS = [0.0, -0.0009576556039974093, 0.014808639883995056, 0.03600001335144043,
    0.016799049451947212, 0.011859133839607239, -0.03600001335144043, 0.016799049451947212,
    0.011859133839607239, 0.6294369101524353, -0.7770350575447083, 0.0033585727214813232,
    0.003801724873483181, 0.020083874464035034, 0.0007452815189026296, 0.03180114924907684,
    0.05563700199127197, 0.01806756481528282, 0.02432355284690857, -0.01572638750076294,
    0.01900741457939148, 0.03383052349090576, 0.6319658756256104, -0.7698071599006653,
    0.0648987889289856, 0.06167850270867348, 2.3245811462402344e-06, -3.7036247704236303e-06,
    0.03762967884540558, 0.9999995231628418, -0.0009614854352548718, 6.731488247169182e-05,
    -0.00011612906382652, 0.012575913220643997, 1.0, 0.0]
STEP_REWARD = [-10.007241249084473]
STEP_HELD = [0.0]
STEP_GAP = [-0.0010216647060588002]


def test_default_impl_and_world_index():
    assert hooks.HookConfig().impl == "jax"
    assert hooks.HookScene(hooks.HookConfig(task="2C", impl="auto")).impl == scene.resolve_impl("auto")
    x = jnp.zeros((2, 3, 5))
    assert int(hooks.world_index(x[0, 0])) == 0
    np.testing.assert_array_equal(jax.vmap(hooks.world_index)(x[0]), [0, 1, 2])
    np.testing.assert_array_equal(jax.vmap(jax.vmap(hooks.world_index))(x),
                                  np.arange(6).reshape(2, 3))
    # a level over which x is not batched is not one of the physics call's worlds
    np.testing.assert_array_equal(
        jax.vmap(lambda y: jax.vmap(lambda _: hooks.world_index(y))(jnp.arange(4)))(x[0]),
        np.repeat(np.arange(3)[:, None], 4, 1))


@pytest.mark.parametrize("task", tuple(hooks.TASKS))
def test_physics_capacity_bounds_every_contact_mjx_can_make(task):
    """MuJoCo Warp's room per world covers MJX-JAX's contact slots and constraint rows, with the
    contact cap (``max_contact_points``, which MuJoCo Warp does not read) and without."""
    for cap in (0, -1):
        s = hooks.HookScene(hooks.HookConfig(task=task, impl="jax", max_contact_points=cap))
        contacts, rows = scene.physics_capacity(s.mj_model)
        d = mjx.make_data(s.sys)
        assert contacts >= d._impl.contact.dist.shape[0] > 0
        assert rows >= d._impl.efc_J.shape[0] > 0


def test_jax_path_is_unchanged():
    s = hooks.HookScene(hooks.HookConfig(task="2C", settle_steps=20, close_steps=5))
    assert s.impl == "jax"              # the default on the CPU
    cm = hm.HookManip(s, hm.ManipConfig(move_steps=4, settle_steps=2))
    q = s.set_hooks(jnp.asarray(s.mj_model.qpos0),
                    jnp.array([CENTRE + [0, 0, 0.007], CENTRE + [0.02, 0.0, 0.03]]),
                    jnp.array([FLAT, FLAT]))

    @jax.jit
    def run(key):
        d = s.steps(s.make_state(s.drop_qpos(key)), 20)
        g = s.grasp(s.make_state(q), CENTRE + [0, 0, 0.007], jnp.array([1.0, 0, 0, 0]))
        st = cm.step(cm.reset(hm.Grasp(g, jnp.int32(0))), jnp.int32(4))
        return (d.qpos, s.penetration(d), g.qpos, st.obs, st.reward, cm.held(st.data, 0),
                s._hook_gap(st.data, 0))

    out = jax.device_get(run(jax.random.PRNGKey(3)))
    ref = (SETTLED_QPOS, SETTLED_PENETRATION, GRASP_QPOS, STEP_OBS, STEP_REWARD, STEP_HELD,
           STEP_GAP)
    for got, want in zip(out, ref):
        np.testing.assert_array_equal(np.asarray(got, np.float32).ravel(),
                                      np.asarray(want, np.float32))


def settled_states(s: hooks.HookScene) -> dict:
    """Restart states (``mjxa2.gam.data.STATE_FIELDS``) of two "2C" scenes stepped by MuJoCo C:
    (lock) hook 0 flat, grasped top-down at its bar centre, hook 1 upside down astride its right
    arm; (miss) hook 1 lying across hook 0's bar, the fingers closed 0.05 m above hook 0.
    Fingers closed over 50 steps, then 150 more: the hooks rest."""
    a = CENTRE + [0.0, 0.0, 0.007]
    q0 = jnp.asarray(s.mj_model.qpos0)
    lock = s.set_hooks(q0, jnp.array([a, CENTRE + [0.068, 0.025, 0.0435]]),
                       jnp.array([FLAT, INVERTED]))
    across = hm.quat_mul(jnp.array([R, 0.0, 0.0, R]), jnp.asarray(FLAT, jnp.float32))
    stack = s.set_hooks(q0, jnp.array([a, CENTRE + [0.0, 0.0, 0.0215]]),
                        jnp.stack([jnp.asarray(FLAT, jnp.float32), across]))
    rows = []
    for qpos, tip in ((lock, a), (stack, a + [0.0, 0.0, 0.05])):
        m, d = s.mj_model, mujoco.MjData(s.mj_model)
        q = np.array(qpos, np.float64)
        g = s.gripper_qpos
        q[g:g + 3], q[g + 3:g + 7], q[s.finger_qpos] = tip, UP, FINGER_MAX
        d.qpos[:], d.mocap_pos[0], d.mocap_quat[0], d.ctrl[:] = q, tip, UP, 0.0
        for _ in range(200):
            mujoco.mj_step(m, d)
        assert np.max(np.abs(d.qvel[s.hook_qvel[:, None] + np.arange(6)])) < s.cfg.settle_tol
        rows.append({f: np.array(getattr(d, f), np.float32) for f in gam_data.STATE_FIELDS})
    return {f: np.stack([r[f] for r in rows]) for f in gam_data.STATE_FIELDS}


def contact_reads(s: hooks.HookScene, manip: hm.HookManip, state: dict):
    """Per world: penetration, each hook's gap to the others, whether each hook is held."""
    def one(st):
        d = gam_data.restore(s, st)
        gap = jnp.stack([s._hook_gap(d, i) for i in range(s.n_hooks)])
        held = jnp.stack([manip.held(d, h) for h in range(s.n_hooks)])
        return s.penetration(d), gap, held, s.physics_overflow(d)
    return one


@needs_warp
def test_warp_contact_reads_agree_with_jax():
    """The same two settled states under both implementations, vmapped (warp also as a nested
    2 × 2 batch, worlds swapped): every world reads its own contacts. MJX-JAX without its
    contact cap, so that it reports every hook pair."""
    cfg = hooks.HookConfig(task="2C", worlds=4, max_contact_points=-1)
    sj = hooks.HookScene(dataclasses.replace(cfg, impl="jax"))
    sw = hooks.HookScene(dataclasses.replace(cfg, impl="warp"))
    state = settled_states(sj)
    pj, gj, hj, oj = jax.device_get(jax.jit(jax.vmap(contact_reads(sj, hm.HookManip(sj), state)))(
        state))
    warp_one = contact_reads(sw, hm.HookManip(sw), state)
    pw, gw, hw, ow = jax.device_get(jax.jit(jax.vmap(warp_one))(state))
    nested = jax.tree.map(lambda x: jnp.stack([x, x[::-1]]), state)
    pn, gn, hn, on = jax.device_get(jax.jit(jax.vmap(jax.vmap(warp_one)))(nested))
    # lock: hook 0 held; miss: nothing held, the hooks touch
    np.testing.assert_array_equal(hj, [[True, False], [False, False]])
    assert np.all(gj[1] < hooks.PLACE_GAP) and pj[1] > 0
    assert not oj.any() and not ow.any() and not on.any()
    for p, g, h in ((pw, gw, hw), (pn[0], gn[0], hn[0]), (pn[1, ::-1], gn[1, ::-1], hn[1, ::-1])):
        np.testing.assert_array_equal(h, hj)
        np.testing.assert_allclose(p, pj, atol=3e-4)
        np.testing.assert_array_equal(g > hooks.PLACE_GAP, gj > hooks.PLACE_GAP)
        near = gj < 2 * hooks.PLACE_GAP       # warp reports only pairs within its margin
        np.testing.assert_allclose(g[near], gj[near], atol=3e-4)
        assert np.all(g[~near] >= 2 * hooks.PLACE_GAP - 1e-6)


@needs_warp
def test_warp_overflow_is_reported_per_world():
    """A contact pool sized for one world, filled by eight: after a forward (no overflow bit, more
    contacts than room) and after a step (the bit) the worlds report an overflow; sized for the
    eight, none does."""
    state = None
    for worlds, want in ((1, True), (8, False)):
        s = hooks.HookScene(hooks.HookConfig(task="2C", impl="warp", worlds=worlds))
        if state is None:
            state = jax.tree.map(lambda x: np.concatenate([x] * 4), settled_states(s))
        def run(st):
            d = gam_data.restore(s, st)
            return s.physics_overflow(d), s.physics_overflow(mjx.step(s.sys, d))
        for over in jax.jit(jax.vmap(run))(state):
            assert bool(np.any(over)) == want


@needs_warp
def test_warp_overflowed_episodes_are_flagged():
    """Labelling episodes (SLM: the lift, shortened) from eight restart states at once: with
    MuJoCo Warp's pool sized for one world the outcomes report the overflow
    (``GraspLabels.overflow``, which the GAM stages leave out and count); sized for the eight,
    as ``stage_worlds`` sizes a label batch, none does."""
    state = None
    for worlds, want in ((1, True), (8, False)):
        s = hooks.HookScene(hooks.HookConfig(task="2C", impl="warp", worlds=worlds,
                                             lift_steps=4, hold_steps=2))
        if state is None:
            state = jax.tree.map(lambda x: np.concatenate([x] * 4), settled_states(s))
        task = gam_data.FromRestart(hm.HookManip(s, hm.ManipConfig(action_set="SLM")))
        grasps = hm.Grasp(data=state, hook=jnp.zeros(8, jnp.int32))
        labels = jax.jit(lambda g: task.label_grasps(lambda obs: jnp.zeros((), jnp.int32), g))(
            grasps)
        assert bool(np.any(labels.overflow)) == want


def test_pipeline_sizes_the_warp_batch():
    rc = gam_data.RecordConfig(chunk=8, stab_chunk=32, grasps_per_scene=10)
    hook = gam_data.task_configs("2C", rc)[0]
    assert hook.impl == "jax" and hook.worlds == max(8 * 32, 32 * 12)
    hook = gam_data.task_configs("2C", rc, impl="auto", worlds=4096)[0]
    assert hook.impl == "auto" and hook.worlds == 4096

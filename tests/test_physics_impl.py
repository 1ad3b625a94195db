"""The physics implementation of the gripper tasks (MJX-JAX or MuJoCo Warp): the option and its
recording, MuJoCo Warp's contact pool sized from the batch, overflows detected and counted, and
the batch masking that MuJoCo Warp's shared leaves need. The JAX path's exactness is what the
other tests (resume, faults, the scripted tasks) check; the Warp tests run where warp-lang is
installed (its CPU kernels; the GPU numbers are in bench/results/warp_h200)."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import envs_mjx
from envs_mjx.gripper import scene
from envs_mjx.core import where_batch
from mjxa2.cli import common as cli, runner

ROOT = Path(__file__).resolve().parents[1]
GRIPPER_TASKS = ("chest_push", "chest_pick_and_place", "block_stack", "uof_task1")


def test_where_batch_takes_shared_leaves_from_new():
    mask = jnp.array([True, False, True])
    new = {"per_env": jnp.ones((3, 2)), "shared": jnp.full((5, 2), 7.0), "scalar_env": jnp.ones(3)}
    old = {"per_env": jnp.zeros((3, 2)), "shared": jnp.zeros((5, 2)), "scalar_env": jnp.zeros(3)}
    out = where_batch(mask, new, old)
    np.testing.assert_array_equal(out["per_env"], [[1, 1], [0, 0], [1, 1]])
    np.testing.assert_array_equal(out["scalar_env"], [1, 0, 1])
    np.testing.assert_array_equal(out["shared"], new["shared"])


@pytest.mark.slow
@pytest.mark.parametrize("task", GRIPPER_TASKS)
def test_physics_capacity_bounds_every_contact_mjx_can_make(task):
    """MJX-JAX allocates a slot for every contact its collision functions can return and a
    constraint row for each: MuJoCo Warp's room per world must be at least that."""
    env = envs_mjx.make(task)
    contacts, rows = scene.physics_capacity(env.mj_model)
    d = mjx.make_data(env.sys)
    assert contacts >= d._impl.contact.dist.shape[0] > 0
    assert rows >= d._impl.efc_J.shape[0] > 0


@pytest.mark.slow
@pytest.mark.parametrize("task", GRIPPER_TASKS)
def test_physics_capacity_bounds_every_contact_mjx_can_make_with_box_fingers(task):
    """The same with the authors' box fingers (``SceneConfig.finger_shape="box"``): a finger on
    a block is a box–box pair, 8 contacts in the bound where MJX-JAX keeps 4 slots, so the
    bound grows with the boxes and still covers MJX-JAX's slots and rows."""
    base = envs_mjx.default_config(task).scene
    env = envs_mjx.make(task, scene=scene.with_physics(base, finger_shape="box"))
    capsule = envs_mjx.make(task, scene=scene.with_physics(base, finger_pad_dx=0.0))
    contacts, rows = scene.physics_capacity(env.mj_model)
    d = mjx.make_data(env.sys)
    assert contacts >= d._impl.contact.dist.shape[0] > 0
    assert rows >= d._impl.efc_J.shape[0] > 0
    # each finger–block pair: 8 contacts instead of the capsule's 2
    m = env.mj_model
    blocks = sum(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_contype[g] == scene.OBJECT
                 for g in range(m.ngeom))
    assert contacts - scene.physics_capacity(capsule.mj_model)[0] >= 2 * blocks * (8 - 2)


def test_warp_capacity_bits_leave_out_the_iteration_caps():
    assert scene.WARP_CAPACITY_OVERFLOWS == (1 << 12) - 1 - (1 << 9) - (1 << 10)


@pytest.mark.slow
def test_impl_option_is_checked_and_resolved():
    assert scene.resolve_impl("jax") == "jax"
    assert scene.resolve_impl("auto") == ("warp" if jax.default_backend() == "gpu"
                                          and scene.warp_available() else "jax")
    with pytest.raises(ValueError, match="jax, warp, auto"):
        scene.resolve_impl("cpp")
    with pytest.raises(ValueError, match="resolve auto first"):
        envs_mjx.make("chest_push", scene=dataclasses.replace(
            envs_mjx.default_config("chest_push").scene, impl="auto"))
    r = subprocess.run([sys.executable, str(ROOT / "train.py"), "--task", "chest_push",
                        "--agent", "ddpg", "--physics-impl", "cuda"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "valid: jax, warp, auto" in r.stderr
    r = subprocess.run([sys.executable, str(ROOT / "train.py"), "--physics-impl", "jax"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "apply to the gripper tasks" in r.stderr


def test_resume_keeps_the_recorded_physics():
    def new():
        return {"task": "chest_push", "physics": {"substeps": None, "solver": None,
                                                  "impl": "warp"}}
    assert "physics" not in runner.keep_recorded_impl(new(), {"task": "chest_push"}, "auto")
    old = {"physics": {"substeps": 6, "solver": [2, 4], "impl": "warp"}}
    got = runner.keep_recorded_impl({"task": "chest_push", "physics": {
        "substeps": 6, "solver": [2, 4], "impl": "jax"}}, old, "auto")
    assert got["physics"]["impl"] == "warp"
    # an explicit choice is compared as given
    assert runner.keep_recorded_impl(new(), {"task": "chest_push"}, "warp") == new()


@pytest.mark.slow
def test_make_env_sizes_warp_data_for_the_run():
    config = {"task": "block_stack", "members": [{}] * 3,
              "run": {"episodes": 16, "test_episodes": 30},
              "physics": {"substeps": None, "solver": None, "impl": "jax"}}
    assert cli.make_env(config).scene.impl == "jax"
    I = envs_mjx.make("block_stack").num_subgoals
    assert cli.physics_worlds(config, I) == 3 * (I + 2) * 30




@pytest.mark.slow
@pytest.mark.skipif(not scene.warp_available(), reason="needs warp-lang")
def test_warp_overflow_is_detected_and_faults_the_world():
    """A contact pool sized for one world, stepped with eight: the worlds that found no room
    report an overflow (and a fault); sized for the eight, none does."""
    base = envs_mjx.default_config("block_stack").scene

    def overflows(worlds):
        env = envs_mjx.make("block_stack", scene=dataclasses.replace(base, impl="warp",
                                                                    worlds=worlds))

        @jax.jit
        def run(keys):
            s = jax.vmap(env.reset)(keys)
            s = jax.vmap(env.step)(s, jnp.zeros((keys.shape[0], 4)))
            return jax.vmap(env.physics_overflow)(s), jax.vmap(env.physics_fault)(s)
        return [np.asarray(x) for x in run(jax.random.split(jax.random.PRNGKey(0), 8))]

    over, fault = overflows(1)
    assert over.any() and np.all(fault[over])
    over, fault = overflows(8)
    assert not over.any() and not fault.any()


@pytest.mark.slow
@pytest.mark.skipif(not scene.warp_available(), reason="needs warp-lang")
def test_warp_box_fingers_fit_the_contact_pool():
    """Under MuJoCo Warp with the authors' box fingers, the contact pool sized for exactly the
    batch (:func:`scene.physics_capacity` × worlds) holds every contact of a scripted
    ChestPickAndPlace episode (its box–box pairs go through its convex multi-contact, at most
    4 each), and the scripted controller still solves it."""
    n = 2
    base = envs_mjx.default_config("chest_pick_and_place").scene
    box = dataclasses.replace(scene.with_physics(base, finger_shape="box"), impl="warp", worlds=n)
    env = envs_mjx.make("chest_pick_and_place", scene=box)

    @jax.jit
    def run(keys):
        def body(s, _):
            s = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            hit = env.goal_achieved(s.obs["achieved_goal"], jax.vmap(env.final_goal)(s))
            nacon = s.pipeline_state._impl.nacon[0]            # the batch's, shared by the worlds
            return s, (jax.vmap(env.physics_overflow)(s), hit, nacon)
        s0 = jax.vmap(env.reset)(keys)
        return jax.lax.scan(body, s0, None, length=env.episode_length)[1]

    over, hit, nacon = (np.asarray(x) for x in run(jax.random.split(jax.random.PRNGKey(0), n)))
    assert not over.any() and hit.any(axis=0).all(), (over.any(axis=0), hit.any(axis=0))
    assert 0 < nacon.max() <= env.naconmax, (nacon.max(), env.naconmax)


def test_resume_refuses_an_agent_trained_under_other_settings(capsys):
    recorded = {"hidden": [64, 128, 64], "normalize": True}
    with pytest.raises(SystemExit) as e:
        runner.check_agent_config("train.py", Path("run"), recorded,
                               {"hidden": (64, 128, 64), "normalize": False, "init": "orthogonal"})
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and "differs in: init, normalize" in err
    runner.check_agent_config("train.py", Path("run"), recorded,
                           {"hidden": (64, 128, 64), "normalize": True})   # the same: no exit


def test_jacobian_layout_option_reaches_the_model():
    """``SceneConfig.jacobian`` sets MuJoCo's ``opt.jacobian`` (the default leaves MuJoCo's
    own ``auto``); a bad value names the valid ones."""
    default = envs_mjx.default_config("block_stack").scene
    assert envs_mjx.make("block_stack").mj_model.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO
    sparse = envs_mjx.make("block_stack", scene=dataclasses.replace(default, jacobian="sparse"))
    assert sparse.mj_model.opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
    with pytest.raises(ValueError, match="valid|one of auto, dense, sparse"):
        dataclasses.replace(default, jacobian="banded")


@pytest.mark.slow
def test_sparse_jacobian_gives_the_dense_physics():
    """The sparse layout steps the same physics as the dense one (MJX-JAX, float rounding):
    the scripted BlockStack controller for 12 control steps from the same reset states, where
    the gripper moves, grasps and touches the block."""
    default = envs_mjx.default_config("block_stack").scene
    runs = []
    for jac in ("dense", "sparse"):
        env = envs_mjx.make("block_stack", scene=dataclasses.replace(default, jacobian=jac))

        @jax.jit
        def run(key, env=env):
            s = jax.vmap(env.reset)(jax.random.split(key, 2))
            body = lambda s, _: (jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s)), None)
            return jax.lax.scan(body, s, None, length=12)[0].pipeline_state.qpos
        runs.append(np.asarray(run(jax.random.PRNGKey(0))))
    moved = np.abs(runs[0] - np.asarray(jax.jit(jax.vmap(env.reset))(
        jax.random.split(jax.random.PRNGKey(0), 2)).pipeline_state.qpos)).max()
    assert moved > 0.01                                  # the gripper went somewhere
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-4)

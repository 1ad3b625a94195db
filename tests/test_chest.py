"""ChestPush / ChestPickAndPlace on MJX (CPU): shapes, the reset layout, goal/reward
consistency, the subgoal chains, the door latch, and scripted controllers that open the chest
and put the block in — proof that both tasks are solvable within 50 steps and that their
subgoals come in order. One compiled rollout program and one compiled step per task."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.gripper import chest, scene

N = 8
SIZES = {"chest_push": (7, 3, 0.12), "chest_pick_and_place": (8, 4, 0.10)}
#: every test here compiles an MJX program or reads its results: not in -m "not slow"
pytestmark = pytest.mark.slow


def scripted_rollout(env):
    """One compiled program: N resets and the scripted controller over an episode; (reset
    states, last state, per-step records as numpy arrays)."""
    def run(key):
        s0 = jax.vmap(env.reset)(jax.random.split(key, N))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            sg = jax.vmap(env.subgoals)(nxt)
            ag = nxt.obs["achieved_goal"]
            rec = {"hit": env.goal_achieved(ag[:, None], sg),
                   "final": env.goal_achieved(ag, nxt.obs["desired_goal"]),
                   "reward_ok": nxt.reward == env.compute_reward(ag, nxt.obs["desired_goal"]),
                   "fault": jax.vmap(env.physics_fault)(nxt), "sg_last": sg[:, -1],
                   "desired": nxt.obs["desired_goal"], "door": ag[:, 0],
                   "latched": nxt.info["door_latched"],
                   "finite": jnp.all(jnp.isfinite(nxt.obs["observation"]), axis=-1)}
            return nxt, rec

        last, out = jax.lax.scan(body, s0, None, length=env.episode_length)
        return s0, last, out

    s0, last, out = jax.jit(run)(jax.random.PRNGKey(0))
    return s0, last, jax.tree.map(np.asarray, out)


@pytest.fixture(scope="module", params=sorted(SIZES))
def task(request):
    """(name, env, reset states, last state, per-step rollout records, jitted vmapped step)."""
    env = envs_mjx.make(request.param)
    return (request.param, env, *scripted_rollout(env), jax.jit(jax.vmap(env.step)))


def test_shapes_and_reset_layout(task):
    name, env, s0, _, _, _ = task
    goal_size, n_sub, upper = SIZES[name]
    assert (env.obs_size, env.goal_size, env.num_subgoals, env.action_size) == (44, goal_size,
                                                                                n_sub, 4)
    assert env.episode_length == 50 and not env.discrete
    assert s0.obs["observation"].shape == (N, 44)
    for k in ("observation", "achieved_goal", "desired_goal"):
        assert s0.obs[k].dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(s0.obs[k])))
    for k in ("achieved_goal", "desired_goal"):
        assert s0.obs[k].shape == (N, goal_size)
    assert s0.reward.shape == s0.done.shape == (N,) and not bool(jnp.any(s0.done))
    ag, dg = np.asarray(s0.obs["achieved_goal"]), np.asarray(s0.obs["desired_goal"])
    cp = np.asarray(s0.info["chest_pos"])
    # chest: fixed at (−0.70, 0, 0.21) as in v1.2; door closed; final goal at the chest centre
    np.testing.assert_allclose(cp, np.tile([-0.70, 0.0, 0.21], (N, 1)), atol=1e-6)
    np.testing.assert_allclose(ag[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(dg[:, 0], upper)
    np.testing.assert_allclose(dg[:, 1:4], cp + [0.05, 0.0, -0.035], atol=1e-6)
    # block in the widened object range, on the table, clear of the gripper's start
    b = ag[:, 1:4]
    assert np.all((b[:, 0] >= -0.54) & (b[:, 0] <= -0.40) & (np.abs(b[:, 1]) <= 0.15))
    np.testing.assert_allclose(b[:, 2], scene.BLOCK_Z, atol=1e-3)
    assert np.all(np.linalg.norm(b[:, :2] - np.array(scene.GRIPPER_START[:2]), axis=1) >= 0.06)
    np.testing.assert_allclose(ag[:, 4:7], np.tile(scene.GRIPPER_START, (N, 1)), atol=1e-3)
    # observation layout: gripper (8), block (16), door q, q̇, 3 keypoints (xyz, velocity)
    obs = np.asarray(s0.obs["observation"])
    np.testing.assert_allclose(obs[:, :3], ag[:, 4:7])
    np.testing.assert_allclose(obs[:, 8:11], b)
    np.testing.assert_allclose(obs[:, 24], ag[:, 0])
    kp = obs[:, 26:].reshape(N, 3, 6)
    np.testing.assert_allclose(kp[:, :, 3:], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(kp[:, 0, :3] - kp[:, 1, :3], axis=1), 0.14,
                               atol=1e-6)                       # the door's two side edges


def test_subgoal_chain(task):
    name, env, s0, _, out, _ = task
    goal_size, n_sub, upper = SIZES[name]
    sg = np.asarray(jax.vmap(env.subgoals)(s0))
    ag = np.asarray(s0.obs["achieved_goal"])
    assert sg.shape == (N, n_sub, goal_size)
    np.testing.assert_allclose(sg[:, :, 0], upper)             # every subgoal: door open
    np.testing.assert_allclose(sg[:, -1], s0.obs["desired_goal"])
    np.testing.assert_allclose(out["sg_last"], out["desired"])  # along the rollout too
    # open: only the door differs from the current state
    np.testing.assert_allclose(sg[:, 0, 1:], ag[:, 1:], atol=1e-6)
    block = ag[:, 1:4]
    np.testing.assert_allclose(sg[:, 1, 1:4], block, atol=1e-6)
    if name == "chest_push":    # reach: tip 0.03 behind the block in x
        np.testing.assert_allclose(sg[:, 1, 4:7], block + [0.03, 0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(sg[:, 2, 4:7] - sg[:, 2, 1:4], [[0.03, 0.0, 0.0]] * N,
                                   atol=1e-6)
    else:                       # pick → above the chest (z 0.3) → drop
        np.testing.assert_allclose(sg[:, 1, 4:7], block, atol=1e-6)
        np.testing.assert_allclose(sg[:, 1:, 7], [[0.03, 0.03, 0.06]] * N)
        np.testing.assert_allclose(sg[:, 2, 1:4], sg[:, 2, 4:7])
        np.testing.assert_allclose(sg[:, 2, 3], 0.3)
        np.testing.assert_allclose(sg[:, 3, 4:7], sg[:, 2, 4:7])


def test_rewards_match_compute_reward(task):
    _, env, s0, _, out, _ = task
    assert out["reward_ok"].all() and out["finite"].all()
    assert bool(jnp.all(s0.reward == env.compute_reward(s0.obs["achieved_goal"],
                                                         s0.obs["desired_goal"])))


def test_scripted_controller_solves_in_order(task):
    _, _, _, last, out, _ = task
    hit, final = out["hit"], out["final"]                      # (T, N, I), (T, N)
    solved = final.any(axis=0)
    assert solved.sum() >= 6, solved
    assert not out["fault"].any()
    first_hit = np.where(hit.any(axis=0), hit.argmax(axis=0), 10**6)   # (N, I)
    assert np.all(np.diff(first_hit[solved], axis=1) > 0), first_hit
    assert np.all(np.asarray(last.info["t"]) == 50)


def test_door_latch(task):
    name, env, s0, _, out, step = task
    upper = SIZES[name][2]
    # along the scripted rollouts: once within 0.01 of fully open, fully open for good
    door, latched = out["door"], out["latched"]
    reached = np.maximum.accumulate(door >= upper - chest.LATCH_TOL, axis=0)
    np.testing.assert_array_equal(latched, reached)
    np.testing.assert_array_equal(door[latched], np.float32(upper))
    assert latched[-1].all() and door.min() >= 0.0
    # by hand: a door just short of the latch snaps open, one further off stays; a latched
    # door stays open even when set back; one pushed past its closed end is put back
    d = s0.pipeline_state
    qa = env._door_qpos
    q = jnp.array([upper - 0.005, upper - 0.03, upper - 0.05, -0.02] * (N // 4))
    flag = jnp.array([False, False, True, False] * (N // 4))
    s = s0.replace(pipeline_state=d.replace(qpos=d.qpos.at[:, qa].set(q)),
                   info=dict(s0.info, door_latched=flag))
    nxt = step(s, jnp.zeros((N, 4)))
    door = np.asarray(nxt.pipeline_state.qpos[:, qa])
    np.testing.assert_array_equal(np.asarray(nxt.info["door_latched"]),
                                  [True, False, True, False] * (N // 4))
    np.testing.assert_array_equal(door[0::4], np.float32(upper))
    np.testing.assert_array_equal(door[2::4], np.float32(upper))
    assert np.all(door[1::4] < upper - chest.LATCH_TOL)
    np.testing.assert_array_equal(door[3::4], 0.0)
    np.testing.assert_allclose(nxt.obs["achieved_goal"][:, 0], door)
    # the chest stays where reset put it
    np.testing.assert_array_equal(np.asarray(nxt.pipeline_state.qpos[:, env._chest_qpos]),
                                  np.asarray(s0.info["chest_pos"][:, 1]))


def test_physics_fault_flags_corrupted_state(task):
    _, env, s0, _, _, _ = task
    one = jax.tree.map(lambda x: x[0], s0)
    assert not bool(env.physics_fault(one))
    d = one.pipeline_state
    bad = one.replace(pipeline_state=d.replace(qpos=d.qpos.at[env._block_qpos].set(jnp.nan)))
    assert bool(env.physics_fault(bad))


def test_finger_pads_option_builds_two_capsules_per_finger():
    """``SceneConfig.finger_pad_dx`` > 0 puts two capsules per finger at x = ±dx; the A2 tasks
    use 0.0125 (the authors' 0.025-wide finger pads, ``scene.A2_SCENE``), 0 keeps one, at 0."""
    import dataclasses

    def finger_geoms(env):
        m = env.mj_model
        out = {}
        for f in ("finger_l", "finger_r"):
            body = m.body(f).id
            out[f] = sorted(round(float(m.geom_pos[g, 0]), 4)
                            for g in range(m.ngeom) if m.geom_bodyid[g] == body)
        return out

    base = envs_mjx.default_config("chest_pick_and_place").scene
    plain = envs_mjx.make("chest_pick_and_place",
                          scene=dataclasses.replace(base, finger_pad_dx=0.0))
    wide = envs_mjx.make("chest_pick_and_place")
    assert finger_geoms(plain) == {"finger_l": [0.0], "finger_r": [0.0]}
    assert finger_geoms(wide) == {"finger_l": [-0.0125, 0.0125], "finger_r": [-0.0125, 0.0125]}
    assert wide.mj_model.ngeom == plain.mj_model.ngeom + 2


def test_chest_y_range_option_draws_the_chest_y():
    """``chest_y_range`` 0.15 draws the chest's y from ±0.15 every episode (the range v1.2 sets
    but never uses); the default 0 keeps the chest at y = 0, where v1.2 loads it once."""
    env = envs_mjx.make("chest_pick_and_place", chest_y_range=chest.CHEST_Y_RANGE)
    s0 = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), N))
    cp = np.asarray(s0.info["chest_pos"])
    assert np.all(np.abs(cp[:, 1]) <= 0.15) and np.ptp(cp[:, 1]) > 0.05
    np.testing.assert_allclose(np.asarray(s0.pipeline_state.qpos[:, env._chest_qpos]), cp[:, 1])
    np.testing.assert_allclose(np.asarray(s0.obs["desired_goal"][:, 1:3]),
                               cp[:, :2] + [0.05, 0.0], atol=1e-6)


def test_finger_shape_box_builds_the_authors_finger_boxes():
    """``SceneConfig.finger_shape="box"``: each finger one box of the authors' full size 0.025 ×
    0.01 × 0.08 m (``iiwa14_parallel_jaw.urdf``), its inner face where the capsule's surface is
    (so the joints' sum is still the pad-to-pad width), reaching from 0.015 below the tip to
    0.065 above it, with the capsule's mass, contact bits and friction; an unknown shape, and
    the box with the A2 tasks' capsule pads, are refused."""
    import dataclasses

    import mujoco

    base = envs_mjx.default_config("chest_pick_and_place").scene
    cfg = scene.with_physics(base, finger_shape="box")
    assert (cfg.finger_shape, cfg.finger_pad_dx) == ("box", 0.0)
    assert scene.with_physics(base, finger_shape="capsule") == base      # the pads stay
    box = envs_mjx.make("chest_pick_and_place", scene=cfg).mj_model
    capsule = envs_mjx.make("chest_pick_and_place",
                            scene=dataclasses.replace(base, finger_pad_dx=0.0)).mj_model
    assert box.ngeom == capsule.ngeom
    for f, side in (("finger_l", 1.0), ("finger_r", -1.0)):
        g, c = box.geom(f).id, capsule.geom(f).id
        assert box.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        assert capsule.geom_type[c] == mujoco.mjtGeom.mjGEOM_CAPSULE
        np.testing.assert_allclose(2 * box.geom_size[g], [0.025, 0.01, 0.08])
        inner = box.geom_pos[g, 1] - side * box.geom_size[g, 1]
        assert abs(inner) < 1e-9
        assert abs(capsule.geom_pos[c, 1] - side * capsule.geom_size[c, 0]) < 1e-9
        z = box.geom_pos[g, 2] + np.array([-1, 1]) * box.geom_size[g, 2]
        np.testing.assert_allclose(z, [-0.015, 0.065], atol=1e-9)
        assert box.body_mass[box.body(f).id] == capsule.body_mass[capsule.body(f).id] == 0.02
        for a in ("geom_contype", "geom_conaffinity", "geom_friction", "geom_condim"):
            np.testing.assert_array_equal(getattr(box, a)[g], getattr(capsule, a)[c])
    # the fingers at 0.012 from the centre: the boxes' inner faces are 0.024 apart
    d = mujoco.MjData(box)
    for f in ("finger_l", "finger_r"):
        d.qpos[box.jnt_qposadr[box.joint(f).id]] = 0.012
    mujoco.mj_kinematics(box, d)
    left, right = (d.geom_xpos[box.geom(f).id, 1] for f in ("finger_l", "finger_r"))
    assert abs((left - 0.005) - (right + 0.005) - 0.024) < 1e-9
    with pytest.raises(ValueError, match="finger_shape must be one of capsule, box"):
        dataclasses.replace(base, finger_shape="sphere")
    with pytest.raises(ValueError, match="finger_pad_dx applies to capsule fingers"):
        dataclasses.replace(base, finger_shape="box")               # A2_SCENE's pads
    with pytest.raises(ValueError, match="finger_pad_dx applies to capsule fingers"):
        scene.with_physics(base, finger_pad_dx=0.0125, finger_shape="box")
    with pytest.raises(ValueError, match="finger_shape must be one of"):
        scene.with_physics(base, finger_shape="sphere")


def test_scripted_pick_and_place_with_box_fingers():
    """With the authors' box fingers the ChestPickAndPlace scripted controller still picks the
    block, lifts it above the chest (the third subgoal) and puts it in, as with the pads."""
    base = envs_mjx.default_config("chest_pick_and_place").scene
    env = envs_mjx.make("chest_pick_and_place", scene=scene.with_physics(base, finger_shape="box"))
    _, last, out = scripted_rollout(env)
    hit, final = out["hit"], out["final"]                      # (T, N, I), (T, N)
    assert not out["fault"].any() and out["finite"].all()
    assert hit[:, :, 2].any(axis=0).sum() >= 6, hit[:, :, 2].any(axis=0)   # lifted above the chest
    assert final.any(axis=0).sum() >= 6, final.any(axis=0)

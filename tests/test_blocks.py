"""BlockStack on MJX (CPU): shapes, goal/reward consistency, the subgoal chain, physics faults,
and a scripted controller that stacks both blocks — proof that the task is solvable, the
subgoals are right and grasps hold in MJX."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.gripper import scene

N = 8
#: every test here compiles an MJX program or reads its results: not in -m "not slow"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def env():
    return envs_mjx.make("block_stack")


def scripted_rollout(env):
    """One compiled program: N resets and a 50-step scripted rollout, with per-step subgoal
    hits, final-goal hits, rewards and faults."""
    def run(key):
        s0 = jax.vmap(env.reset)(jax.random.split(key, N))

        def body(s, _):
            nxt = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s))
            sg = jax.vmap(env.subgoals)(nxt)
            ag = nxt.obs["achieved_goal"]
            hit = env.goal_achieved(ag[:, None], sg)
            final = env.goal_achieved(ag, nxt.obs["desired_goal"])
            reward_ok = nxt.reward == env.compute_reward(ag, nxt.obs["desired_goal"])
            return nxt, (hit, final, reward_ok, jax.vmap(env.physics_fault)(nxt), sg)

        last, out = jax.lax.scan(body, s0, None, length=env.episode_length)
        return s0, last, out

    return jax.jit(run)(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def scripted(env):
    return scripted_rollout(env)


def test_reset_shapes_and_layout(env, scripted):
    s0, _, _ = scripted
    assert (env.obs_size, env.goal_size, env.num_subgoals, env.action_size) == (40, 10, 4, 4)
    assert s0.obs["observation"].shape == (N, 40)
    for k in ("achieved_goal", "desired_goal"):
        assert s0.obs[k].shape == (N, 10) and s0.obs[k].dtype == jnp.float32
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in s0.obs.values())
    blocks = np.asarray(s0.obs["achieved_goal"][:, :6]).reshape(N, 2, 3)
    np.testing.assert_allclose(blocks[..., 2], scene.BLOCK_Z, atol=1e-3)
    assert np.all(np.linalg.norm(blocks[:, 0, :2] - blocks[:, 1, :2], axis=-1) >= 0.06)
    targets = np.asarray(s0.info["targets"])
    base = targets[np.arange(N), np.asarray(s0.info["order"])[:, 0]]
    assert np.all(np.linalg.norm(blocks[..., :2] - base[:, None, :2], axis=-1) >= 0.08)
    # the stack: same xy, 0.03 apart, in the random order
    np.testing.assert_allclose(targets[:, 0, :2], targets[:, 1, :2])
    assert np.allclose(np.abs(targets[:, 0, 2] - targets[:, 1, 2]), 0.03)
    assert len({tuple(o) for o in np.asarray(s0.info["order"])}) == 2  # both orders drawn


def test_subgoal_chain(env, scripted):
    s0, _, _ = scripted
    sg = jax.vmap(env.subgoals)(s0)
    assert sg.shape == (N, 4, 10)
    np.testing.assert_allclose(sg[:, -1], s0.obs["desired_goal"])
    first = np.asarray(s0.info["order"])[:, 0]
    blocks = np.asarray(s0.obs["achieved_goal"][:, :6]).reshape(N, 2, 3)
    # pick 1: the tip at the first block of the order, nothing moved yet
    np.testing.assert_allclose(sg[:, 0, 6:9], blocks[np.arange(N), first])
    np.testing.assert_allclose(sg[:, 0, :6], blocks.reshape(N, 6))
    np.testing.assert_allclose(sg[:, :, 9], 0.03)


def test_rewards_match_compute_reward(scripted):
    _, _, (_, _, reward_ok, _, _) = scripted
    assert bool(jnp.all(reward_ok))


def test_scripted_controller_stacks(scripted):
    _, last, (hit, final, _, faults, _) = scripted
    hit, final = np.asarray(hit), np.asarray(final)          # (T, N, I), (T, N)
    solved = final.any(axis=0)
    assert solved.sum() >= N - 1, solved
    assert not bool(jnp.any(faults))
    # each subgoal of the chain is reached, in order, in the solved episodes
    first_hit = np.where(hit.any(axis=0), hit.argmax(axis=0), 10**6)   # (N, I)
    assert np.all(np.diff(first_hit[solved], axis=1) > 0), first_hit


def test_physics_fault_flags_corrupted_state(env, scripted):
    s0, _, _ = scripted
    one = jax.tree.map(lambda x: x[0], s0)
    assert not bool(env.physics_fault(one))
    d = one.pipeline_state
    bad = one.replace(pipeline_state=d.replace(qpos=d.qpos.at[10].set(jnp.nan)))
    assert bool(env.physics_fault(bad))
    far = one.replace(pipeline_state=d.replace(xpos=d.xpos.at[2, 0].set(30.0)))
    assert bool(env.physics_fault(far))


def test_fixed_solver_loop_gives_the_same_physics(env, scripted):
    """``SceneConfig.solver_loop="fixed"`` (:mod:`envs_mjx.gripper.fixed_solver`: MJX's solver iterations
    as a loop of known trip count) gives the scripted rollout of MJX's own while loop — the
    same states at every step up to float noise (bit for bit on the CPU when written) — and
    leaves MJX's solver as it was outside its trace."""
    import dataclasses

    from mujoco.mjx._src import solver as mjx_solver

    from envs_mjx.gripper import fixed_solver

    original = mjx_solver.solve
    fixed = envs_mjx.make("block_stack", scene=dataclasses.replace(env.scene, solver_loop="fixed"))
    _, last_f, (hit_f, final_f, _, _, _) = scripted_rollout(fixed)
    _, last, (hit, final, _, _, _) = scripted
    assert mjx_solver.solve is original
    np.testing.assert_allclose(last_f.pipeline_state.qpos, last.pipeline_state.qpos, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(hit_f), np.asarray(hit))
    np.testing.assert_array_equal(np.asarray(final_f), np.asarray(final))
    with pytest.raises(ValueError, match="solver_loop must be one of"):
        scene.with_physics(env.scene, solver_loop="scan")

    def whiles(jaxpr):      # data-dependent loops (fori_loops of static length trace as scans)
        n = 0
        for e in jaxpr.eqns:
            n += e.primitive.name == "while"
            for v in e.params.values():
                for sub in v if isinstance(v, (tuple, list)) else (v,):
                    inner = getattr(sub, "jaxpr", None)
                    n += whiles(getattr(inner, "jaxpr", inner)) if inner is not None else 0
        return n

    # where the solver stops early (a tolerance that ends some iterations), the masked loop
    # keeps what the while loop keeps
    from mujoco import mjx
    d = last.pipeline_state
    m = env.mj_model
    tol, m.opt.tolerance = m.opt.tolerance, 10.0
    loose = mjx.put_model(m)
    m.opt.tolerance = tol

    @functools.partial(jax.jit, static_argnums=2)
    def step(sys, d, patched=False):     # sys an argument: both models share one compile
        with fixed_solver.patched(patched):
            return jax.vmap(lambda d: mjx.step(sys, d).qacc)(d)

    stopped_early = step(loose, d)
    assert not np.allclose(stopped_early, step(env.sys, d), atol=1e-3)
    np.testing.assert_array_equal(step(loose, d, True), stopped_early)

    one = jax.tree.map(lambda x: x[:2], scripted[0])
    act = jnp.zeros((2, env.action_size))
    assert whiles(jax.make_jaxpr(jax.vmap(env.step))(one, act).jaxpr) == 1   # MJX's solver
    assert whiles(jax.make_jaxpr(jax.vmap(fixed.step))(one, act).jaxpr) == 0


# --- the authors' block and gripper (pybullet_multigoal_gym v1.2; docs/ab_physics.md) ---------
OLD_SCENE = scene.SceneConfig()      # target from the tip, the solid cube's inertia, one capsule
OFFSETS = (0.0, 0.0125, 0.015)       # grasp offsets from the block's centre along x (m)


def grasp_probe(env):
    """One compiled program: (a) the tip's drop (m) over 50 zero-action steps from reset;
    (b) per x offset of ``OFFSETS``, block 0 grasped with the tip that far off its centre
    (closed 3 steps, finger action −1), lifted 4 steps at z action 1 and held 3 steps (the tip
    catches up with its target): the block's rise (m) and its largest rotation (degrees) along
    the lift, then the tip's drop (m) over 10 more zero-motion steps holding it. (a) and (b)
    are rows of one batch stepped by one scan of ``env.step`` (one copy of the physics in the
    program: a fifth of the compile of a loop per phase)."""
    qa = env.free_joint("block0")[0]
    ga = env.gripper_qpos
    T, K = 50, len(OFFSETS)
    hold, lift = jnp.array([0.0, 0.0, 0.0, -1.0]), jnp.array([0.0, 0.0, 1.0, -1.0])
    schedule = jnp.concatenate([jnp.tile(hold, (3, 1)), jnp.tile(lift, (4, 1)),
                                jnp.tile(hold, (T - 7, 1))])            # close, lift, hold
    actions = jnp.concatenate([jnp.zeros((T, 1, 4)), jnp.tile(schedule[:, None], (1, K, 1))], 1)

    @jax.jit
    def run(key):
        s0 = env.reset(key)
        b = s0.pipeline_state.qpos[qa:qa + 3]

        def grasped(dx):
            qpos = s0.pipeline_state.qpos.at[ga:ga + 3].set(b + jnp.array([dx, 0.0, 0.0]))
            return s0.replace(pipeline_state=env.physics_reset(qpos))
        rows = jax.tree.map(lambda x, g: jnp.concatenate([x[None], g]), s0,
                            jax.vmap(grasped)(jnp.array(OFFSETS)))

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            q = s.pipeline_state.qpos
            return s, (q[:, qa + 2], q[:, qa + 3], q[:, ga + 2])
        _, (block_z, block_w, tip_z) = jax.lax.scan(body, rows, actions)
        return b, rows.pipeline_state.qpos[:, ga + 2], block_z, block_w, tip_z

    b, tip0, block_z, block_w, tip_z = jax.tree.map(np.asarray, run(jax.random.PRNGKey(3)))
    turn = 2 * np.degrees(np.arccos(np.clip(np.abs(block_w[3:7, 1:]), 0.0, 1.0))).max(0)
    return {"free_drop": float(tip0[0] - tip_z[T - 1, 0]), "rise": block_z[9, 1:] - b[2],
            "turn": turn, "held_drop": tip_z[9, 1:] - tip_z[19, 1:]}


@pytest.fixture(scope="module")
def probes(env):
    return grasp_probe(env), grasp_probe(envs_mjx.make("block_stack", scene=OLD_SCENE))


@pytest.fixture(scope="module")
def box_probe(env):
    """:func:`grasp_probe` with the authors' box fingers (``SceneConfig.finger_shape="box"``)."""
    box = scene.with_physics(env.scene, finger_shape="box")
    return grasp_probe(envs_mjx.make("block_stack", scene=box))


def test_block_inertia_is_the_authors_scaled_cube(env):
    """PyBullet loads the authors' block.urdf (2 kg, ``<inertia>`` 0.1, ``<inertia_scaling>``
    3, no URDF_USE_INERTIA_FROM_FILE) with 3 × the solid cube's inertia (getDynamicsInfo:
    9e-4 kg·m² per axis); the A2 tasks' block has that ratio, UOF's scene keeps the cube's."""
    cube = 0.05 * 0.03 ** 2 / 6
    body = env.mj_model.body("block0").id
    np.testing.assert_allclose(env.mj_model.body_inertia[body], [3 * cube] * 3, rtol=1e-4)
    old = envs_mjx.make("block_stack", scene=OLD_SCENE).mj_model
    np.testing.assert_allclose(old.body_inertia[body], [cube] * 3, rtol=1e-4)


def test_zero_action_keeps_the_gripper_up(probes):
    """A zero action leaves the gripper where it is: the mocap target accumulates from the
    mocap (``SceneConfig.target="mocap"``, the authors' ``end_effector_target``), so the weld's
    sag is paid once; built from the measured tip (``"tip"``) it sinks every step."""
    new, old = probes
    assert new["free_drop"] < 0.0003                    # ≈ 0.12 mm: the weld's sag, once
    assert old["free_drop"] > 0.003                     # ≈ 4.2 mm (0.084 mm a step)
    assert np.all(np.abs(new["held_drop"]) < 0.0003)    # holding the block: the sag, once
    held = old["rise"] > 0.1
    assert np.all(old["held_drop"][held] > 0.0005), old  # 0.07–0.11 mm a step


def test_off_centre_grasp_lifts_level(probes):
    """The authors' 2.5 cm-wide finger pads (two capsules per finger at x = ±0.0125) lift a
    block grasped 1.25 and 1.5 cm off its centre level; one capsule per finger lets it pivot
    (≈ 11° at 1.25 cm) or flip out (at 1.5 cm, where the capsule meets the block's edge)."""
    new, old = probes
    assert np.all(new["rise"] > 0.15) and np.all(new["turn"] < 3.0), new
    assert old["turn"][1] > 5.0 and (old["turn"][2] > 45.0 or old["rise"][2] < 0.05), old


def test_off_centre_grasp_lifts_level_with_box_fingers(probes, box_probe):
    """The authors' finger boxes themselves (0.025 m wide along x) lift a block grasped 1.25
    and 1.5 cm off its centre level, as the two-capsule pads do (on this CPU: 1.1° / 1.4°
    with the boxes, 0.17° / 1.7° with the pads), and hold it without sinking."""
    pads, _ = probes
    assert np.all(box_probe["rise"] > 0.15) and np.all(box_probe["turn"] < 3.0), box_probe
    assert np.all(np.abs(box_probe["held_drop"]) < 0.0003), box_probe
    assert np.all(np.abs(box_probe["turn"] - pads["turn"]) < 2.0), (box_probe, pads)

"""GAM manipulation task and DQN (CPU): the CM / HM action sets, SLM on a free and an interlocked
hook, leaving the workspace, the twin-Q DQN's update and hard target copy, the transition buffer
and the training loop on a toy task (thesis 6.3.3)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs_mjx.hooks import hook_manip as hm
from envs_mjx.hooks import hook_scene as hooks
from envs_mjx.gripper.scene import FINGER_MAX, TABLE_Z
from mjxa2.gam import policy as gam
from mjxa2.agents import gam_dqn
from mjxa2.core.replay import Transition

R = np.sqrt(0.5)
FLAT = np.array([R, -R, 0.0, 0.0])      # −90° about x: the hook lies flat, arms along +y
INVERTED = np.array([0.0, 1.0, 0.0, 0.0])  # 180° about x: arms down
CENTRE = np.array(hooks.CENTRE)
UP = np.array([1.0, 0.0, 0.0, 0.0])
# these programs run for well under a second: spend less compile time (≈ 40 % less on MJX steps)
FAST = {"xla_backend_optimization_level": 0}


def quat_mat(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def c_grasp(s: hooks.HookScene, qpos, tip) -> mjx.Data:
    """:meth:`hooks.HookScene.grasp` (top-down, fingers closing ``close_steps`` steps) stepped by
    MuJoCo C, so that the test compiles two MJX loops (action, lift) instead of three."""
    m, d = s.mj_model, mujoco.MjData(s.mj_model)
    q = np.array(qpos, np.float64)
    g = s.gripper_qpos
    q[g:g + 3], q[g + 3:g + 7], q[s.finger_qpos] = tip, UP, FINGER_MAX
    d.qpos[:], d.mocap_pos[0], d.mocap_quat[0], d.ctrl[:] = q, tip, UP, 0.0
    for _ in range(s.cfg.close_steps):
        mujoco.mj_step(m, d)
    return mjx.put_data(m, d)


@pytest.fixture(scope="module")
def episodes():
    """"2C" scenes, hook 0 lying flat and grasped top-down at its bar centre: (free) hook 1 far
    away; (lock) hook 1 upside down astride hook 0's right arm (test_hooks.py's pair); (edge) the
    free pair with hook 0 at x + 0.12 of the workspace centre; (miss) the free pair with the
    fingers closed 0.05 m above hook 0. Each gets SLM (the lift) and CM actions from the grasp
    state (every CM action for free; +x, +z, +Rx for lock; +x for edge and miss): two compiled
    programs."""
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    cm = hm.HookManip(s)
    slm = hm.HookManip(s, hm.ManipConfig(action_set="SLM"))
    q0 = jnp.asarray(s.mj_model.qpos0)
    a, e = CENTRE + [0.0, 0.0, 0.007], CENTRE + [0.12, 0.0, 0.007]
    free = s.set_hooks(q0, jnp.array([a, CENTRE + [0.12, 0.12, 0.007]]), jnp.array([FLAT, FLAT]))
    lock = s.set_hooks(q0, jnp.array([a, CENTRE + [0.068, 0.025, 0.0435]]),
                       jnp.array([FLAT, INVERTED]))
    edge = s.set_hooks(q0, jnp.array([e, CENTRE + [-0.1, -0.1, 0.007]]), jnp.array([FLAT, FLAT]))
    grasps = {"free": c_grasp(s, free, a), "lock": c_grasp(s, lock, a),
              "edge": c_grasp(s, edge, e), "miss": c_grasp(s, free, a + [0.0, 0.0, 0.05])}

    @jax.jit(compiler_options=FAST)
    def lift(d):
        g = hm.Grasp(d, jnp.int32(0))
        return slm.rollout(g, None, jax.random.PRNGKey(0))[1], cm.held(d, g.hook)

    @jax.jit(compiler_options=FAST)
    def step(d, action):
        s1 = cm.step(cm.reset(hm.Grasp(d, jnp.int32(0))), action)
        return s1.replace(data=None), d.mocap_pos[0], s1.data.mocap_pos[0], s1.data.mocap_quat[0]

    out = {k: lift(d) for k, d in grasps.items()}
    actions = {"free": range(12), "lock": (0, 4, 6), "edge": (0,), "miss": (0,)}
    steps = {k: [step(grasps[k], jnp.int32(i)) for i in actions[k]] for k in grasps}
    return s, cm, out, steps


def test_action_sets():
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    cm, hm_ = hm.HookManip(s), hm.HookManip(s, hm.ManipConfig(action_set="HM"))
    slm = hm.HookManip(s, hm.ManipConfig(action_set="SLM"))
    assert (cm.num_actions, hm_.num_actions, slm.num_actions) == (12, 25, 0)
    assert (cm.episode_steps, hm_.episode_steps, slm.episode_steps) == (3, 3, 0)
    p0 = np.array([-0.5, 0.02, 0.3])
    q0 = np.array([R, 0.0, 0.0, R])     # 90° about z: the gripper's local x is world y
    targets = jax.jit(jax.vmap(lambda t, a: t.targets(p0, q0, a), in_axes=(None, 0)),
                      static_argnums=0)
    # CM: world translations ±0.05, then ±30° about the gripper's local axes, pivoting on the tip
    pos, quat = map(np.asarray, targets(cm, jnp.arange(12)))
    eye = np.eye(3)
    signs = np.array([1.0, -1.0] * 3)[:, None]
    np.testing.assert_allclose(pos[:6] - p0, np.repeat(eye, 2, 0) * signs * 0.05, atol=1e-7)
    np.testing.assert_allclose(pos[6:], np.tile(p0, (6, 1)), atol=1e-7)
    np.testing.assert_allclose(quat[:6], np.tile(q0, (6, 1)), atol=1e-7)
    R0 = quat_mat(q0)
    for i in range(6):
        axis, sign = eye[i // 2], 1 - 2 * (i % 2)
        rel = R0.T @ quat_mat(quat[6 + i])            # rotation in the gripper frame
        q, v = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(q, rel.reshape(-1))
        mujoco.mju_quat2Vel(v, q, 1.0)                # axis · angle
        np.testing.assert_allclose(v, axis * sign * np.deg2rad(30.0), atol=1e-5)
    # +Rz turns the gripper's local x (world y) towards world −x
    np.testing.assert_allclose(quat_mat(quat[10])[:, 0], [-np.sin(np.pi / 6), np.cos(np.pi / 6),
                                                         0.0], atol=1e-6)
    # HM: 3 rings × 8 directions on the hemisphere of radius 0.035, then the top point
    pos, quat = map(np.asarray, targets(hm_, jnp.arange(25)))
    dp = pos - p0
    np.testing.assert_allclose(np.linalg.norm(dp, axis=1), 0.035, atol=1e-7)
    np.testing.assert_allclose(dp[:24, 2], np.repeat([0.0, 0.035 / 3, 0.07 / 3], 8), atol=1e-7)
    np.testing.assert_allclose(dp[24], [0.0, 0.0, 0.035], atol=1e-7)
    az = np.arctan2(dp[:24, 1], dp[:24, 0]).reshape(3, 8)
    np.testing.assert_allclose(np.mod(az - az[:, :1], 2 * np.pi), np.tile(np.arange(8) * np.pi / 4,
                                                                        (3, 1)), atol=1e-6)
    np.testing.assert_allclose(quat, np.tile(q0, (25, 1)), atol=1e-7)
    # the table floor: −z stops at tip height TABLE_Z + 0.013, or where a lower tip already is
    for z, want in ((0.19, TABLE_Z + 0.013), (TABLE_Z + 0.007, TABLE_Z + 0.007)):
        pos, _ = cm.targets(jnp.array([-0.5, 0.0, z]), jnp.asarray(q0), 5)
        np.testing.assert_allclose(float(pos[2]), want, atol=1e-6)


@pytest.mark.slow
def test_slm_lifts_free_hook(episodes):
    _, _, out, _ = episodes
    o, held = out["free"]
    assert bool(held)                                    # both fingers on the bar
    assert bool(o.separated) and not bool(o.dropped) and not bool(o.carried)
    assert float(o.movement) < 1e-3
    np.testing.assert_allclose(float(o.ret), 10.0, atol=1e-3)   # +10 + κ·(≈ 0 movement)


@pytest.mark.slow
def test_slm_does_not_separate_interlocked_pair(episodes):
    _, _, out, _ = episodes
    o, held = out["lock"]
    assert bool(held)
    assert not bool(o.separated) and bool(o.carried) and not bool(o.dropped)
    assert float(o.movement) > 0.02                      # hook 1 came up with hook 0
    np.testing.assert_allclose(float(o.ret), -float(o.movement), rtol=1e-5)   # 0 + κ·d_obj


@pytest.mark.slow
def test_cm_actions_keep_the_grasp(episodes):
    """The stability test's criterion: held after each CM action from the grasp state (−z stops
    at the table floor); +x moves the mocap 0.05 along world x, the far hook stays put."""
    _, _, _, steps = episodes
    for k in ("free", "lock"):
        held = [not bool(st.dropped) and not bool(st.done) for st, *_ in steps[k]]
        assert all(held), (k, held)
    st, m0, m1, mq = steps["free"][0]
    np.testing.assert_allclose(np.asarray(m1 - m0), [0.05, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(mq), UP, atol=1e-6)
    assert int(st.t) == 1 and abs(float(st.reward)) < 1e-3
    st, m0, m1, _ = steps["free"][5]                     # −z: the tip stays at the grasp height
    np.testing.assert_allclose(np.asarray(m1 - m0), 0.0, atol=1e-6)
    assert max(float(st.movement) for st, *_ in steps["lock"]) > 1e-3   # hook 1 disturbed


@pytest.mark.slow
def test_leaving_workspace_and_drop_terminate(episodes):
    s, cm, out, steps = episodes
    # edge: hook 0's centre ends at x + 0.17 of the centre: out of the workspace, −10, done
    st, *_ = steps["edge"][0]
    assert bool(out["edge"][1]) and bool(st.out) and bool(st.done) and not bool(st.dropped)
    np.testing.assert_allclose(float(st.reward), -10.0, atol=1e-3)
    # miss: the fingers closed on nothing: not held, the first action ends the episode, −10
    st, *_ = steps["miss"][0]
    assert not bool(out["miss"][1]) and bool(st.dropped) and bool(st.done) and not bool(st.out)
    np.testing.assert_allclose(float(st.reward), -10.0, atol=1e-3)
    o, _ = out["miss"]
    assert bool(o.dropped) and not bool(o.separated)     # SLM: the lift drops it, reward 0
    np.testing.assert_allclose(float(o.ret), 0.0, atol=1e-3)
    # observation: 2 hooks × (3 keypoints + quaternion), tip, quaternion, width, one-hot
    st, *_ = steps["edge"][0]
    obs = np.asarray(st.obs)
    assert cm.obs_size == obs.shape[0] == 2 * 13 + 8 + 2
    np.testing.assert_allclose(obs[-2:], [1.0, 0.0])
    np.testing.assert_allclose(obs[26:29], [0.17, 0.0, 0.007], atol=5e-3)    # tip − centre
    np.testing.assert_allclose(obs[0:3], obs[26:29], atol=5e-3)              # hook 0's centre
    assert 0.01 < obs[33] < 0.016                                            # on the 0.014 bar


@pytest.fixture(scope="module")
def agent():
    """A small twin-Q DQN (6 observations, 4 actions, target copy every 3 updates), its init
    and update jitted."""
    cfg = gam_dqn.GamDQNConfig(hidden=(32, 32), learning_rate=1e-3, target_period=3,
                               normalize=False)
    ag = gam_dqn.make_gam_dqn(6, 4, cfg)
    return ag._replace(init=jax.jit(ag.init)), jax.jit(ag.update, compiler_options=FAST)


def test_dqn_update_reduces_td_loss(agent):
    k_obs, k_act, k_rew, k_next = jax.random.split(jax.random.PRNGKey(1), 4)
    b = 32
    batch = Transition(obs=jax.random.normal(k_obs, (b, 6)),
                       action=jax.random.randint(k_act, (b,), 0, 4),
                       reward=jax.random.normal(k_rew, (b,)),
                       next_obs=jax.random.normal(k_next, (b, 6)), goal=jnp.zeros((b, 0)),
                       discount=jnp.ones((b,)).at[::2].set(0.0))

    agent, update = agent
    state = state0 = agent.init(jax.random.PRNGKey(0))
    losses = []
    for _ in range(60):
        state, info = update(state, batch)
        losses.append(float(info["loss"]))
    assert jax.tree.leaves(state0.params)[0].shape[0] == 2          # twin networks
    assert losses[-1] < 0.5 * losses[0], losses[::10]
    assert int(state.updates) == 60
    # twin-min greedy action and ε schedule (warm-up 2000, linear to 0.05 at 50000)
    q = agent.q_values(state.params, state.norm, batch.obs)
    np.testing.assert_array_equal(agent.act(state, batch.obs, None),
                                  np.argmax(np.min(np.asarray(q), 0), -1))
    np.testing.assert_allclose([float(agent.epsilon(k)) for k in (0, 1999, 2000, 25000, 50000,
                                                                  90000)],
                               [1.0, 1.0, 1.0 - 0.95 * 0.04, 1.0 - 0.95 * 0.5, 0.05, 0.05],
                               rtol=1e-6)


def test_dqn_hard_target_copy(agent):
    b = 32
    batch = Transition(obs=jnp.ones((b, 6)), action=jnp.zeros((b,), jnp.int32),
                       reward=jnp.ones((b,)), next_obs=jnp.ones((b, 6)), goal=jnp.zeros((b, 0)),
                       discount=jnp.ones((b,)))
    agent, update = agent
    st = agent.init(jax.random.PRNGKey(2))
    leaf = lambda p: np.asarray(jax.tree.leaves(p)[0])
    target = leaf(st.target_params)
    for n in range(1, 8):
        st, _ = update(st, batch)
        if n % 3 == 0:                                   # copied exactly every 3rd update
            np.testing.assert_array_equal(leaf(st.target_params), leaf(st.params))
            target = leaf(st.target_params)
        else:
            np.testing.assert_array_equal(leaf(st.target_params), target)
            assert not np.array_equal(leaf(st.params), target)


def test_buffer_keeps_valid_transitions_in_order():
    buf = gam.buffer_init(5, 2)
    valid = jnp.array([[True, True, False], [True, False, False]])
    ep = hm.Episode(obs=jnp.arange(12.0).reshape(2, 3, 2), action=jnp.arange(6).reshape(2, 3),
                    reward=jnp.arange(6.0).reshape(2, 3), next_obs=jnp.zeros((2, 3, 2)),
                    discount=jnp.ones((2, 3)), valid=valid)
    buf = gam.buffer_add(gam.buffer_add(buf, ep), ep)
    assert int(buf.size) == 5 and int(buf.ptr) == 1          # 6 valid rows in 5 slots: wrapped
    np.testing.assert_array_equal(np.asarray(buf.action), [3, 1, 3, 0, 1])


class _Bandit:
    """A pure-JAX stand-in for :class:`HookManip` in the loop: 3 steps, the reward 1 for action
    (obs[0] > 0), else 0; one grasp = one fixed observation sign."""

    episode_steps, obs_size, num_actions = 3, 2, 2

    def rollout(self, grasp, policy, key):
        obs = jnp.stack([jnp.where(grasp.hook > 0, 1.0, -1.0), 1.0])
        keys = jax.random.split(key, 3)
        a = jax.vmap(lambda k: jnp.asarray(policy(obs, k), jnp.int32))(keys)
        r = (a == (obs[0] > 0)).astype(jnp.float32)
        o = jnp.tile(obs, (3, 1))
        ep = hm.Episode(o, a, r, o, jnp.array([1.0, 1.0, 0.0]), jnp.ones(3, bool))
        z = jnp.zeros(())
        return ep, hm.Outcome(r[-1] > 0, z > 0, z, z > 0, z > 0, jnp.sum(r))


def test_training_loop_learns_toy_task():
    task = _Bandit()
    cfg = gam_dqn.GamDQNConfig(hidden=(16,), learning_rate=3e-3, batch_size=32,
                               buffer_size=512, epsilon_steps=300, warmup_steps=48,
                               target_period=20)
    agent = gam_dqn.make_gam_dqn(task.obs_size, task.num_actions, cfg)
    init, epoch = gam.make_train(task, agent, gam.GamTrainConfig(num_envs=4, iterations=60))
    grasps = hm.Grasp(data=jnp.zeros((2,)), hook=jnp.array([0, 1]))
    ts = jax.vmap(init)(jax.random.split(jax.random.PRNGKey(0), 2))   # two seeds, one program
    ts, metrics = jax.jit(jax.vmap(epoch, in_axes=(0, None)), compiler_options=FAST)(ts, grasps)
    assert np.all(np.asarray(ts.env_steps) == 60 * 12)
    assert np.all(np.asarray(ts.agent.updates) == 60 * 12 - 48)        # one per step after warm-up
    assert np.all(np.asarray(ts.buffer.size) == 512)
    assert not np.array_equal(*np.asarray(jax.tree.leaves(ts.agent.params)[0]))  # seeds differ
    labels = jax.vmap(lambda st: jax.vmap(lambda g: task.rollout(
        g, lambda o, k: gam.greedy_policy(agent, st)(o), jax.random.PRNGKey(0))[1].separated)(
            grasps))(ts.agent)
    assert np.all(np.asarray(labels))                    # greedy: the right action in both
    np.testing.assert_allclose(np.asarray(metrics["epsilon"][:, -1]), 0.05, rtol=1e-6)

"""The UOF stacking suite on MJX (CPU): sizes, the subtask sets, m_H(s) on hand-built states,
reset layout, reward consistency at both levels, and the scripted controller solving every
outcome — the subgoal chains are right and grasps and stacks hold in MJX.

Compile budget (≈ 15–25 s per MJX program on 2 cores): three jitted rollouts — task 3's six
outcomes with RBS block sizes (covering tasks 2, RBS 1/2: same class, fewer outcomes), task 4
(fixed-size cubes), and Pyramid with the Rotation yaw action (what Rotation adds to task 1; the
2-block Rotation / task 1 models themselves are only checked for sizes). The scan keeps only
what needs the simulator; goals, m_H(s) and the subgoal hits are recomputed afterwards from the
stored achieved goals (they are pure functions of them)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.gripper import scene, stacking
from mjxa2.uof import framework as uof

RBS = (0.015, 0.035)
#: rollout key -> (task, config overrides, envs)
ROLLED = {"task3_rbs": ("uof_task3", {"random_block_half": RBS}, 24),
          "task4": ("uof_task4", {}, 8), "pyramid_yaw": ("uof_pyramid", {"rotation": True}, 8)}
YAW_STEPS = 4  # the even envs command yaw a[3] = 0.5 (45°) for the first steps
#: every test here compiles an MJX program or reads its results: not in -m "not slow"
pytestmark = pytest.mark.slow


@functools.cache
def rollout(name):
    """N resets and a scripted rollout of ``test_episode_length`` steps, then per step: final
    goal hits, m_H(s) and r_H, the chain's subgoal hits, reward checks, faults, gripper
    quaternion."""
    task, overrides, n = ROLLED[name]
    env = envs_mjx.make(task, **overrides)

    def run(key):
        s0 = jax.vmap(env.reset)(jax.random.split(key, n))

        def body(s, _):
            a = jax.vmap(env.scripted_action)(s)
            if env.action_size == 5:
                twist = (s.info["t"] < YAW_STEPS) & (jnp.arange(n) % 2 == 0)
                a = a.at[:, 3].set(jnp.where(twist, 0.5, 0.0))
            nxt = jax.vmap(env.step)(s, a)
            quat = nxt.pipeline_state.qpos[:, env.gripper_qpos + 3:env.gripper_qpos + 7]
            return nxt, dict(ag=nxt.obs["achieved_goal"], dg=nxt.obs["desired_goal"],
                             reward=nxt.reward, fault=jax.vmap(env.physics_fault)(nxt),
                             quat=quat)

        _, out = jax.lax.scan(body, s0, None, length=env.test_episode_length)
        return s0, out

    @jax.jit
    def derive(s0, out):
        info = s0.info

        def one(ag, dg, reward, half, plate, outcome, high_goal):
            goals = env.subtask_goals_of(ag, half, plate)
            m_h = env.high_goal_of(ag, half, plate)
            chain = goals[env.chains[outcome]]
            ok = (reward == env.compute_reward(ag, dg)) & jnp.all(dg == chain[-1])
            return dict(final=env.goal_achieved(ag, dg), m_h=m_h, ok=ok,
                        r_h=env.compute_high_reward(m_h, high_goal),
                        hit=env.goal_achieved(ag, chain))

        per_env = jax.vmap(one)
        return jax.vmap(per_env, in_axes=(0, 0, 0) + (None,) * 4)(
            out["ag"], out["dg"], out["reward"], info["half"], info["plate"], info["outcome"],
            info["high_goal"])

    s0, out = jax.jit(run)(jax.random.PRNGKey(0))
    out.update(derive(s0, out))
    return env, s0, jax.tree.map(np.asarray, out)


def test_registry_sizes():
    """(obs, goal, action, I subtasks, chain length, outcomes, T, T_test) per task."""
    want = {"uof_task1": (40, 10, 4, 3, 3, 1, 25, 50), "uof_task2": (56, 13, 4, 6, 3, 2, 25, 50),
            "uof_task3": (56, 13, 4, 15, 3, 6, 25, 50),
            "uof_task4": (56, 13, 4, 10, 5, 2, 40, 60),
            "uof_pyramid": (59, 13, 4, 14, 7, 2, 60, 80),
            "uof_rotation": (44, 10, 5, 3, 3, 1, 25, 50),
            "uof_rbs1": (40, 10, 4, 3, 3, 1, 50, 50), "uof_rbs2": (56, 13, 4, 6, 3, 2, 50, 50)}
    for name, sizes in want.items():
        e = envs_mjx.make(name)
        got = (e.obs_size, e.goal_size, e.action_size, e.num_subtasks, e.num_subgoals,
               e.num_outcomes, e.episode_length, e.test_episode_length)
        assert got == sizes, (name, got)
        assert e.distance_threshold == 0.02 and not e.discrete


def test_subtask_sets():
    names = stacking.subtask_table("RBG", ("B>R", "G>R"))[0]
    assert names == ("grasp B", "place B>R", "end B>R", "grasp G", "place G>R", "end G>R")
    names, kind, *_ = stacking.subtask_table("RBG", stacking.ALL_PAIRS)
    assert len(names) == 15 and sorted(np.bincount(kind)) == [3, 6, 6]
    names, _, block, anchor, level, _, chains, places = stacking.subtask_table(
        "RBG", ("B>G>R", "G>B>R"))
    assert [names[i] for i in chains[0]] == ["grasp G", "place G>R", "grasp B | G>R",
                                             "place B>G>R", "end B>G>R"]
    assert block[places].tolist() == [[2, 1], [1, 2]]
    end = chains[0][-1]
    assert level[end].tolist() == [0, 2, 1] and anchor[end].tolist() == [-1, 0, 0]
    names, *_, chains, places = stacking.subtask_table("RBG", ("BG>R", "R>BG"), pyramid=True)
    assert len(names) == 14 and chains.shape == (2, 7) and places.shape == (2, 3)


def test_high_goal_on_hand_built_states():
    """Task 2 (thesis 5.3.2): the ideal state of each subtask gives the listed g_H; a resting
    start gives nothing; the desired high-level goal of place B>R keeps grasp B."""
    env = envs_mjx.make("uof_task2")
    h, half, plate = 0.025, jnp.full((3, 3), 0.025), jnp.zeros(3)
    r, b, g = (np.array([-0.45, 0.1, 0.185]), np.array([-0.6, -0.1, 0.185]),
               np.array([-0.6, 0.1, 0.185]))
    on_r = r + [0, 0, 2 * h]
    end = np.array(stacking.END)

    def ag(tip, w, rb, bb, gb):
        return jnp.asarray(np.concatenate([tip, [w], rb, bb, gb]), jnp.float32)

    cases = [(ag(b, 2 * h, r, b, g), "100000"), (ag(on_r, 2 * h, r, on_r, g), "110000"),
             (ag(end, 0.0, r, on_r, g), "001000"), (ag(g, 2 * h, r, b, g), "000100"),
             (ag(on_r, 2 * h, r, b, on_r), "000110"), (ag(end, 0.0, r, b, on_r), "000001"),
             (ag(stacking.START, 0.1, r, b, g), "000000"),
             (ag(on_r + [0, 0, 0.015], 2 * h, r, on_r, g), "110000"),   # within 0.02
             (ag(on_r + [0, 0, 0.03], 2 * h, r, on_r + [0, 0, 0.03], g), "100000")]  # held above
    for x, want in cases:
        got = "".join(str(int(v)) for v in np.asarray(env.high_goal_of(x, half, plate)))
        assert got == want, (got, want)
    goals = env.subtask_goals_of(cases[0][0], half, plate)
    for i, (_, want) in enumerate(cases[:6]):
        got = "".join(str(int(v)) for v in np.asarray(env.high_goal_of(goals[i], half, plate)))
        assert got == want, (i, got, want)
    m_h = env.high_goal_of(cases[1][0], half, plate)
    assert env.compute_high_reward(m_h, jnp.array([1.0, 1, 0, 0, 0, 0])) == 0.0
    assert env.compute_high_reward(m_h, jnp.array([0.0, 1, 0, 0, 0, 0])) == -1.0


def test_pyramid_goals():
    """Pyramid targets sit on the plate's slots; the desired high-level goals are one-hot, plus
    the grasp bit each place keeps (thesis 5.3.2), plus "grasp G" when grasping G with R placed
    and "grasp R" when grasping R with G, B placed (two of the authors' hand-set bits)."""
    env = envs_mjx.make("uof_pyramid")
    half = jnp.asarray(env.block_half(), jnp.float32)
    plate = jnp.array([-0.5, 0.05, scene.TABLE_Z + 0.01])
    ag = jnp.concatenate([jnp.array(stacking.START), jnp.array([0.1]),
                          jnp.array([-0.6, -0.1, 0.185, -0.4, -0.1, 0.185, -0.6, 0.1, 0.185])])
    goals = env.subtask_goals_of(ag, half, plate)
    end_bgr = np.asarray(goals[6, 4:]).reshape(3, 3)
    np.testing.assert_allclose(end_bgr, np.asarray(plate) + np.array(
        [[0, 0, 0.035], [-0.035, 0, 0.085], [0.03, 0, 0.085]]), atol=1e-6)
    np.testing.assert_allclose(goals[:6, 3], 0.05)
    want = np.eye(14)
    for row, bits in {1: (0,), 3: (2, 7), 5: (4,), 8: (7,), 10: (9,), 12: (11, 0),  # grasp kept
                      2: (7,), 11: (0,)}.items():                              # authors' bits
        want[row, list(bits)] = 1
    got = np.stack([np.asarray(env.high_goal_of(goals[i], half, plate)) for i in range(14)])
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name", list(ROLLED))
def test_reset_layout(name):
    env, s0, out = rollout(name)
    n, m = ROLLED[name][2], env.m
    assert s0.obs["observation"].shape == (n, env.obs_size)
    for k in ("achieved_goal", "desired_goal"):
        assert s0.obs[k].shape == (n, env.goal_size) and s0.obs[k].dtype == jnp.float32
    assert s0.info["high_goal"].shape == (n, env.num_subtasks)
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in s0.obs.values())
    half = np.asarray(s0.info["half"])                              # (N, M, 3)
    blocks = np.asarray(s0.obs["achieved_goal"][:, 4:]).reshape(n, m, 3)
    np.testing.assert_allclose(blocks[..., 2], scene.TABLE_Z + half[..., 2], atol=2e-3)
    xy = blocks[..., :2] - np.array(stacking.START[:2])
    assert np.all(np.abs(xy) <= 0.15 + 1e-6) and np.all(np.linalg.norm(xy, axis=-1) >= 0.1)
    gaps = np.linalg.norm(blocks[:, :, None, :2] - blocks[:, None, :, :2], axis=-1)
    assert np.all(gaps[:, ~np.eye(m, dtype=bool)] >= 0.1)
    sg = jax.vmap(env.subgoals)(s0)
    assert sg.shape == (n, env.num_subgoals, env.goal_size)
    np.testing.assert_allclose(sg[:, -1], s0.obs["desired_goal"])
    end_pose = np.tile(stacking.END + (0.0,), (n, 1))
    np.testing.assert_allclose(s0.obs["desired_goal"][:, :4], end_pose, atol=1e-6)
    assert bool(jnp.all(s0.reward == -1.0))
    # the desired high-level goal: the end subtask of the outcome, and only it
    end = np.asarray(env.chains)[np.asarray(s0.info["outcome"]), -1]
    np.testing.assert_array_equal(np.asarray(s0.info["high_goal"]),
                                  np.eye(env.num_subtasks)[end])
    assert len(set(np.asarray(s0.info["outcome"]).tolist())) == env.num_outcomes
    task = uof.option_task(env)                  # K given statically is the chain's length
    assert jax.vmap(task.chain)(s0).shape == (n, task.chain_length)


@pytest.mark.parametrize("name", list(ROLLED))
def test_rewards_match_compute_reward(name):
    """Low level: the step reward is compute_reward(ag, dg), dg the re-tracked end subgoal.
    High level: 0 exactly when m_H(s) equals the episode's desired high-level goal."""
    _, s0, out = rollout(name)
    assert out["ok"].all()
    equal = (out["m_h"] == np.asarray(s0.info["high_goal"])[None]).all(-1)
    np.testing.assert_array_equal(out["r_h"], equal.astype(np.float32) - 1.0)
    assert set(np.unique(out["m_h"]).tolist()) <= {0.0, 1.0}


@pytest.mark.parametrize("name", list(ROLLED))
def test_scripted_controller_solves_every_outcome(name):
    env, s0, out = rollout(name)
    outcome = np.asarray(s0.info["outcome"])
    solved = out["final"].any(axis=0)
    high = (out["r_h"] == 0.0).any(axis=0)
    assert not out["fault"].any()
    for o in range(env.num_outcomes):
        sel = outcome == o
        assert sel.sum() >= 2 and solved[sel].sum() >= sel.sum() - 1, (o, solved[sel])
    assert np.array_equal(high, solved)
    # the chain's subgoals are reached in order in the solved episodes
    hit = out["hit"]                                               # (T, N, L)
    first = np.where(hit.any(axis=0), hit.argmax(axis=0), 10**6)
    assert np.all(np.diff(first[solved], axis=1) > 0), first


def test_rbs_block_sizes():
    """RBS: a half-size per episode in [0.015, 0.035] (the blocks rest at that height:
    test_reset_layout), grasped at width 2h and stacked 2h apart (the goals of the solved
    episodes); RBS 1/2 are tasks 1/2 with these sizes."""
    env, s0, out = rollout("task3_rbs")
    half = np.asarray(s0.info["half"])
    assert np.all(half == half[:, :1, :1])                          # one size per episode
    assert np.all((half >= RBS[0]) & (half <= RBS[1])) and half.std() > 0.003
    assert out["final"].any(axis=0).sum() >= ROLLED["task3_rbs"][2] - 2
    for rbs, base in (("uof_rbs1", "uof_task1"), ("uof_rbs2", "uof_task2")):
        a, b = envs_mjx.make(rbs), envs_mjx.make(base)
        assert a.subtask_names == b.subtask_names and a.config.random_block_half == RBS
        assert a.episode_length == a.test_episode_length == b.test_episode_length


def test_rotation_yaw_action():
    """a[3] sets the gripper's yaw (a[3] · π/2), and the scripted episodes still solve."""
    env, s0, out = rollout("pyramid_yaw")
    assert env.action_size == 5 and env.obs_size == 59 + 4
    q = out["quat"][YAW_STEPS - 1]                                  # (N, 4)
    yaw = 2 * np.arctan2(q[:, 3], q[:, 0])
    np.testing.assert_allclose(yaw[0::2], np.pi / 4, atol=0.05)
    np.testing.assert_allclose(yaw[1::2], 0.0, atol=0.02)
    q_end = out["quat"][-1]
    np.testing.assert_allclose(2 * np.arctan2(q_end[:, 3], q_end[:, 0]), 0.0, atol=0.05)

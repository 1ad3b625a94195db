"""UOF building blocks: option-segment rows and segment HER (thesis 5.3)."""

import jax
import jax.numpy as jnp
import numpy as np

from mjxa2.core import checkpoint, replay
from mjxa2.uof import framework as uof


def test_segment_rows_of_a_hand_made_episode():
    new = jnp.array([1, 0, 0, 1, 0, 1, 1, 0, 0, 1], bool)   # step 9 is past the length
    goal = jnp.arange(10, dtype=jnp.float32)[:, None] * 10
    start, end, g, n = uof.segment_rows(new, goal, jnp.int32(9), max_rows=6)
    assert int(n) == 4
    np.testing.assert_array_equal(start[:4], [0, 3, 5, 6])
    np.testing.assert_array_equal(end[:4], [3, 5, 6, 9])
    np.testing.assert_array_equal(g[:4, 0], [0, 30, 50, 60])
    # more segments than rows: the first max_rows are kept, the last one ends at the next start
    start, end, g, n = uof.segment_rows(new, goal, jnp.int32(9), max_rows=2)
    assert int(n) == 2 and end.tolist() == [3, 5]
    # a segment not kept (its option's goal already held) gets no row, the others keep their
    # bounds; step 0's segment is kept whatever ``keep`` says
    keep = jnp.ones(10, bool).at[0].set(False).at[5].set(False)
    start, end, g, n = uof.segment_rows(new, goal, jnp.int32(9), max_rows=6, keep=keep)
    assert int(n) == 3 and start[:3].tolist() == [0, 3, 6] and end[:3].tolist() == [3, 5, 9]
    np.testing.assert_array_equal(g[:3, 0], [0, 30, 60])


def test_segment_her_never_relabels_across_an_option_boundary():
    T, E = 12, 8
    key = jax.random.PRNGKey(0)
    new = jax.random.uniform(key, (E, T)) < 0.3
    length = jnp.full(E, T, jnp.int32)
    # achieved goal at state t is t itself; the desired goal of a segment is −1 − its start
    ag = jnp.broadcast_to(jnp.arange(T + 1, dtype=jnp.float32)[None, :, None], (E, T + 1, 1))
    seg_goal = jnp.broadcast_to(-1.0 - jnp.arange(T, dtype=jnp.float32)[None, :, None], (E, T, 1))
    rows = jax.vmap(lambda n_, g_, l_: uof.segment_rows(n_, g_, l_, T))(new, seg_goal, length)
    seg_goal = -1.0 - rows[0][..., None].astype(jnp.float32)
    ep = replay.Episodes(obs=ag, achieved_goal=ag, action=jnp.zeros((E, T), jnp.int32),
                         length=length, terminal=jnp.zeros(E, bool), row_start=rows[0],
                         row_end=rows[1], row_goal=seg_goal, n_rows=rows[3])
    buf = replay.insert(replay.init(E * T, T, 1, 1, T), ep)
    b = replay.sample(buf, jax.random.PRNGKey(1), 4096, lambda a, g: -jnp.any(a != g, -1).astype(jnp.float32))
    t, g = np.asarray(b.obs[:, 0]).astype(int), np.asarray(b.goal[:, 0])
    # which episode each sample came from is not returned; check against every episode that
    # contains a segment consistent with (t, g) — a cross-boundary goal fits none of them
    starts, ends, nrows = map(np.asarray, (rows[0], rows[1], rows[3]))
    relabelled = g >= 0
    assert 0.6 < relabelled.mean() < 0.9                 # k = 4 → 0.8 relabelled
    for ti, gi in zip(t, g):
        ok = False
        for e in range(E):
            k = np.searchsorted(starts[e, :nrows[e]], ti, side="right") - 1
            s, en = starts[e, k], ends[e, k]
            ok |= (gi == -1.0 - s) if gi < 0 else (ti + 1 <= gi <= en)
        assert ok, (ti, gi)


def test_memory_table_counts_the_real_bytes():
    from mjxa2.core import memory
    params = {"w": jnp.zeros((256, 256)), "b": jnp.zeros(256)}
    buf = replay.init(1000, 10, 5, 2, 3)
    assert memory.tree_bytes(params) == (256 * 256 + 256) * 4
    expect = memory.tree_bytes(buf)
    assert expect == sum(x.nbytes for x in jax.tree.leaves(buf)) > 100 * 11 * 5 * 4
    text = memory.table({"low": {"params": params, "replay": buf}, "high": {"params": params}})
    assert text.splitlines()[-1].split()[1] == f"{2 * memory.tree_bytes(params) / 2**20:.2f}"


# ---- the parallel loop on a pure-JAX toy option task ---------------------------------------
import dataclasses  # noqa: E402

import pytest  # noqa: E402

from envs_mjx.core import GoalEnv, State  # noqa: E402
from mjxa2.agents import ddpg, giol  # noqa: E402


@dataclasses.dataclass(frozen=True)
class _PointConfig:
    episode_length: int = 12


class PointChain(GoalEnv):
    """A point in the unit square; subtasks: reach landmark A, reach landmark B (the chain
    A → B); the desired high-level goal is "at B" (one-hot of the last subtask)."""
    obs_size, goal_size, num_subgoals, num_actions, distance_threshold = 6, 2, 2, 0, 0.08
    action_size, backend = 2, "jax"

    def __init__(self, config=_PointConfig()):
        super().__init__(config)
        self.episode_length = config.episode_length

    def _obs(self, p, marks):
        return {"observation": jnp.concatenate([p, marks.ravel()]), "achieved_goal": p,
                "desired_goal": marks[1]}

    def reset(self, rng):
        k1, k2 = jax.random.split(rng)
        marks = jax.random.uniform(k2, (2, 2), minval=0.2, maxval=0.8)
        p = jax.random.uniform(k1, (2,), minval=0.3, maxval=0.7)
        obs = self._obs(p, marks)
        return State(pipeline_state=None, obs=obs, reward=jnp.float32(0), done=jnp.float32(0),
                     info={"marks": marks})

    def step(self, state, action):
        p = jnp.clip(state.obs["achieved_goal"] + 0.12 * jnp.clip(action, -1, 1), 0, 1)
        obs = self._obs(p, state.info["marks"])
        return state.replace(obs=obs, reward=self.compute_reward(p, obs["desired_goal"]))

    def subgoals(self, state):
        return state.info["marks"]


def _setup(cfg):
    env = PointChain()
    task = uof.chain_task(env)
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(hidden=(32, 32)))
    high = giol.make_giol(env.obs_size, task.num_options, task.num_options,
                          giol.GIOLConfig(hidden=(32, 32), epsilon_episodes=400.0))
    return env, task, low, high


def test_rollout_switches_option_when_its_goal_is_achieved_and_demos_follow_the_chain():
    env, task, low, high = _setup(None)
    ro = jax.jit(uof.make_rollout(task, low, high, 12), static_argnums=())
    ls, hs = low.init(jax.random.PRNGKey(0)), high.init(jax.random.PRNGKey(1))
    demo = jnp.array([True, True, False, False] * 4)
    out = ro(ls, hs, jax.random.PRNGKey(2), demo, low.exploration(jnp.zeros(2), 0, True), 1.0)
    new, ach, opt = map(np.asarray, (out["new"], out["achieved"], out["option"]))
    assert new[:, 0].all()
    np.testing.assert_array_equal(new[:, 1:], ach[:, :-1])   # a new option right after success
    # demonstrated episodes start with subtask 0 (A) and move to 1 (B) once A is reached
    d = np.asarray(demo)
    assert (opt[d, 0] == 0).all()
    for e in np.where(d)[0]:
        if ach[e].any():
            t = int(np.argmax(ach[e]))
            if t + 1 < 12:
                assert opt[e, t + 1] == 1
    assert out["high_goal"].shape == (16, 2) and np.asarray(out["high_goal"])[:, 1].all()


def test_sampled_high_level_goals_cut_the_demonstrated_chain():
    """Algorithm 2's "sample a high-level goal": each episode asks for the g_H+ of a uniformly
    drawn subtask of its chain, and its demonstration stops at that subtask (a goal of "at A"
    never demonstrates B); without sampling every episode asks for the end subtask."""
    env, task, low, high = _setup(None)
    task = task._replace(subtask_high_goal=lambda s, i: jax.nn.one_hot(i, task.num_options))
    ls, hs = low.init(jax.random.PRNGKey(0)), high.init(jax.random.PRNGKey(1))
    demo = jnp.ones(64, bool)
    ro = jax.jit(uof.make_rollout(task, low, high, 12))
    out = ro(ls, hs, jax.random.PRNGKey(2), demo, low.exploration(jnp.zeros(2), 0, True), 1.0,
             jnp.bool_(True))
    g, opt = np.asarray(out["high_goal"]), np.asarray(out["option"])
    asks_a = g[:, 0] == 1
    assert set(map(tuple, g)) == {(1.0, 0.0), (0.0, 1.0)} and 10 < asks_a.sum() < 54
    assert (opt[asks_a] == 0).all()                      # "at A": only A is ever demonstrated
    assert (opt[~asks_a] == 1).any()                     # "at B": the chain goes on to B
    # an option chosen where its goal already holds (A re-chosen once A is reached) gets
    # no replay row (Algorithm 2 runs no low-level step for it); step 0's segment always does
    new, pre = np.asarray(out["new"]), np.asarray(out["pre_achieved"])
    assert (new & pre)[asks_a].any()
    kept = new & ~pre
    kept[:, 0] = True
    lb = replay.init(64 * 12, 12, env.obs_size, env.goal_size, 12, (env.action_size,), jnp.float32)
    lb = uof.store_low(low, ls, lb, out)[1]
    assert int(lb.cum_rows[-1]) == kept.sum() < (new | (np.arange(12) == 0)).sum()
    # ``trivial_rows`` (the other rule) gives every segment a row
    lb = replay.init(64 * 12, 12, env.obs_size, env.goal_size, 12, (env.action_size,), jnp.float32)
    lb = uof.store_low(low, ls, lb, out, jnp.bool_(True))[1]
    assert int(lb.cum_rows[-1]) == (new | (np.arange(12) == 0)).sum()
    # the rule off (traced, as a member's parameter: the same program): every episode asks for B
    g = np.asarray(ro(ls, hs, jax.random.PRNGKey(2), demo, low.exploration(jnp.zeros(2), 0, True),
                      1.0, jnp.bool_(False))["high_goal"])
    assert (g == [0.0, 1.0]).all()


def test_every_goal_test_asks_each_subtask_goal_in_turn():
    """The authors' high-level test (``test_optor``): each subtask's g_H+ as the desired goal,
    success if it holds at any step. A scripted low level walks to its goal; a high level
    that always picks A succeeds on "at A" only, one that always picks B on "at B" only."""
    env, task, _, _ = _setup(None)
    task = task._replace(subtask_high_goal=lambda s, i: jax.nn.one_hot(i, task.num_options))
    walk = lambda ls, obs, g, k, ex: jnp.clip((g - obs[:, :2]) / 0.12, -1, 1)
    walker = type("Walk", (), {"act": staticmethod(walk)})
    cfg = uof.UOFConfig(test_episodes=8, test_steps=20)
    for always, want in ((0, [1.0, 0.0]), (1, [0.0, 1.0])):
        high = type("Fixed", (), {"act": staticmethod(
            lambda hs, obs, g, k, eps, o=always: jnp.full(obs.shape[0], o, jnp.int32))})
        m = jax.jit(uof.make_evaluate(task, walker, high, cfg))(None, None, jax.random.PRNGKey(0))
        np.testing.assert_allclose(m["success_by_goal"], want)
        assert float(m["success_all_goals"]) == 0.5 and float(m["success"]) == want[1]
    assert float(m["low_success"]) > 0.5         # the demonstrated chain A → B
    # the authors' low-level test: the demonstrated chain towards each goal
    assert (np.asarray(m["low_success_by_goal"]) > 0.5).all()
    np.testing.assert_allclose(m["low_success_all_goals"], np.mean(m["low_success_by_goal"]))
    # a task without per-subtask goals has only the end-goal test
    plain = uof.make_evaluate(_setup(None)[1], walker, high, cfg)(None, None,
                                                                   jax.random.PRNGKey(0))
    assert "success_all_goals" not in plain and float(plain["success"]) == 1.0


def test_a_test_episode_that_faults_after_its_goal_fails():
    """A walker whose action turns NaN once it stands on landmark B: a high level that always
    picks B achieves "at B", then the state faults; those test episodes count as failures."""
    env, task, _, _ = _setup(None)
    task = task._replace(subtask_high_goal=lambda s, i: jax.nn.one_hot(i, task.num_options))

    def walk(ls, obs, g, k, ex):
        on_b = jnp.linalg.norm(obs[:, :2] - obs[:, 4:6], axis=-1) < env.distance_threshold
        return jnp.where(on_b[:, None], jnp.nan, jnp.clip((g - obs[:, :2]) / 0.12, -1, 1))
    walker = type("Walk", (), {"act": staticmethod(walk)})
    high = type("Fixed", (), {"act": staticmethod(
        lambda hs, obs, g, k, eps: jnp.full(obs.shape[0], 1, jnp.int32))})
    m = uof.make_evaluate(task, walker, high, uof.UOFConfig(test_episodes=8, test_steps=20))(
        None, None, jax.random.PRNGKey(0))
    assert float(m["success"]) == 0.0 and float(m["success_by_goal"][1]) == 0.0
    assert float(m["low_success"]) == 0.0 and float(m["low_success_by_goal"][1]) == 0.0


@pytest.mark.slow
def test_parallel_training_learns_both_levels_on_the_toy_task(tmp_path):
    env, task, low, high = _setup(None)
    cfg = uof.UOFConfig(cycles=10, episodes=8, low_updates=20, high_updates=20,
                        batch_size=64, buffer_capacity=4000, test_episodes=16, test_steps=12)
    init, epoch = uof.vmapped(task, low, high, cfg)
    hp = jax.tree.map(lambda *x: jnp.stack(x), uof.params(eta=0.5), uof.params(eta=0.5))
    st = init(jax.random.split(jax.random.PRNGKey(0), 2), hp)
    first = None
    for i in range(6):
        st, m = epoch(st)
        first = first if first is not None else float(jnp.mean(m["success"]))
    assert np.isfinite(np.asarray(m["low_loss"])).all() and np.isfinite(np.asarray(m["high_loss"])).all()
    assert float(jnp.mean(m["low_success"])) > 0.5, m["low_success"]
    assert float(jnp.mean(m["success"])) > max(0.5, first + 0.3), (first, m["success"])
    assert 1.0 <= float(jnp.mean(m["actions_per_subtask"])) <= 12.0
    choice = np.asarray(m["first_choice"])                # (members, I) shares of the tests
    assert choice.shape == (2, 2) and (choice >= 0).all()
    np.testing.assert_allclose(choice.sum(1), 1.0, atol=1e-6)
    assert int(st.episodes[0]) == 6 * 10 * 8
    assert_restores_as_the_same_program(st, tmp_path)


def assert_restores_as_the_same_program(st, tmp_path):
    """A checkpoint loads with its template's avals (weak types included): the resumed epoch
    is the compiled one, not a new program."""
    checkpoint.save_checkpoint(tmp_path, st)
    restored = checkpoint.load_checkpoint(tmp_path, st)
    assert [jax.typeof(x) for x in jax.tree.leaves(restored)] == [
        jax.typeof(x) for x in jax.tree.leaves(st)]


def test_separate_mode_parameters():
    p0, p1 = uof.params(mode="separate", phase=0), uof.params(mode="separate", phase=1)
    assert (float(p0.eta), float(p0.train_low), float(p0.train_high)) == (1.0, 1.0, 0.0)
    assert (float(p1.train_low), float(p1.train_high)) == (0.0, 1.0)
    with pytest.raises(ValueError, match="valid: parallel, separate"):
        uof.params(mode="joint")


def test_eval_memory_of_a_uof_run_counts_its_buffers(tmp_path, capsys):
    import sys as _sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    _sys.path.insert(0, str(root))
    import eval as eval_cli
    from mjxa2.cli import uof as cli_uof
    from mjxa2.core import runfiles
    args = cli_uof.build_parser().parse_args(["--task", "1", "--seeds", "2", "--buffer", "5000"])
    runfiles.save_config(tmp_path, cli_uof.validate(args))
    assert eval_cli.main([str(tmp_path), "--memory"]) == 0
    out = capsys.readouterr().out.splitlines()
    low = next(line for line in out if line.startswith("low level"))
    # low replay: 5000 // 25 slots of obs (26 × 40), achieved goals (26 × 10), actions (25 × 4)
    # and rows/lengths — at least the float arrays
    floats = 200 * (26 * 40 + 26 * 10 + 25 * 4) * 4
    assert float(low.split()[-1]) * 2**20 >= floats * 0.99
    high = next(line for line in out if line.startswith("high level"))
    assert abs(float(high.split()[-1]) * 2**20 - 5000 * (2 * 40 + 3 + 4) * 4) < 0.01 * 2**20


class PointTwoOutcomes(PointChain):
    """PointChain with two outcomes drawn per episode: end at B (chain A → B) or end at A
    (chain B → A); the desired high-level goal is "at B" = (0, 1) or "at A" = (1, 0)."""

    def reset(self, rng):
        k1, k2 = jax.random.split(rng)
        st = super().reset(k1)
        o = jax.random.randint(k2, (), 0, 2)
        st.info["outcome"] = o
        return st


def _two_outcome_task(env):
    chains = jnp.array([[0, 1], [1, 0]], jnp.int32)
    return uof.OptionTask(env, 2, env.subgoals, lambda s: chains[s.info["outcome"]],
                          lambda s: jax.nn.one_hot(1 - s.info["outcome"], 2), 2,
                          lambda s: s.info["outcome"])


@pytest.mark.slow
def test_separated_high_level_policies_keep_one_buffer_per_outcome_and_learn():
    env = PointTwoOutcomes()
    task = _two_outcome_task(env)
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(hidden=(32, 32)))
    high = giol.make_giol(env.obs_size, 0, 2, giol.GIOLConfig(hidden=(32, 32),
                                                              epsilon_episodes=400.0))
    cfg = uof.UOFConfig(cycles=10, episodes=8, low_updates=20, high_updates=20, batch_size=64,
                        buffer_capacity=6000, test_episodes=16, test_steps=12, separated=True)
    init, epoch = uof.vmapped(task, low, high, cfg)
    st = init(jax.random.split(jax.random.PRNGKey(0), 1),
              jax.tree.map(lambda x: x[None], uof.params(eta=0.5)))
    assert st.high_buffer.data.obs.shape == (1, 2, 6000, env.obs_size)   # member, outcome
    assert st.high_buffer.data.goal.shape[-1] == 0                      # no goal input
    for _ in range(6):
        st, m = epoch(st)
    n = np.asarray(st.high_buffer.n[0])
    assert n.sum() == 6 * 10 * 8 * 12 and (n > 0.3 * n.sum()).all()      # every step, once
    assert float(m["success"][0]) > 0.5, m["success"]


def test_place_probe_tells_placed_dropped_and_never_lifted_episodes():
    """experiments/probes/uof_place_rollouts.py's classifier on three hand-made episodes (block 1 moved by
    option 1 = place): placed after a lift, lifted then fallen out below the fingers back onto
    the table, never lifted from a grasp 1 cm high."""
    import sys
    from pathlib import Path
    from types import SimpleNamespace
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "probes"))
    from uof_place_rollouts import classify

    E, T, rest, up = 3, 5, 0.16 + 0.025, 0.22
    ag = np.zeros((E, T + 1, 10))
    ag[..., 3] = 0.05
    block_z = np.array([[rest, rest, up, up, up, up],        # placed at step 3
                        [rest, rest, up, rest, rest, rest],  # lifted, then dropped
                        [rest] * 6])                         # never lifted
    tip_z = block_z.copy()
    tip_z[1, 3:] = 0.25                                       # the fingers stay up, empty
    tip_z[2] += 0.01                                          # a high grasp
    ag[..., 2], ag[..., 9] = tip_z, block_z                  # tip z, block 1 z
    ag[1, 3:, 3] = 0.07                                       # the fingers open as it falls
    ag[0, :, 0] = 0.01                                        # placed, held 1 cm off centre in x
    out = {"option": np.array([[0, 1, 1, 1, 2], [0, 1, 1, 1, 1], [0, 1, 1, 1, 1]]),
           "achieved": np.array([[1, 0, 0, 1, 0], [1, 0, 0, 0, 0], [1, 0, 0, 0, 0]], bool),
           "ag_all": ag, "goal": np.zeros((E, T, 10)),
           "action": np.zeros((E, T, 4)) - np.array([0, 0, 0, 1.0])}
    out["action"][1, 2, 0] = 0.8                              # moving sideways as it falls
    obs = np.zeros((E, T + 1, 8 + 16 * 2))
    obs[..., 8 + 16 + 6] = 1.0                                # block 1 upright (w = 1) ...
    c, s30 = np.cos(np.radians(15)), np.sin(np.radians(15))
    obs[1, 2, 8 + 16 + 6:8 + 16 + 8] = c, s30                 # ... tilted 30° about x before the fall
    out["obs_all"] = obs
    env = SimpleNamespace(block_half=lambda: np.full((2, 3), 0.025))
    r = classify(out, env, place=1, block=1)
    assert (r["grasped"], r["placed"], r["dropped"], r["never_lifted"]) == (3, 1, 1, 1)
    assert r["dropped_fell_below"] == 1 and r["dropped_fingers_opening"] == 0
    assert r["carried"] == 0 and r["median_steps_to_place"] == 2
    assert r["grasp_tip_above_centre"] == {"dropped": 0.0, "kept": 0.005}
    assert r["grip_dropped"] == {"before_loss": -1.0, "at_loss": -1.0}
    assert r["block_tilt_deg"] == {"at_grasp_dropped": 0.0, "at_grasp_kept": 0.0,
                                   "before_loss": 30.0, "carrying_kept": 0.0}
    from uof_place_rollouts import tilt_deg
    turned = [np.cos(np.radians(45)), 0, 0, np.sin(np.radians(45))]    # 90° about z: still flat
    assert abs(tilt_deg(turned)) < 1e-6
    assert r["xy_action"] == {"when_lost": 0.8, "carrying": 0.0}
    assert r["grasp_tip_off_centre_xy"] == {"dropped": [0.0, 0.0], "kept": [0.005, 0.0]}
    assert r["finger_slack"] == {"at_grasp_dropped": 0.0, "at_grasp_kept": 0.0,
                                 "before_loss": 0.0, "at_loss": 0.02}


def test_place_probe_physics_settings_round_trip_and_reject_bad_ones():
    """experiments/probes/uof_place_physics.py's setting strings ↔ a run config's ``physics``."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "probes"))
    from uof_place_physics import main, physics, setting_of

    assert physics("default") is None and setting_of(None) == "default"
    assert physics("6:2/4+kp1000") == {"substeps": 6, "solver": [2, 4], "finger_kp": 1000.0}
    for s in ("6:2/4", "kp1000", "6:2/4+kp1000"):
        assert setting_of(physics(s)) == s
    assert setting_of({"substeps": 6, "solver": None}) == "6:4/8"   # the default solver
    for bad in ("x", "6:2", "kp0", "kp-3", "6:2/4+kpq"):
        with pytest.raises(ValueError):
            physics(bad)
    with pytest.raises(SystemExit) as e:                      # before anything compiles
        main(["--settings", "default,6:2"])
    assert e.value.code == 2


# ---- the authors' value rules (UOF-paper-code, agent/universal_option_framework.py) -------
def _two_segment_buffer(E=4, T=8, achieved_goal_at_end=False):
    """E episodes of T steps, option segments [0, 3) and [3, 8); the achieved goal at state t
    is t. A segment's goal is its end (reached at its last step) or −1 − its start (never)."""
    ag = jnp.broadcast_to(jnp.arange(T + 1, dtype=jnp.float32)[None, :, None], (E, T + 1, 1))
    start = jnp.broadcast_to(jnp.array([0, 3] + [T] * (T - 2), jnp.int32), (E, T))
    end = jnp.broadcast_to(jnp.array([3, T] + [T] * (T - 2), jnp.int32), (E, T))
    goal = (end if achieved_goal_at_end else -1 - start).astype(jnp.float32)[..., None]
    ep = replay.Episodes(obs=ag, achieved_goal=ag, action=jnp.zeros((E, T), jnp.int32),
                         length=jnp.full(E, T, jnp.int32), terminal=jnp.zeros(E, bool),
                         row_start=start, row_end=end, row_goal=goal,
                         n_rows=jnp.full(E, 2, jnp.int32))
    return replay.insert(replay.init(E * T, T, 1, 1, T), ep)


_reward = lambda a, g: -jnp.any(a != g, -1).astype(jnp.float32)


def test_truncated_low_level_her_ends_the_relabelled_copy_at_its_goal():
    """The authors' low-level HER (``LowLevelHindsightReplayBuffer.modify_experiences``): a
    copy of the segment cut at step j, conditioned on the goal achieved there; step j is
    rewarded 0 and final, earlier steps keep their reward (−1) and bootstrap. (t, j) is uniform
    over the pairs t ≤ j of the segment. HER ``future`` (the rule before) bootstraps every
    relabelled step, so its cut steps have discount 1."""
    buf = _two_segment_buffer()
    cfg = uof.UOFConfig(batch_size=16384)
    b = jax.jit(lambda k: uof.sample_low(buf, k, cfg, _reward))(jax.random.PRNGKey(3))
    t, g, r, d = (np.asarray(x).ravel() for x in (b.obs, b.goal, b.reward, b.discount))
    t, g = t.astype(int), g.astype(int)
    end = np.where(t < 3, 3, 8)
    rel = g >= 0
    assert 0.77 < rel.mean() < 0.83                               # k = 4
    assert ((t[rel] + 1 <= g[rel]) & (g[rel] <= end[rel])).all()  # within the segment, j ≥ t
    cut = rel & (g == t + 1)
    assert (r[cut] == 0).all() and (d[cut] == 0).all()
    assert (r[~cut] == -1).all() and (d[~cut] == 1).all()
    long = rel & (t >= 3)                                         # L = 5: 15 pairs, 5 cut
    assert abs(cut[long].mean() - 1 / 3) < 0.03
    pairs = np.bincount((t[long] - 3) * 5 + g[long] - 4, minlength=25)
    assert (pairs.reshape(5, 5)[np.tril_indices(5, -1)] == 0).all()
    assert abs(pairs[pairs > 0].std() / pairs[pairs > 0].mean()) < 0.1   # uniform over pairs
    old = uof.sample_low(buf, jax.random.PRNGKey(3), dataclasses.replace(
        cfg, low_her="future", low_goal_terminal=False), _reward)
    assert (np.asarray(old.discount) == 1).all() and (np.asarray(old.reward) == 0).any()
    with pytest.raises(ValueError, match="valid: truncated, future"):
        uof.sample_low(buf, jax.random.PRNGKey(3), dataclasses.replace(cfg, low_her="x"),
                       _reward)


@pytest.mark.parametrize("her", ["truncated", "future"])
def test_reaching_the_low_level_goal_ends_the_target(her):
    """The authors store ``1 − sub_goal_done`` as the low-level bootstrap mask: the step that
    reaches the segment's goal does not bootstrap; ``low_goal_terminal=False`` (the rule
    before) bootstraps the original transition."""
    buf = _two_segment_buffer(achieved_goal_at_end=True)
    cfg = uof.UOFConfig(batch_size=4096, low_her=her)
    for terminal in (True, False):   # the default first
        b = uof.sample_low(buf, jax.random.PRNGKey(4), cfg if terminal else
                           dataclasses.replace(cfg, low_goal_terminal=False), _reward)
        t, g, r, d = (np.asarray(x).ravel() for x in (b.obs, b.goal, b.reward, b.discount))
        reached = (r == 0) & (g == np.where(t < 3, 3, 8)) & (g == t + 1)
        assert reached.sum() > 100
        if terminal:
            assert (d[reached] == 0).all()
        elif her == "future":
            assert (d[reached] == 1).all()
        else:   # the originals bootstrap; a relabelled copy cut there is final all the same
            assert 0.1 < (d[reached] == 1).mean() < 0.9
        assert (d[r != 0] == 1).all()


@pytest.mark.slow
def test_the_time_limit_ends_the_high_level_target():
    """The authors store ``1 − time_done`` as the high-level bootstrap mask: each training
    episode's last step does not bootstrap; ``high_time_limit_terminal=False`` (the rule
    before) stores discount 1 everywhere."""
    env, task, low, high = _setup(None)
    T, E = env.episode_length, 4
    cfg = uof.UOFConfig(cycles=1, episodes=E, low_updates=1, high_updates=1, batch_size=8,
                        buffer_capacity=200, test_episodes=2, test_steps=4)
    for terminal in (True, False):   # the default first
        cfg = cfg if terminal else dataclasses.replace(cfg, high_time_limit_terminal=False)
        init, epoch = uof.make_train(task, low, high, cfg)
        st, _ = jax.jit(epoch)(init(jax.random.PRNGKey(0), uof.params(eta=0.5)))
        d = np.asarray(st.high_buffer.data.discount[:E * T]).reshape(E, T)
        assert (d[:, :-1] == 1).all() and (d[:, -1] == (0 if terminal else 1)).all()


def test_both_levels_act_with_their_target_networks():
    """The authors' ``_select_action`` / ``_select_option`` use ``actor_target`` /
    ``optor_target``, in training and in tests; ``targets=False`` acts with the online nets."""
    env, task, low, high = _setup(None)
    ls, hs = low.init(jax.random.PRNGKey(0)), high.init(jax.random.PRNGKey(1))
    ls = ls.replace(target_actor=low.init(jax.random.PRNGKey(5)).actor)
    hs = hs.replace(target_params=high.init(jax.random.PRNGKey(6)).params)
    demo = jnp.zeros(64, bool)
    assert uof.UOFConfig().act_with_targets      # what the loop's rollouts pass as ``targets``
    for targets in (True, False):
        out = uof.make_rollout(task, low, high, 3, targets=targets)(
            ls, hs, jax.random.PRNGKey(2), demo)             # greedy at both levels
        obs, g_h = out["obs"][:, 0], out["high_goal"]
        l_, h_ = (uof.acting(ls), uof.acting(hs)) if targets else (ls, hs)
        np.testing.assert_array_equal(out["option"][:, 0], high.act(h_, obs, g_h, None))
        a = low.act(l_, obs, out["goal"][:, 0], None)
        np.testing.assert_allclose(out["action"][:, 0], a, rtol=1e-6, atol=1e-6)
        other = low.act(ls if targets else uof.acting(ls), obs, out["goal"][:, 0], None)
        assert not np.allclose(out["action"][:, 0], other, atol=1e-3)
    assert uof.acting(None) is None


def test_evaluation_reports_the_high_level_values_at_the_reset_states():
    """``q_s0_end``: the acting high-level Q(s0, g_H, ·) of the greedy end-goal tests; with
    constant target heads (every weight 0, the last biases set) it is those constants."""
    env, task, low, high = _setup(None)
    ls, hs = low.init(jax.random.PRNGKey(0)), high.init(jax.random.PRNGKey(1))
    const = jax.tree.map(jnp.zeros_like, hs.target_params)
    const["params"]["Dense_2"]["bias"] = jnp.array([[-3.0, -7.0], [-4.0, -6.0]])
    cfg = uof.UOFConfig(test_episodes=4, test_steps=4)
    m = uof.make_evaluate(task, low, high, cfg)(ls, hs.replace(target_params=const),
                                                jax.random.PRNGKey(2))
    np.testing.assert_allclose(m["q_s0_end"], [-4.0, -7.0])       # min of the twins
    online = uof.make_evaluate(task, low, high, dataclasses.replace(cfg, act_with_targets=False))
    m = online(ls, hs.replace(target_params=const), jax.random.PRNGKey(2))
    assert not np.allclose(m["q_s0_end"], [-4.0, -7.0])


@pytest.mark.slow
def test_uof_cli_value_rules_default_to_the_authors_and_old_configs_keep_theirs(capsys):
    """Clips: high −50 (``HIGH_LEVEL_CLIP_VALUE``), low −T (``-self.training_time_steps``; 40
    on task 4, where a fixed −25 clipped before); a config written without the rule keys
    builds the rules it ran with (high −T, low −25, HER future, bootstrap at goals and the time
    limit, online nets). Bad values exit with code 2 and one line."""
    from mjxa2.cli import common as cli, uof as cli_uof
    from mjxa2.uof import runs

    config = cli_uof.validate(cli_uof.build_parser().parse_args(["--task", "4"]))
    env = cli.make_env(config)
    _, low, high, cfg, _ = runs.from_config(config, env)
    assert env.episode_length == 40
    assert low.config.value_clip == (-40.0, 0.0) and high.config.value_clip == (-50.0, 0.0)
    assert (cfg.low_her, cfg.low_goal_terminal, cfg.high_time_limit_terminal,
            cfg.act_with_targets) == ("truncated", True, True, True)
    old = dict(config, run={k: v for k, v in config["run"].items() if k not in (
        "low_her", "low_goal_terminal", "high_time_limit_terminal", "act_with_targets")})
    del old["high_clip"], old["low_clip"]
    _, low, high, cfg, _ = runs.from_config(old, env)
    assert low.config.value_clip == (-25.0, 0.0) and high.config.value_clip == (-40.0, 0.0)
    assert (cfg.low_her, cfg.low_goal_terminal, cfg.high_time_limit_terminal,
            cfg.act_with_targets) == ("future", False, False, False)
    flags = ["--task", "4", "--high-clip", "T", "--low-clip", "25", "--low-her", "future",
             "--low-goal-bootstrap", "--high-time-limit-bootstrap", "--act-online"]
    _, low, high, cfg, _ = runs.from_config(
        cli_uof.validate(cli_uof.build_parser().parse_args(flags)), env)
    assert low.config.value_clip == (-25.0, 0.0) and high.config.value_clip == (-40.0, 0.0)
    assert (cfg.low_her, cfg.low_goal_terminal, cfg.high_time_limit_terminal,
            cfg.act_with_targets) == ("future", False, False, False)
    hac = cli_uof.validate(cli_uof.build_parser("hac").parse_args(["--low-her", "future"]), "hac")
    assert "high_time_limit_terminal" not in hac["run"] and hac["run"]["low_her"] == "future"
    for argv, match in ((["--low-her", "episode"], "valid: truncated, future"),
                        (["--high-clip", "0"], "use T (the training episode length)"),
                        (["--low-clip", "x"], "use T (the training episode length)")):
        with pytest.raises(SystemExit) as e:
            cli_uof.validate(cli_uof.build_parser().parse_args(argv))
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[0], err
    with pytest.raises(SystemExit) as e:
        cli_uof.validate(cli_uof.build_parser("hac").parse_args(["--high-clip", "50"]), "hac")
    assert e.value.code == 2


@pytest.mark.slow
def test_a_toy_run_under_the_authors_rules_resumes_bitwise(tmp_path):
    """An epoch after a checkpoint restore equals the straight run's, leaf for leaf."""
    env, task, low, high = _setup(None)
    cfg = uof.UOFConfig(cycles=2, episodes=4, low_updates=2, high_updates=2, batch_size=8,
                        buffer_capacity=400, test_episodes=2, test_steps=4)
    init, epoch = uof.vmapped(task, low, high, cfg)
    fresh = lambda: init(jax.random.split(jax.random.PRNGKey(0), 1),
                         jax.tree.map(lambda x: x[None], uof.params()))
    st, _ = epoch(fresh())
    checkpoint.save_checkpoint(tmp_path, st)
    straight, m = jax.device_get(epoch(st))
    resumed, m2 = jax.device_get(epoch(checkpoint.load_checkpoint(tmp_path, fresh())))
    for a, b in zip(jax.tree.leaves((straight, m)), jax.tree.leaves((resumed, m2))):
        np.testing.assert_array_equal(a, b)

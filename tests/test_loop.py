"""The jitted, vmapped training loop: determinism across member batches, no retracing,
sharding over devices, and learning on a short schedule."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from mjxa2.core import checkpoint, replay
from mjxa2.a2 import loop, sweep
from mjxa2.agents import dqn

ROOT = Path(__file__).resolve().parents[1]
TINY = loop.RunConfig(cycles=3, episodes=4, updates_per_cycle=16,
                      buffer_capacity=4000, test_episodes=4)


@pytest.fixture(scope="module")
def setup():
    env = envs_mjx.make("grid_door_key_15")
    agent = dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions)
    init, train_epoch = loop.make_train(env, agent, TINY)
    traces = {"n": 0}

    def counted(ts):
        traces["n"] += 1
        return train_epoch(ts)

    # init member by member (lax.map), as loop.vmapped does: batched QR decompositions (the
    # orthogonal initialisers) in one CPU program can deadlock XLA's CPU runtime
    init_members = jax.jit(lambda keys, hp: jax.lax.map(lambda a: init(*a), (keys, hp)))
    return env, agent, init_members, jax.jit(jax.vmap(counted)), traces


def members(seeds):
    return sweep.member_inputs(sweep.members(seeds, {}, {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3}))


def test_shapes_and_no_retracing(setup, tmp_path):
    env, _, init, epoch, traces = setup
    ts = init(*members([0, 1]))
    for _ in range(3):
        ts, m = epoch(ts)
    assert traces["n"] == 1, "train_epoch was traced more than once"
    # a restored checkpoint (numpy leaves) is the same program's input: no new trace, so a
    # resumed run hits the persistent compilation cache instead of compiling its epoch again
    checkpoint.save_checkpoint(tmp_path, ts)
    epoch(checkpoint.load_checkpoint(tmp_path, ts))
    assert traces["n"] == 1, "the restored state has other avals (dtype or weak type)"
    assert m["success"].shape == (2,) and m["subgoal_success"].shape == (2, 3)
    assert m["exploration"].shape == (2, 3) and m["cap"].shape == (2,)
    assert np.all(np.asarray(ts.epoch) == 3)
    steps = np.asarray(ts.env_steps)
    assert np.all(steps <= 3 * TINY.cycles * TINY.episodes * env.episode_length) and np.all(steps > 0)
    assert np.all(np.isfinite(np.asarray(m["loss"])))
    # chain (demonstration-mode) tests: reaching subgoal i+1 requires reaching subgoal i
    assert np.all(np.diff(np.asarray(m["subgoal_success"]), axis=-1) <= 1e-6)
    # of the 3 epochs × 3 cycles × 4 episodes (room for 100 slots) the buffer keeps the newest
    # whose stored transitions, HER copies included, fit in 4000 (RunConfig.buffer_count)
    b, filled = ts.buffer, np.asarray(ts.buffer.n_filled)
    count = np.asarray(replay.stored_count(b.row_start, b.row_end, b.n_rows, TINY.her_k))
    assert np.all(count.sum(-1) <= 4000) and np.all((filled >= 10) & (filled < 36))
    assert np.all((count > 0).sum(-1) == filled)
    # seeds differ: the two members did not learn the same network
    p = jax.tree.leaves(ts.agent.params)[0]
    assert not np.allclose(p[0], p[1])


def test_seed_alone_equals_seed_in_batch(setup):
    _, _, init, epoch, _ = setup
    _, m_pair = epoch(init(*members([0, 1])))
    _, m_one = epoch(init(*members([1])))
    for k in ("success", "subgoal_success", "loss", "q", "env_steps", "train_success"):
        np.testing.assert_allclose(np.asarray(m_pair[k])[1], np.asarray(m_one[k])[0],
                                   rtol=1e-5, err_msg=k)


def test_grid_member_gets_its_own_eta(setup):
    """η = 0 gives no demonstrated episode: the same seed at η 0 and 1 differs."""
    _, _, init, epoch, _ = setup
    keys, hp = sweep.member_inputs(sweep.members([0], {"eta": [0.0, 1.0]},
                                                 {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3}))
    np.testing.assert_array_equal(hp.eta, [0.0, 1.0])
    _, m = epoch(init(keys, hp))
    assert not np.allclose(m["loss"][0], m["loss"][1])


def test_variants_are_member_leaves(setup):
    """vanilla / ad / adae in one program: vanilla has η = 0 and the decaying ε, adae the
    adaptive ε of Eq. 4.8 (1.0 for unsolved subgoals at the start)."""
    _, _, init, epoch, _ = setup
    base = {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3}
    _, hp = sweep.member_inputs(sweep.members([0], {"variant": ["vanilla", "ad", "adae"]}, base))
    np.testing.assert_array_equal(hp.eta, [0.0, 0.75, 0.75])
    np.testing.assert_array_equal(hp.adaptive, [0.0, 0.0, 1.0])
    # the epoch runs vanilla and adae: two members, the program the other tests compiled
    keys, hp = sweep.member_inputs(sweep.members([0], {"variant": ["vanilla", "adae"]}, base))
    ts, m = epoch(init(keys, hp))
    eps = np.asarray(m["exploration"])
    steps = float(np.asarray(ts.env_steps)[0])
    np.testing.assert_allclose(eps[0], 0.05 + 0.95 * np.exp(-steps / 5e5), rtol=1e-5)
    S = np.asarray(m["S"])[1]
    np.testing.assert_allclose(eps[1], 0.05 + 0.95 * (1 - S), rtol=1e-5)


@pytest.mark.slow
def test_sharded_over_four_cpu_devices():
    code = f"""
import sys; sys.path.insert(0, {str(ROOT)!r})
import jax, numpy as np, envs_mjx
from mjxa2.a2 import loop, sweep
from mjxa2.agents import dqn
assert jax.device_count() == 4
env = envs_mjx.make('grid_door_key_15')
agent = dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions)
cfg = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=8, buffer_capacity=4000, test_episodes=4)
init, epoch = loop.vmapped(env, agent, cfg)
ms = sweep.members([0, 1, 2, 3], {{}}, {{'eta': 0.75, 'tau_s': 0.3, 'lr': 1e-3}})
ts = sweep.shard(init(*sweep.member_inputs(ms)), 4)
ts, m = epoch(ts)
assert len(ts.buffer.obs.sharding.device_set) == 4, ts.buffer.obs.sharding
ref = jax.jit(jax.vmap(loop.make_train(env, agent, cfg)[1]))(
    jax.device_put(init(*sweep.member_inputs(ms)), jax.devices()[0]))[1]
np.testing.assert_allclose(np.asarray(m['loss']), np.asarray(ref['loss']), rtol=1e-4)
print('ok', ts.buffer.obs.sharding.spec)
"""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4"
    env = dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ok" in r.stdout


@pytest.mark.slow
def test_learns_the_key_subgoal():
    """One epoch of a short schedule: the greedy policy reaches the key from the start far
    more often than a uniform random policy does (which the same evaluation measures).
    Normalised DQN inputs: with the authors' raw ones (the default) this one short epoch
    reaches the key in 0.47 / 0.03 of the tests of seeds 0 / 1 (docs/ab_a2.md), a full one
    does (bench/results/gdk15_fig4_9a_authors_replay, epoch 1)."""
    env = envs_mjx.make("grid_door_key_15")
    agent = dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions,
                         dqn.DQNConfig(normalize=True))
    cfg = loop.RunConfig(cycles=15, episodes=16, updates_per_cycle=160,
                         buffer_capacity=100_000, test_episodes=30)
    init, epoch = loop.vmapped(env, agent, cfg)
    keys, hp = members([0])
    ts = init(keys, hp)
    untrained = jax.jit(jax.vmap(lambda t: loop.make_train(env, agent, cfg)[1](t)[1]))
    rand = loop.make_rollout(env, agent)
    ro = jax.jit(lambda a, k: rand(a, k, jnp.zeros(64, bool), jnp.zeros(64, jnp.int32),
                                   lambda t: jnp.ones(3)))(
        jax.tree.map(lambda x: x[0], ts.agent), jax.random.PRNGKey(9))
    random_rate = float(np.mean(ro.reached))
    _, m = epoch(ts)
    key_rate = float(np.asarray(m["subgoal_success"])[0, 0])
    assert key_rate >= 0.8 and key_rate > random_rate + 0.3, (key_rate, random_rate)

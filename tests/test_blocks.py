"""BlockStack on MJX (CPU): shapes, goal/reward consistency, the subgoal chain, physics faults,
and a scripted controller that stacks both blocks — proof that the task is solvable, the
subgoals are right and grasps hold in MJX."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx import scene

N = 8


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
    """``SceneConfig.solver_loop="fixed"`` (:mod:`envs_mjx.fixed_solver`: MJX's solver iterations
    as a loop of known trip count) gives the scripted rollout of MJX's own while loop — the
    same states at every step up to float noise (bit for bit on the CPU when written) — and
    leaves MJX's solver as it was outside its trace."""
    import dataclasses

    from mujoco.mjx._src import solver as mjx_solver

    from envs_mjx import fixed_solver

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

"""GridDoorKey: shapes, dynamics, the subgoal chain, the shortest-path oracle."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.gridworld.grid_door_key import FORWARD, TURN_LEFT, TURN_RIGHT, GridState


@pytest.fixture(scope="module")
def env():
    return envs_mjx.make("grid_door_key_15")


def hand_state(env, pos, heading, key=(2, 5), door=(7, 5), goal=(10, 6)):
    """A reset state rebuilt on a hand-chosen layout."""
    s = env.reset(jax.random.PRNGKey(0))
    g = GridState(pos=jnp.array(pos, jnp.int32), heading=jnp.int32(heading),
                  has_key=jnp.array(False), door_open=jnp.array(False),
                  key_pos=jnp.array(key, jnp.int32), door_pos=jnp.array(door, jnp.int32),
                  goal_pos=jnp.array(goal, jnp.int32))
    return s.replace(pipeline_state=g, obs=env._obs(g))


def run(env, state, actions):
    step = jax.jit(env.step)
    out = []
    for a in actions:
        state = step(state, jnp.int32(a))
        out.append(state)
    return out


def test_registry_and_shapes(env):
    assert {"grid_door_key_15", "grid_door_key_25", "grid_door_key_35"} <= set(envs_mjx.names())
    assert [envs_mjx.make(f"grid_door_key_{n}").episode_length for n in (15, 25, 35)] == [40, 50, 70]
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 64))
    assert s.obs["observation"].shape == (64, 9) and s.obs["observation"].dtype == jnp.float32
    assert s.obs["achieved_goal"].shape == s.obs["desired_goal"].shape == (64, 2)
    assert jax.vmap(env.subgoals)(s).shape == (64, 3, 2)
    g = s.pipeline_state
    n, wall = 15, 7
    assert np.all((g.pos[:, 0] >= 1) & (g.pos[:, 0] < wall)) and np.all(g.key_pos[:, 0] < wall)
    assert not np.any(np.all(g.pos == g.key_pos, axis=1))
    assert np.all(g.door_pos[:, 0] == wall) and np.all((g.door_pos[:, 1] >= 1) & (g.door_pos[:, 1] <= n - 3))
    assert np.all((g.goal_pos[:, 0] > wall) & (g.goal_pos[:, 0] <= n - 3))
    # the last subgoal is the final goal
    np.testing.assert_array_equal(jax.vmap(env.subgoals)(s)[:, -1], s.obs["desired_goal"])


def test_registry_refuses_unknown():
    with pytest.raises(ValueError, match="valid tasks: .*grid_door_key_15"):
        envs_mjx.make("grid_door_key_16")
    with pytest.raises(ValueError, match="valid fields: size, episode_length"):
        envs_mjx.make("grid_door_key_15", sise=3)
    assert envs_mjx.make("grid_door_key_15", episode_length=7).episode_length == 7


def test_turns_walls_and_locked_door(env):
    s = hand_state(env, pos=(6, 5), heading=0)  # facing the door at (7, 5), no key
    s1, = run(env, s, [FORWARD])
    np.testing.assert_array_equal(s1.pipeline_state.pos, [6, 5])  # locked: no move
    assert not s1.pipeline_state.door_open
    s2 = run(env, s, [TURN_LEFT])[0]
    assert int(s2.pipeline_state.heading) == 3
    s3 = run(env, s, [TURN_RIGHT])[0]
    assert int(s3.pipeline_state.heading) == 1
    s4 = hand_state(env, pos=(6, 4), heading=0)  # facing the wall above the door
    np.testing.assert_array_equal(run(env, s4, [FORWARD])[0].pipeline_state.pos, [6, 4])
    s5 = hand_state(env, pos=(1, 1), heading=2)  # facing the border
    np.testing.assert_array_equal(run(env, s5, [FORWARD])[0].pipeline_state.pos, [1, 1])


def test_subgoal_chain_key_door_goal(env):
    """A scripted path: pick the key, open the door, reach the goal; each subgoal is achieved
    in order, the reward is 0 only on the goal cell, and the episode terminates there."""
    s = hand_state(env, pos=(2, 3), heading=1)  # facing down, key two cells below
    sg = env.subgoals(s)
    actions = [FORWARD, FORWARD,                 # (2,5): key
               TURN_LEFT, FORWARD, FORWARD, FORWARD, FORWARD,  # east to (6,5)
               FORWARD,                          # into the door (7,5), opens it
               FORWARD, FORWARD, FORWARD,        # (10,5)
               TURN_RIGHT, FORWARD]              # (10,6): goal
    states = run(env, s, actions)
    ag = np.array([st.obs["achieved_goal"] for st in states])
    first = [int(np.argmax(np.array(env.goal_achieved(jnp.asarray(ag), sg[i])))) for i in range(3)]
    assert first == [1, 7, 12]
    assert bool(states[1].pipeline_state.has_key) and bool(states[7].pipeline_state.door_open)
    rewards = np.array([st.reward for st in states])
    assert np.all(rewards[:-1] == -1.0) and rewards[-1] == 0.0
    assert [float(st.done) for st in states][-2:] == [0.0, 1.0]
    assert int(env.shortest_path_length(s)) == len(actions)  # the scripted path is optimal


@pytest.mark.slow
def test_oracle_cap_matches_authors_bfs():
    """The authors' BFS found 99 % / 82 % / 78 % of their test episodes solvable in
    40 / 50 / 70 steps (original-code-notes.md); ours, on 500 episodes each."""
    caps = []
    for n in (15, 25, 35):
        env = envs_mjx.make(f"grid_door_key_{n}")
        keys = jax.random.split(jax.random.PRNGKey(7), 500)
        # run-bound (a BFS per episode): XLA's default optimisation level (3), not conftest's 0
        ok = jax.jit(jax.vmap(lambda k: env.oracle_solvable(env.reset(k))),
                     compiler_options={"xla_backend_optimization_level": 3})(keys)
        caps.append(float(np.mean(ok)))
    assert 0.96 <= caps[0] <= 1.0
    assert 0.70 <= caps[1] <= 0.88
    assert 0.70 <= caps[2] <= 0.86

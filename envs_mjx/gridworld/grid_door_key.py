"""GridDoorKey 15 / 25 / 35 (thesis 4.3.1), pure JAX, no physics.

A square grid with walls on the border and a vertical wall at ``x = size // 2`` holding one
locked door. The agent (position + heading) starts in the left room with a key; the final goal
cell lies in the right room. Actions (MiniGrid numbering): 0 turn left, 1 turn right,
2 forward. Forward onto the key picks it up (and moves there); forward into the locked door
with the key opens it and moves into the doorway; reaching the goal cell terminates the episode.

Observation (9): agent xy / size, heading (0..3), has-key, door-open, door xy / size,
key xy / size (the key's start cell). Goal (2): agent xy / size. Subgoals: key → door → goal.

Follows the authors' ``gridworld/multigoal_doorkey.py`` (the numbers of
``original-code-notes.md``): start cells and key in the left room, door row in
``[1, size-3]``, goal in ``x ∈ [size//2+1, size-3]``, ``y ∈ [2, size-3]`` (the thesis text says
"the right room"; the code leaves out its last column and the border rows, so we do too).
Deviation: in MiniGrid an *open* door in front of the agent toggles shut on "forward"; here a
door stays open once unlocked (the quirk only costs steps and is not part of the task).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs_mjx.core import GoalEnv, State, register

# MiniGrid headings: 0 = +x (right), 1 = +y (down), 2 = −x, 3 = −y.
_DIR_VEC = jnp.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=jnp.int32)
TURN_LEFT, TURN_RIGHT, FORWARD = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class GridDoorKeyConfig:
    """GridDoorKey task config."""

    size: int = 15
    """grid side length, walls included (thesis: 15, 25, 35)"""
    episode_length: int = 40
    """steps per episode (thesis and code: 40 / 50 / 70)"""
    terminate_at_goal: bool = True
    """end the episode on the goal cell (MiniGrid's Goal tile does)"""


@struct.dataclass
class GridState:
    pos: jax.Array       # (2,) int32 agent cell
    heading: jax.Array   # () int32 in 0..3
    has_key: jax.Array   # () bool
    door_open: jax.Array  # () bool
    key_pos: jax.Array   # (2,) int32 start cell of the key
    door_pos: jax.Array  # (2,) int32
    goal_pos: jax.Array  # (2,) int32


class GridDoorKey(GoalEnv):
    obs_size = 9
    goal_size = 2
    num_subgoals = 3
    num_actions = 3
    distance_threshold = 1e-4  # exact cell match on coordinates / size

    def __init__(self, config: GridDoorKeyConfig):
        super().__init__(config)
        if config.size < 7 or config.size % 2 == 0:
            raise ValueError(f"size must be odd and >= 7, got {config.size}")
        self.size = config.size
        self.episode_length = config.episode_length

    @property
    def action_size(self) -> int:
        return self.num_actions

    @property
    def backend(self) -> str:
        return "jax"

    # --- dynamics ------------------------------------------------------------------------------
    def _move(self, g: GridState, pos, heading, has_key, door_open, action):
        """One transition of (pos, heading, has_key, door_open) under ``action``; pure."""
        n, wall_x = self.size, self.size // 2
        heading_new = jnp.where(action == TURN_LEFT, (heading + 3) % 4,
                                jnp.where(action == TURN_RIGHT, (heading + 1) % 4, heading))
        fwd = pos + _DIR_VEC[heading]
        x, y = fwd[0], fwd[1]
        at_door = jnp.all(fwd == g.door_pos)
        border = (x <= 0) | (x >= n - 1) | (y <= 0) | (y >= n - 1)
        wall = border | ((x == wall_x) & ~at_door)
        door_passable = door_open | has_key
        can_move = (action == FORWARD) & ~wall & (~at_door | door_passable)
        pos_new = jnp.where(can_move, fwd, pos)
        door_open_new = door_open | (can_move & at_door)
        has_key_new = has_key | (can_move & jnp.all(fwd == g.key_pos))
        return pos_new, heading_new, has_key_new, door_open_new

    def _obs(self, g: GridState) -> dict[str, jax.Array]:
        s = jnp.float32(self.size)
        observation = jnp.concatenate([
            g.pos / s, g.heading[None].astype(jnp.float32),
            g.has_key[None].astype(jnp.float32), g.door_open[None].astype(jnp.float32),
            g.door_pos / s, g.key_pos / s]).astype(jnp.float32)
        return {"observation": observation,
                "achieved_goal": (g.pos / s).astype(jnp.float32),
                "desired_goal": (g.goal_pos / s).astype(jnp.float32)}

    def reset(self, rng: jax.Array) -> State:
        n, wall_x = self.size, self.size // 2
        k_agent, k_key, k_dir, k_door, k_gx, k_gy = jax.random.split(rng, 6)
        left_w, left_h = wall_x - 1, n - 2
        n_left = left_w * left_h
        a = jax.random.randint(k_agent, (), 0, n_left)
        b = jax.random.randint(k_key, (), 0, n_left - 1)
        b = jnp.where(b >= a, b + 1, b)  # key on a different cell than the agent
        cell = lambda i: jnp.stack([1 + i % left_w, 1 + i // left_w]).astype(jnp.int32)
        g = GridState(
            pos=cell(a),
            heading=jax.random.randint(k_dir, (), 0, 4),
            has_key=jnp.array(False),
            door_open=jnp.array(False),
            key_pos=cell(b),
            door_pos=jnp.stack([wall_x, jax.random.randint(k_door, (), 1, n - 2)]).astype(jnp.int32),
            goal_pos=jnp.stack([jax.random.randint(k_gx, (), wall_x + 1, n - 2),
                                jax.random.randint(k_gy, (), 2, n - 2)]).astype(jnp.int32),
        )
        zero = jnp.float32(0.0)
        return State(pipeline_state=g, obs=self._obs(g), reward=zero, done=zero,
                     metrics={}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        g = state.pipeline_state
        pos, heading, has_key, door_open = self._move(
            g, g.pos, g.heading, g.has_key, g.door_open, jnp.asarray(action, jnp.int32))
        g = g.replace(pos=pos, heading=heading, has_key=has_key, door_open=door_open)
        obs = self._obs(g)
        at_goal = jnp.all(pos == g.goal_pos)
        done = (at_goal & self.config.terminate_at_goal).astype(jnp.float32)
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"])
        return state.replace(pipeline_state=g, obs=obs, reward=reward, done=done)

    # --- goals -----------------------------------------------------------------------------------
    def subgoals(self, state: State) -> jax.Array:
        g = state.pipeline_state
        return jnp.stack([g.key_pos, g.door_pos, g.goal_pos]).astype(jnp.float32) / self.size

    # --- oracle ----------------------------------------------------------------------------------
    def shortest_path_length(self, state: State) -> jax.Array:
        """Breadth-first search over (cell, heading, has-key, door-open) with the env's own
        transition: the fewest steps from ``state`` to the goal cell, or ``−1`` if it takes
        more than ``episode_length``."""
        g, n = state.pipeline_state, self.size
        xs, ys, hs, ks, os_ = jnp.meshgrid(jnp.arange(n), jnp.arange(n), jnp.arange(4),
                                           jnp.arange(2), jnp.arange(2), indexing="ij")
        flat = lambda x, y, h, k, o: (((x * n + y) * 4 + h) * 2 + k) * 2 + o
        xs, ys, hs, ks, os_ = (a.reshape(-1) for a in (xs, ys, hs, ks, os_))

        def successors(action):
            pos, h, k, o = jax.vmap(
                lambda x, y, h, k, o: self._move(g, jnp.stack([x, y]), h, k.astype(bool),
                                                 o.astype(bool), action))(xs, ys, hs, ks, os_)
            return flat(pos[:, 0], pos[:, 1], h, k.astype(jnp.int32), o.astype(jnp.int32))

        nxt = jnp.stack([successors(a) for a in range(self.num_actions)], axis=1)  # (M, A)
        at_goal = (xs == g.goal_pos[0]) & (ys == g.goal_pos[1])
        start = flat(g.pos[0], g.pos[1], g.heading, g.has_key.astype(jnp.int32),
                     g.door_open.astype(jnp.int32))
        reach0 = jnp.zeros(xs.shape, bool).at[start].set(True)

        def body(t, carry):
            reach, found = carry
            reach = reach.at[nxt.reshape(-1)].max(jnp.repeat(reach, self.num_actions))
            hit = jnp.any(reach & at_goal)
            return reach, jnp.where((found < 0) & hit, t, found)

        found0 = jnp.where(jnp.any(reach0 & at_goal), 0, -1)
        _, found = jax.lax.fori_loop(1, self.episode_length + 1, body, (reach0, found0))
        return found

    def oracle_solvable(self, state: State) -> jax.Array:
        return self.shortest_path_length(state) >= 0


for _size, _steps in ((15, 40), (25, 50), (35, 70)):
    register(f"grid_door_key_{_size}", GridDoorKey,
             lambda s=_size, t=_steps: GridDoorKeyConfig(size=s, episode_length=t))

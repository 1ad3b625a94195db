"""BlockStack (thesis 4.3; original-code-notes.md): stack 2 blocks at a random spot, in a random
order, with the MJX gripper of :mod:`envs_mjx.gripper.scene`.

Following the authors' ``KukaBlockStackEnv`` with the gripper-informed goal of their A2 runs:

* reset: block xy ~ U(x ∈ [−0.64, −0.40], y ∈ [−0.15, 0.15]), ≥ 0.06 from each other and from
  the gripper's start; a stack base ≥ 0.08 from every block; targets at z = 0.175 + 0.03 k in a
  random stacking order; gripper at (−0.52, 0, 0.25) with the fingers open.
* observation (40): gripper (8: tip xyz, finger width, their velocities) + per block (16: xyz,
  tip − xyz, quaternion, relative linear velocity, −angular velocity).
* goal (10): the xyz of every block, the tip xyz, the finger width. Final goal: every block at
  its target, the tip at the top target, finger width 0.03 (the last block still held).
* subgoals (4 = 2 per block, in stacking order): *pick* k (blocks already stacked at their
  targets, the others where they are, tip at block k, width 0.03), then *place* k (block k at
  its target, the tip there, width 0.03). Components of blocks not yet stacked track the current
  state, as the authors regenerate the subgoals from every observation.
* threshold 0.03 on the whole goal vector; 50 steps per episode; no termination.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from envs_mjx.gripper import scene
from envs_mjx.core import State, register

OBJ_LO, OBJ_HI = (-0.64, -0.15), (-0.40, 0.15)
HOLD_WIDTH = 0.03


@dataclasses.dataclass(frozen=True)
class BlockStackConfig:
    """BlockStack task config (the authors' numbers, original-code-notes.md)."""

    num_blocks: int = 2
    """blocks to stack (A2: 2, giving 4 subgoals)"""
    episode_length: int = 50
    """control steps per episode"""
    distance_threshold: float = 0.03
    """Euclidean goal tolerance (m)"""
    scene: scene.SceneConfig = scene.A2_SCENE
    """physics settings"""


def sample_xy(key, avoid, min_dist, n=64):
    """A point of the object range ≥ ``min_dist`` from every row of ``avoid`` (rejection
    sampling over ``n`` candidates; the first valid one, else the candidate farthest away)."""
    cand = jax.random.uniform(key, (n, 2), minval=jnp.array(OBJ_LO), maxval=jnp.array(OBJ_HI))
    gap = jnp.min(jnp.linalg.norm(cand[:, None] - avoid[None], axis=-1), axis=1)
    ok = gap >= min_dist
    return cand[jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(gap))]


class BlockStack(scene.GripperEnv):
    goal_size_per_block = 3

    def __init__(self, config: BlockStackConfig):
        self.n = config.num_blocks
        self.obs_size = 8 + 16 * self.n
        self.goal_size = 3 * self.n + 4
        self.num_subgoals = 2 * self.n
        self.episode_length = config.episode_length
        self.distance_threshold = config.distance_threshold
        super().__init__(config, config.scene)
        self._block_qpos = jnp.array([self.free_joint(f"block{i}")[0] for i in range(self.n)])

    def objects_xml(self) -> str:
        return "".join(scene.block_xml(f"block{i}", (-0.52, 0.1 * i - 0.1, scene.BLOCK_Z),
                                       scene.COLORS[i % 4], mass=self.config.scene.block_mass,
                                       inertia_scaling=self.config.scene.block_inertia_scaling)
                       for i in range(self.n))

    def goal_parts(self) -> dict[str, int]:
        return {**{f"block{i}": 3 * i for i in range(self.n)}, "tip": 3 * self.n}

    # --- state readers -------------------------------------------------------------------------
    def block_pos(self, data) -> jax.Array:
        """(n, 3) block centres."""
        return jnp.stack([self.object_pos(data, f"block{i}") for i in range(self.n)])

    def achieved_goal(self, data) -> jax.Array:
        return jnp.concatenate([self.block_pos(data).reshape(-1), self.tip_pos(data),
                                self.finger_width(data)])

    def observation(self, data) -> jax.Array:
        return jnp.concatenate([self.gripper_obs(data)]
                               + [self.object_obs(data, f"block{i}") for i in range(self.n)])

    def _obs(self, data, goal) -> dict:
        return {"observation": self.observation(data), "achieved_goal": self.achieved_goal(data),
                "desired_goal": goal}

    # --- goals ---------------------------------------------------------------------------------
    def _goal(self, blocks, tip, width) -> jax.Array:
        return jnp.concatenate([blocks.reshape(-1), tip, jnp.array([width])])

    def subgoals(self, state: State) -> jax.Array:
        """pick/place per block in stacking order (module docstring), tracking the state."""
        order, targets = state.info["order"], state.info["targets"]
        now = self.block_pos(state.pipeline_state)
        rank = jnp.argsort(order)              # rank[i]: stacking step of block i
        goals = []
        for k in range(self.n):
            j = order[k]
            pick = jnp.where((rank < k)[:, None], targets, now)
            place = jnp.where((rank <= k)[:, None], targets, now)
            goals.append(self._goal(pick, now[j], HOLD_WIDTH))
            goals.append(self._goal(place, targets[j], HOLD_WIDTH))
        return jnp.stack(goals)

    def final_goal(self, state: State) -> jax.Array:
        return state.obs["desired_goal"]

    # --- dynamics ------------------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        k_order, k_base, *k_blocks = jax.random.split(rng, 2 + self.n)
        avoid = jnp.array([scene.GRIPPER_START[:2]])
        for k in k_blocks:
            avoid = jnp.concatenate([avoid, sample_xy(k, avoid, 0.06)[None]])
        blocks_xy = avoid[1:]
        base = sample_xy(k_base, blocks_xy, 0.08)
        order = jax.random.permutation(k_order, self.n)
        heights = scene.BLOCK_Z + 2 * scene.BLOCK_HALF * jnp.arange(self.n)
        step_targets = jnp.concatenate([jnp.tile(base, (self.n, 1)), heights[:, None]], axis=1)
        targets = jnp.zeros((self.n, 3)).at[order].set(step_targets)   # by block index

        qpos = self.initial_qpos()
        ga = self.gripper_qpos
        qpos = qpos.at[ga:ga + 3].set(jnp.array(scene.GRIPPER_START))
        for i in range(self.n):
            a = self.free_joint(f"block{i}")[0]
            qpos = qpos.at[a:a + 3].set(jnp.append(blocks_xy[i], scene.BLOCK_Z))
            qpos = qpos.at[a + 3:a + 7].set(jnp.array([1.0, 0.0, 0.0, 0.0]))
        data = self.physics_reset(qpos)
        last = order[self.n - 1]
        goal = self._goal(targets, targets[last], HOLD_WIDTH)
        obs = self._obs(data, goal)
        info = {"order": order, "targets": targets, "t": jnp.int32(0)}
        zero = jnp.float32(0.0)
        return State(data, obs, self.compute_reward(obs["achieved_goal"], goal), zero, {}, info)

    def step(self, state: State, action: jax.Array) -> State:
        data = self.physics_step(state.pipeline_state, action)
        goal = state.obs["desired_goal"]
        obs = self._obs(data, goal)
        info = dict(state.info, t=state.info["t"] + 1)
        return state.replace(pipeline_state=data, obs=obs, info=info,
                             reward=self.compute_reward(obs["achieved_goal"], goal))

    # --- scripted controller -------------------------------------------------------------------
    def scripted_action(self, state: State) -> jax.Array:
        """Solves the task from the state alone, walking the subgoal chain: for the first block
        not yet at its target — open, rise to a safe height, move above it, descend, close;
        once held, rise, move above its target, lower it onto the stack; then the next block."""
        d = state.pipeline_state
        order, targets = state.info["order"], state.info["targets"]
        tip, width = self.tip_pos(d), self.finger_width(d)[0]
        blocks = self.block_pos(d)
        placed = jnp.linalg.norm(blocks[order] - targets[order], axis=-1) < 0.008
        k = jnp.where(jnp.all(placed), self.n - 1, jnp.argmin(placed))
        j = order[k]
        b, goal = blocks[j], targets[j]
        held = (jnp.linalg.norm(tip - b) < 0.012) & (width < 0.034)
        safe_z = 0.26

        def via(dest):
            """Go to ``dest``, first rising to the safe height when far in xy and low."""
            far = jnp.linalg.norm(dest[:2] - tip[:2]) > 0.01
            low = tip[2] < safe_z - 0.015
            up = jnp.array([tip[0], tip[1], safe_z])
            above = jnp.array([dest[0], dest[1], safe_z])
            return jnp.where(far & low, up, jnp.where(far, above, dest))

        carry_dest = via(goal + (tip - b))
        fetch_dest = via(b)
        at_block = jnp.linalg.norm(tip - b) < 0.006
        done = jnp.all(placed)
        dest = jnp.where(held | done, carry_dest, jnp.where(width < 0.06, tip, fetch_dest))
        dest = jnp.where(~held & ~done & at_block, tip, dest)
        grip = jnp.where(held | done | at_block, -1.0, 1.0)
        # gain 2 on the tip makes up for the weld's lag; an accumulating (mocap) target takes 1
        gain = 1.0 if self.scene.target == "mocap" else 2.0
        move = jnp.clip(gain * (dest - self.command_base(d)) / self.scene.max_move, -1.0, 1.0)
        return jnp.append(move, grip)


register("block_stack", BlockStack, BlockStackConfig)

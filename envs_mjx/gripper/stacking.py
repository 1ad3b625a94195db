"""The UOF block-stacking suite (thesis 5.3.2, 5.5.1, Tables 5.1 / 5.2; original-code-notes.md
"UOF") with the MJX gripper of :mod:`envs_mjx.gripper.scene`.

Tasks (top-down outcome "B>G>R" = B on G on R; I = number of subtasks = high-level actions;
obs / goal / action sizes in brackets):

============  ===========  ==================================  ==  =====  ==  ======
task          sizes        outcomes                            I   chain  T   T_test
============  ===========  ==================================  ==  =====  ==  ======
uof_task1     40 / 10 / 4  B>R                                 3   3      25  50
uof_task2     56 / 13 / 4  B>R, G>R                            6   3      25  50
uof_task3     56 / 13 / 4  B>R, B>G, R>B, R>G, G>R, G>B        15  3      25  50
uof_task4     56 / 13 / 4  B>G>R, G>B>R                        10  5      40  60
uof_pyramid   59 / 13 / 4  BG>R, R>BG                          14  7      60  80
uof_rotation  44 / 10 / 5  B>R, plus a gripper yaw action      3   3      25  50
uof_rbs1      40 / 10 / 4  B>R, cube half-size U(.015, .035)   3   3      50  50
uof_rbs2      56 / 13 / 4  B>R, G>R, half-size U(.015, .035)   6   3      50  50
============  ===========  ==================================  ==  =====  ==  ======

One outcome is drawn per episode (``info["outcome"]``). RBS 1/2 are evaluation tasks (the thesis
evaluates agents trained on tasks 1/2 there), so their T is the test length.

* **Frame**: the project's table frame (table top z = 0.16) instead of Fetch's; Fetch numbers
  are shifted by ≈ (−1.86, −0.75, −0.24): gripper start (−0.52, 0, 0.30) (Fetch ≈ (1.34, 0.75,
  0.535)), end pose (−0.61, 0, 0.41) (Fetch (1.25, 0.75, 0.65)). Cubes of half-size 0.025 rest
  at z = 0.185; xy ~ U(start ± 0.15), ≥ 0.1 from the start xy (as the authors' reset) and
  ≥ 0.1 from each other (the authors only keep blocks off the start; this keeps the opened
  fingers off a neighbour), axis-aligned.
* **Pyramid** (the authors' ``three_obj_bin_packing``, not a tray): R is a 0.12 m bar, G 0.06 m,
  B a cube (all 0.05 m wide and high), built on a 0.12 × 0.05 × 0.02 plate (a mocap body, so it
  costs no dynamics; the authors' is a 50 t free body). Slots relative to the plate centre
  (their sites): centre, front +0.03, tail −0.035 in x, on the plate or one block up.
  BG>R: R centre, G top front, B top tail; R>BG: G front, B tail, R top centre. The plate is
  drawn first with x within ± 0.09 (the slots stay inside the workspace, x ∈ [−0.67, −0.37]),
  objects ≥ 0.13 apart. Observation + plate xyz (3); the authors' has no plate position.
* **Actions** (4): tip displacement a[:3] · 0.05 m, finger width (a[3] + 1)/2 · 0.1 m (thesis:
  width in [0, 0.1]; ``SceneConfig.finger_max`` 0.05). Rotation (5): (dx, dy, dz, yaw, finger);
  the mocap's target yaw is a[3] · π/2 about the world z axis, as the authors' code (absolute;
  the thesis text calls it a Δyaw ∈ [−π/2, π/2]), interpolated over the substeps.
* **Observation** (8 + 16 M; Rotation + 4, Pyramid + 3): gripper (tip xyz, finger width, their
  velocities), per block :meth:`~envs_mjx.gripper.scene.GripperEnv.object_obs` (xyz, tip − xyz,
  quaternion, relative linear velocity, −angular velocity); Rotation appends the gripper
  quaternion. The thesis state has no block quaternions and no absolute block positions; the
  authors' code has both (quaternions for Rotation only).
* **Low-level goal** (4 + 3 M) g_L = (tip xyz, finger width, x_R, x_B[, x_G]) (thesis 5.3.2;
  the authors' code has two finger states instead of one width). Subgoals of 5.3.2, recomputed
  from the current state every step: *grasp j* — blocks where they are (those already placed
  in this chain at their targets), tip at block j, width = its size; *place j* — block j (and
  those placed before it) at the target, tip there, width = its size; *end* — all placed, tip at
  the end pose, width 0. A tower target is the *current* position of the bottom block
  + (0, 0, 2h·level), a pyramid target the plate + its slot, as the authors' ``_renew_goals``;
  blocks not yet placed track the state (thesis; the authors clamp their z to the table). The
  authors' code adds 0.005 to the tip z of grasp/place; not kept. ``obs["desired_goal"]`` is
  the end subgoal of the episode's outcome, re-tracked every step.
* **High-level goal** (I): m_H(s)_n = 1[‖m_L(s) − g_n(s)‖ ≤ 0.02] for every subtask n (thesis
  5.3.2). The desired high-level goal of subtask i is m_H at the ideal state of g_i, i.e.
  :meth:`high_goal_of` (g_i) — so *place B>R* asks (1, 1, 0, 0, 0, 0) as the thesis lists
  (grasp B still achieved), where the authors' code uses one-hot vectors (its grasp subgoals
  clamp z) plus three hand-set bits for Pyramid, two of which this rule reproduces (the third,
  pick_blue_r_on_bottom → pick_blue, would need G in two places at once). The episode's desired
  high-level goal (``info["high_goal"]``) is that of the end subtask of the drawn outcome;
  :meth:`high_goal_of_subtask` gives the others (the authors sample the final goal among all
  subtasks; so does UOF training, ``mjxa2.uof.framework.UOFParams.sample_goals``). Reward
  :meth:`compute_high_reward`: 0 on element-wise equality, else −1.
* **Termination**: none; the training loop cuts at ``episode_length``.
* **MJX cost**: the scene's choices (plane table, capsule fingers, contype bits: fingers touch
  blocks only, the plate touches blocks only); the block–block (and block–plate) box pairs are
  the costly ones and are needed for stacking. RBS sets ``geom_size`` / ``geom_rbound`` of a
  per-episode model copy (MJX builds box collision meshes from ``geom_size`` at run time);
  block masses and inertias keep the 0.025 values.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from envs_mjx.gripper import scene
from envs_mjx.core import State, register

COLOR = {"R": scene.COLORS[2], "B": scene.COLORS[0], "G": scene.COLORS[1]}
START = (-0.52, 0.0, 0.30)
END = (-0.61, 0.0, 0.41)
XY_RANGE = 0.15
GRASP, PLACE, FINISH = 0, 1, 2
# Pyramid (the authors' three_obj_bin_packing.xml): R a 0.12 m bar, G 0.06 m, B a cube, built on
# a 0.12 × 0.05 × 0.02 plate; slots relative to the plate centre (their container sites:
# centre, front +0.03, tail −0.035), bottom layer resting on the plate, top layer one block up
PYRAMID_HALF = {"R": (0.06, 0.025, 0.025), "B": (0.025, 0.025, 0.025), "G": (0.03, 0.025, 0.025)}
PLATE_HALF = (0.06, 0.025, 0.01)
SLOTS = {f"{layer}{name}": (dx, 0.0, PLATE_HALF[2] + 0.025 + 0.05 * top)
         for top, layer in ((0, ""), (1, "top_")) for name, dx in
         (("centre", 0.0), ("front", 0.03), ("tail", -0.035))}
#: outcome name -> placements (block, slot) in building order
PYRAMID_OUTCOMES = {"BG>R": (("R", "centre"), ("G", "top_front"), ("B", "top_tail")),
                    "R>BG": (("G", "front"), ("B", "tail"), ("R", "top_centre"))}


@dataclasses.dataclass(frozen=True)
class StackingConfig:
    """A UOF stacking task (thesis Tables 5.1 / 5.2; the authors' numbers, original-code-notes)."""

    blocks: str = "RB"
    """block letters, in goal order (subset of "RBG")"""
    outcomes: tuple[str, ...] = ("B>R",)
    """top-down stacking outcomes (or :data:`PYRAMID_OUTCOMES` names), one drawn per episode"""
    episode_length: int = 25
    """training episode length T (authors: 25, 40 for task 4, 60 for Pyramid)"""
    test_episode_length: int = 50
    """test episode length (authors: 50, 60 for task 4, 80 for Pyramid)"""
    distance_threshold: float = 0.02
    """δ_d on the low-level goal (m)"""
    block_half: float = 0.025
    """cube half-size h (m)"""
    random_block_half: tuple[float, float] | None = None
    """RBS: h ~ U(lo, hi) per episode, all blocks alike (authors: (0.015, 0.035))"""
    rotation: bool = False
    """add the gripper yaw action (Rotation task)"""
    pyramid: bool = False
    """the Pyramid blocks (:data:`PYRAMID_HALF`) and plate"""
    min_gap: float = 0.1
    """least xy distance between objects, and from the gripper's start (m)"""
    scene: scene.SceneConfig = scene.SceneConfig(finger_max=0.05)
    """physics settings (finger width up to 0.1 m)"""


# --- the subtask set (static) -----------------------------------------------------------------
def _placements(blocks: str, outcome: str, pyramid: bool):
    """An outcome as its placements (block, anchor, level, slot) in building order: anchor is a
    block index (a tower on that block's current position, ``level`` blocks up) or M (the
    plate, at ``SLOTS[slot]``)."""
    idx = {c: i for i, c in enumerate(blocks)}
    if pyramid:
        return [(idx[c], len(blocks), 0, slot) for c, slot in PYRAMID_OUTCOMES[outcome]]
    order = [idx[c] for c in reversed(outcome.split(">"))]
    return [(j, order[0], k, "") for k, j in enumerate(order[1:], start=1)]


def _describe(blocks: str, placed) -> str:
    if placed and placed[0][3]:
        return ",".join(f"{blocks[i]}@{slot}" for i, _, _, slot in placed)
    tower = ">".join(blocks[i] for i, _, _, _ in sorted(placed, key=lambda p: -p[2]))
    return f"{tower}>{blocks[placed[0][1]]}" if placed else ""


def subtask_table(blocks: str, outcomes: tuple[str, ...], pyramid: bool = False):
    """The I subtasks and each outcome's chain of subtask indices (thesis 5.3.2, 5.5.1).

    Returns ``(names, kind (I,), block (I,), anchor (I, M), level (I, M), offset (I, M, 3),
    chains (O, L), places (O, S))``: subtask n moves block ``block[n]``; block i is where it is
    (``anchor[n, i] = -1``) or at anchor + offset + level block heights; ``places[o]`` are the
    place subtasks of outcome o in order. Equal subtasks of different outcomes are one subtask
    (task 3: 3 grasps + 6 places + 6 ends)."""
    keys, chains, places = [], [], []
    for o in outcomes:
        placed, chain = [], []
        for p in _placements(blocks, o, pyramid):
            chain.append((GRASP, p[0], tuple(placed)))
            placed.append(p)
            chain.append((PLACE, p[0], tuple(placed)))
        chain.append((FINISH, -1, tuple(placed)))
        for key in chain:
            if key not in keys:
                keys.append(key)
        chains.append([keys.index(key) for key in chain])
        places.append([keys.index(key) for key in chain if key[0] == PLACE])
    m, n = len(blocks), len(keys)
    anchor, level = np.full((n, m), -1, np.int32), np.zeros((n, m), np.float32)
    offset = np.zeros((n, m, 3), np.float32)
    names = []
    for t, (kind, j, placed) in enumerate(keys):
        for i, a, k, slot in placed:
            anchor[t, i], level[t, i] = a, k
            offset[t, i] = SLOTS[slot] if slot else 0.0
        desc = _describe(blocks, placed)
        names.append({GRASP: f"grasp {blocks[j]}" + (f" | {desc}" if desc else ""),
                      PLACE: f"place {desc}", FINISH: f"end {desc}"}[kind])
    return (tuple(names), np.array([k[0] for k in keys], np.int32),
            np.array([max(k[1], 0) for k in keys], np.int32), anchor, level, offset,
            np.array(chains, np.int32), np.array(places, np.int32))


def block_xml(name: str, pos, color: str, half, mass: float) -> str:
    """:func:`envs_mjx.gripper.scene.block_xml` with per-axis half-sizes."""
    x, y, z = pos
    hx, hy, hz = half
    return (f'<body name="{name}" pos="{x} {y} {z}"><freejoint name="{name}"/>'
            f'<geom name="{name}" type="box" size="{hx} {hy} {hz}" mass="{mass}" rgba="{color}" '
            f'contype="{scene.OBJECT}" conaffinity="{scene.STATIC | scene.OBJECT | scene.FINGER}"/>'
            f'</body>')


class Stacking(scene.GripperEnv):
    """A UOF stacking task (module docstring). For the UOF agent: ``subtask_names`` /
    ``num_subtasks`` (the I high-level actions), ``chains`` (O, L) (each outcome's subtasks in
    order), :meth:`subtask_goals` / :meth:`subtask_goal` (low-level subgoals from a state),
    :meth:`high_achieved_goal` (m_H(s)), :meth:`high_desired_goal`,
    :meth:`high_goal_of_subtask`, :meth:`compute_high_reward`; the ``*_of`` variants are pure
    functions of a low-level achieved goal, for relabelling stored data."""

    def __init__(self, config: StackingConfig):
        self.m = len(config.blocks)
        self._names = [f"block_{c.lower()}" for c in config.blocks]
        (self.subtask_names, kind, block, anchor, level, offset, chains,
         places) = subtask_table(config.blocks, config.outcomes, config.pyramid)
        self.num_subtasks = len(self.subtask_names)
        self.num_outcomes = len(config.outcomes)
        # subtask_block: (num_subtasks,) the block each subtask moves (its index in config.blocks)
        self._kind, self.subtask_block, self._anchor, self._level, self._offset = map(
            jnp.asarray, (kind, block, anchor, level, offset))
        self.chains, self.places = jnp.asarray(chains), jnp.asarray(places)
        self.obs_size = (8 + 16 * self.m + (4 if config.rotation else 0)
                         + (3 if config.pyramid else 0))
        self.goal_size = 4 + 3 * self.m
        self.num_subgoals = chains.shape[1]
        self.episode_length = config.episode_length
        self.test_episode_length = config.test_episode_length
        self.distance_threshold = config.distance_threshold
        super().__init__(config, config.scene)
        self._block_geoms = jnp.array([self.mj_model.geom(n).id for n in self._names])

    def block_half(self) -> np.ndarray:
        """(M, 3) half-sizes of the model's blocks."""
        if self.config.pyramid:
            return np.array([PYRAMID_HALF[c] for c in self.config.blocks])
        return np.full((self.m, 3), self.config.block_half)

    def objects_xml(self) -> str:
        half = self.block_half()
        xml = "".join(block_xml(n, (-0.52, 0.15 * i - 0.15, half[i, 2] + scene.TABLE_Z),
                                COLOR[c], half[i], self.config.scene.block_mass)
                      for i, (n, c) in enumerate(zip(self._names, self.config.blocks)))
        if self.config.pyramid:
            hx, hy, hz = PLATE_HALF
            xml += (f'<body name="plate" mocap="true" pos="-0.40 0.15 {scene.TABLE_Z + hz}">'
                    f'<geom name="plate" type="box" size="{hx} {hy} {hz}" rgba="0.8 0.6 0.4 1" '
                    f'contype="{scene.STATIC}" conaffinity="0"/></body>')
        return xml

    def goal_parts(self) -> dict[str, int]:
        return {"tip": 0, **{n: 4 + 3 * i for i, n in enumerate(self._names)}}

    @property
    def action_size(self) -> int:
        return 5 if self.config.rotation else 4

    # --- state readers -------------------------------------------------------------------------
    def block_pos(self, data) -> jax.Array:
        """(M, 3) block centres."""
        return jnp.stack([self.object_pos(data, n) for n in self._names])

    def achieved_goal(self, data) -> jax.Array:
        """m_L(s) = (tip xyz, finger width, block xyz...)."""
        return jnp.concatenate([self.tip_pos(data), self.finger_width(data),
                                self.block_pos(data).reshape(-1)])

    def observation(self, data) -> jax.Array:
        parts = [self.gripper_obs(data)] + [self.object_obs(data, n) for n in self._names]
        if self.config.rotation:
            parts.append(data.qpos[self.gripper_qpos + 3:self.gripper_qpos + 7])
        if self.config.pyramid:
            parts.append(data.mocap_pos[1])
        return jnp.concatenate(parts)

    # --- goals (pure functions of the low-level achieved goal) ---------------------------------
    def subtask_goals_of(self, ag: jax.Array, half: jax.Array, plate: jax.Array) -> jax.Array:
        """(I, goal_size): every subtask's low-level subgoal g_n for the state whose m_L is
        ``ag`` (thesis 5.3.2 grasp / place / end rules); ``half`` (M, 3) the block half-sizes,
        ``plate`` the plate centre (Pyramid; unused otherwise)."""
        now = ag[4:].reshape(self.m, 3)
        anchors = jnp.concatenate([now, plate[None]])[jnp.maximum(self._anchor, 0)]
        lift = self._level[..., None] * (2.0 * half[None, :, 2:]) * jnp.array([0.0, 0.0, 1.0])
        blocks = jnp.where(self._anchor[..., None] >= 0, anchors + self._offset + lift, now[None])
        held = blocks[jnp.arange(self.num_subtasks), self.subtask_block]
        end = self._kind == FINISH
        tip = jnp.where(end[:, None], jnp.array(END), held)
        width = jnp.where(end, 0.0, 2.0 * half[self.subtask_block, 1])[:, None]
        return jnp.concatenate([tip, width, blocks.reshape(self.num_subtasks, -1)], axis=1)

    def high_goal_of(self, ag: jax.Array, half: jax.Array, plate: jax.Array) -> jax.Array:
        """m_H for the state whose m_L is ``ag``: (I,) float 0/1, subtask n achieved."""
        goals = self.subtask_goals_of(ag, half, plate)
        return self.goal_achieved(ag, goals).astype(jnp.float32)

    def subtask_goals(self, state: State) -> jax.Array:
        """(I, goal_size): the low-level subgoal of every subtask from this state."""
        info = state.info
        return self.subtask_goals_of(state.obs["achieved_goal"], info["half"], info["plate"])

    def subtask_goal(self, state: State, i: jax.Array) -> jax.Array:
        """The low-level subgoal of subtask (high-level action) ``i`` from this state."""
        return self.subtask_goals(state)[i]

    def high_achieved_goal(self, state: State) -> jax.Array:
        """m_H(s): (I,) binary subtask vector."""
        info = state.info
        return self.high_goal_of(state.obs["achieved_goal"], info["half"], info["plate"])

    def high_goal_of_subtask(self, state: State, i: jax.Array) -> jax.Array:
        """The desired high-level goal of subtask ``i``: m_H at the ideal state of g_i."""
        return self.high_goal_of(self.subtask_goal(state, i), state.info["half"],
                                 state.info["plate"])

    def high_desired_goal(self, state: State) -> jax.Array:
        """The episode's desired high-level goal (that of its outcome's end subtask)."""
        return state.info["high_goal"]

    def compute_high_reward(self, achieved: jax.Array, desired: jax.Array) -> jax.Array:
        """r_H = 1[m_H(s') = g_H] − 1, element-wise equality (thesis 5.3.2)."""
        return jnp.all(achieved == desired, axis=-1).astype(jnp.float32) - 1.0

    def subgoals(self, state: State) -> jax.Array:
        """The chain of the episode's outcome, (num_subgoals, goal_size), tracking the state."""
        return self.subtask_goals(state)[self.chains[state.info["outcome"]]]

    # --- dynamics ------------------------------------------------------------------------------
    def sys_with_halves(self, half):
        """The model with blocks of half-sizes ``half`` (MJX box collisions read geom_size)."""
        if self.config.random_block_half is None:
            return self.sys
        g = self._block_geoms
        return self.sys.replace(geom_size=self.sys.geom_size.at[g].set(half),
                                geom_rbound=self.sys.geom_rbound.at[g].set(
                                    jnp.linalg.norm(half, axis=-1)))

    def _sample_xy(self, key, ranges) -> jax.Array:
        """(n, 2) object xy: U(start ± ranges[i]), ≥ ``min_gap`` from the start and from each
        other (the first of 64 candidates that fits, else the one farthest away)."""
        avoid = jnp.array([START[:2]])
        for k, r in zip(jax.random.split(key, len(ranges)), ranges):
            r = jnp.array(r)
            cand = jnp.array(START[:2]) + jax.random.uniform(k, (64, 2), minval=-r, maxval=r)
            gap = jnp.min(jnp.linalg.norm(cand[:, None] - avoid[None], axis=-1), axis=1)
            ok = gap >= self.config.min_gap
            pick = cand[jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(gap))]
            avoid = jnp.concatenate([avoid, pick[None]])
        return avoid[1:]

    def reset(self, rng: jax.Array) -> State:
        k_out, k_half, k_xy = jax.random.split(rng, 3)
        outcome = jax.random.randint(k_out, (), 0, self.num_outcomes)
        half = jnp.asarray(self.block_half(), jnp.float32)
        if self.config.random_block_half is not None:
            lo, hi = self.config.random_block_half
            half = jnp.full_like(half, jax.random.uniform(k_half, (), minval=lo, maxval=hi))
        # Pyramid: the plate first, x within ± 0.09 so that its slots stay in the workspace
        plate_range = [(XY_RANGE - 0.06, XY_RANGE)] if self.config.pyramid else []
        xy = self._sample_xy(k_xy, plate_range + [(XY_RANGE, XY_RANGE)] * self.m)
        xy_plate, xy = xy[:len(plate_range)], xy[len(plate_range):]
        qpos = self.initial_qpos()
        ga = self.gripper_qpos
        qpos = qpos.at[ga:ga + 3].set(jnp.array(START))
        for i, n in enumerate(self._names):
            a = self.free_joint(n)[0]
            qpos = qpos.at[a:a + 3].set(jnp.append(xy[i], scene.TABLE_Z + half[i, 2]))
            qpos = qpos.at[a + 3:a + 7].set(jnp.array([1.0, 0.0, 0.0, 0.0]))
        sys = self.sys_with_halves(half)
        data = self.physics_reset(qpos, sys)
        plate = jnp.zeros(3)
        if self.config.pyramid:
            plate = jnp.append(xy_plate[0], scene.TABLE_Z + PLATE_HALF[2])
            data = mjx.forward(sys, data.replace(mocap_pos=data.mocap_pos.at[1].set(plate)))
        ag = self.achieved_goal(data)
        goal = self.subtask_goals_of(ag, half, plate)[self.chains[outcome, -1]]
        obs = {"observation": self.observation(data), "achieved_goal": ag, "desired_goal": goal}
        info = {"outcome": outcome, "half": half, "plate": plate, "t": jnp.int32(0),
                "high_goal": self.high_goal_of(goal, half, plate)}
        zero = jnp.float32(0.0)
        return State(data, obs, self.compute_reward(ag, goal), zero, {}, info)

    def step(self, state: State, action: jax.Array) -> State:
        sys = self.sys_with_halves(state.info["half"])
        if self.config.rotation:
            a = jnp.clip(action, -1.0, 1.0)
            data = self.physics_step(state.pipeline_state, jnp.append(a[:3], a[4]),
                                     yaw=a[3] * (jnp.pi / 2), sys=sys)
        else:
            data = self.physics_step(state.pipeline_state, action, sys=sys)
        ag = self.achieved_goal(data)
        info = dict(state.info, t=state.info["t"] + 1)
        goal = self.subtask_goals_of(ag, info["half"], info["plate"])[
            self.chains[info["outcome"], -1]]
        obs = {"observation": self.observation(data), "achieved_goal": ag, "desired_goal": goal}
        return state.replace(pipeline_state=data, obs=obs, info=info,
                             reward=self.compute_reward(ag, goal))

    # --- scripted controller -------------------------------------------------------------------
    def scripted_action(self, state: State) -> jax.Array:
        """Solves every outcome from the state alone, walking its chain: for the first place
        subgoal whose block is not yet at its target — open, rise to a safe height, move above
        the block, descend, close (*grasp*); rise, move above the target, lower it (*place*);
        then the next; once all are placed, open, rise straight up, go to the end pose closing
        the fingers (*end*). The safe height carries the block (or the open fingers) 0.02 m
        over every other block."""
        d, info = state.pipeline_state, state.info
        half = info["half"]
        places = self.places[info["outcome"]]
        moved = self.subtask_block[places]
        tip, width = self.tip_pos(d), self.finger_width(d)[0]
        blocks = self.block_pos(d)
        goals = self.subtask_goals_of(state.obs["achieved_goal"], half, info["plate"])
        targets = goals[places, 4:].reshape(-1, self.m, 3)[jnp.arange(places.shape[0]), moved]
        placed = jnp.linalg.norm(blocks[moved] - targets, axis=-1) < 0.01
        done = jnp.all(placed)
        k = jnp.where(done, places.shape[0] - 1, jnp.argmin(placed))
        j = moved[k]
        b, goal, hz, hy = blocks[j], targets[k], half[j, 2], half[j, 1]
        top = jnp.max(jnp.where(jnp.arange(self.m) == j, -jnp.inf, blocks[:, 2] + half[:, 2]))
        safe_z = jnp.maximum(top + hz + 0.02, goal[2] + 0.015)
        open_w = 2.0 * hy + 0.02
        held = (jnp.linalg.norm(tip - b) < 0.015) & (width < 2.0 * hy + 0.006)
        # what hangs below the tip: the held block, else the finger ends (0.013 m)
        low = tip[2] < top + jnp.where(held, hz, 0.013) + 0.005

        def via(dest):
            """Go to ``dest``: straight up while low and far in xy, then over at the safe
            height, down a cone (0.04 m + 2 × the xy gap above ``dest``) in the last few cm,
            and straight down (correcting xy) within 0.008 m."""
            gap = jnp.linalg.norm(dest[:2] - tip[:2])
            descending = (tip[2] < safe_z - 0.01) & (gap < 0.015)
            up = jnp.array([tip[0], tip[1], safe_z])
            cone = jnp.minimum(safe_z, dest[2] + 0.04 + 2.0 * gap)
            above = jnp.array([dest[0], dest[1], jnp.maximum(cone, dest[2])])
            return jnp.where(descending | (gap <= 0.008), dest,
                             jnp.where(low & (gap > 0.05), up, above))

        is_open = width > open_w - 0.01
        at_block = jnp.linalg.norm(tip - b) < 0.006
        # grasp and place
        dest = jnp.where(held, via(goal + (tip - b)),
                         jnp.where(at_block | ~is_open, tip, via(b)))
        close = held | at_block
        # end: release, rise clear of the last block, then to the end pose closing the fingers
        near_top = jnp.linalg.norm(tip[:2] - b[:2]) < 0.03
        clear = (tip[2] > b[2] + hz + 0.03) | ~near_top
        release = near_top & ~clear & ~is_open & (tip[2] < b[2] + 0.02)
        rise = jnp.array([tip[0], tip[1], b[2] + hz + 0.04])
        end_dest = jnp.where(release, tip, jnp.where(clear, jnp.array(END), rise))
        dest = jnp.where(done, end_dest, dest)
        close = jnp.where(done, clear, close)
        squeeze = jnp.where(done, 0.0, jnp.maximum(2.0 * hy - 0.02, 0.0))  # ≈ 3 N a finger
        grip = jnp.where(close, squeeze, open_w) / self.scene.finger_max - 1.0
        move = jnp.clip(1.3 * (dest - tip) / self.scene.max_move, -1.0, 1.0)  # ≈ the weld lag
        if self.config.rotation:
            return jnp.concatenate([move, jnp.zeros(1), grip[None]])
        return jnp.append(move, grip)


def _task(**kw):
    return lambda: StackingConfig(**kw)


ALL_PAIRS = ("B>R", "B>G", "R>B", "R>G", "G>R", "G>B")
register("uof_task1", Stacking, _task())
register("uof_task2", Stacking, _task(blocks="RBG", outcomes=("B>R", "G>R")))
register("uof_task3", Stacking, _task(blocks="RBG", outcomes=ALL_PAIRS))
register("uof_task4", Stacking, _task(blocks="RBG", outcomes=("B>G>R", "G>B>R"),
                                      episode_length=40, test_episode_length=60))
register("uof_pyramid", Stacking, _task(blocks="RBG", outcomes=("BG>R", "R>BG"), pyramid=True,
                                       min_gap=0.13, episode_length=60, test_episode_length=80))
register("uof_rotation", Stacking, _task(rotation=True))
register("uof_rbs1", Stacking, _task(random_block_half=(0.015, 0.035), episode_length=50))
register("uof_rbs2", Stacking, _task(blocks="RBG", outcomes=("B>R", "G>R"),
                                     random_block_half=(0.015, 0.035), episode_length=50))

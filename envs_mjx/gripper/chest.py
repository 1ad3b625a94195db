"""ChestPush and ChestPickAndPlace (thesis 4.3; original-code-notes.md): put one block into a
closed chest with the MJX gripper of :mod:`envs_mjx.gripper.scene` — first open the chest's sliding
door, then push (ChestPush) or carry and drop (ChestPickAndPlace) the block into it.

Following the authors' ``KukaChestPushEnv`` / ``KukaChestPickAndPlaceEnv`` with the
gripper-informed goal of their A2 runs (``grip_informed_goal``) and their chest URDFs
(``chest_front_sliding_door.urdf``, ``chest_up_sliding_door.urdf``):

* chest: base (back wall centre) at (−0.70, y, 0.21), fixed at y = 0 as in the authors' v1.2
  env (``chest_robot`` loaded once at ``object_initial_pos['chest']`` (−0.7, 0, 0.21) and never
  moved: its ``chest_pos_y_range`` 0.15 is set but unused); ``chest_y_range`` > 0 draws
  y ~ U(±chest_y_range) every episode instead. Walls 0.01 thick, 0.10 high, standing on the
  table; interior x ∈ [−0.695, −0.605], y ∈ y_c ± 0.06. Chest centre
  C = base + (0.05, 0, ·) at z = 0.175 (a block on the table inside); chest top = C at z 0.3.
  *ChestPush*: a fixed lid, the front door (x = −0.595, 0.14 × 0.10) slides along +y over
  [0, 0.12]; a handle rod along x sticks out of it toward the robot at z 0.25.
  *ChestPickAndPlace*: a front wall, the lid (0.11 × 0.14) slides along −x over [0, 0.10]
  (backwards, off the box); a handle rod along x sticks out of its front edge at y_c + 0.065.
* the door latches: once its joint is within 0.01 of fully open it is held fully open for the
  rest of the episode (``door_latched`` in ``info``).
* reset: chest y as above (0 by default); block xy ~ U(x ∈ [−0.54, −0.40], y ∈ [−0.15, 0.15])
  — the authors' object range (gripper start ± 0.1, x inset by 0.03) shifted by +0.05 in x and
  widened by 0.05 in y for the chest tasks — ≥ 0.06 from the gripper's start; door closed; gripper at
  (−0.52, 0, 0.25) with the fingers open.
* observation (44): gripper (8) + block (16, :meth:`GripperEnv.object_obs`) + door joint
  position and velocity (2) + 3 door keypoints (the door's two side edges and the handle tip:
  xyz and linear velocity each, 18), the authors' layout.
* goal: [door joint] + block xyz + tip xyz (+ finger width for ChestPickAndPlace): 7 / 8.
  Final goals — ChestPush: door 0.12, block at C, tip at C + 0.03 x (behind the block on the
  robot side); ChestPickAndPlace: door 0.10, block at C, tip at the chest top, width 0.06.
* subgoals, recomputed from the current state at every step as the authors regenerate them
  from every observation (components not yet in play track the state):
  ChestPush (3) open [0.12, block, tip] → reach [0.12, block, block + 0.03 x] → push (final);
  ChestPickAndPlace (4) open [0.10, block, tip, width] → pick [0.10, block, block, 0.03] →
  above the chest [0.10, top, top, 0.03] → drop (final).
* thresholds 0.05 (ChestPush) and 0.03 (ChestPickAndPlace) on the whole goal vector; 50 steps
  per episode in the authors' code (the thesis text says 30 for ChestPush); no termination.

Deviations from the URDFs (each needed by MJX speed or by the absent Kuka):

* **The chest's y is a slide joint** (armature and damping 100, reset to its value with zero
  velocity after every control step), the door a slide-jointed child body: MJX models are
  shared by the batch, so a random chest y (``chest_y_range`` > 0) cannot be a static geom
  (at the default 0 the joint stays at 0), and a mocap body would not
  do — MJX places mocap bodies after its kinematic tree pass, so their children (the door)
  would stay at the model's default pose.
* **Handle geoms are capsules** (capsule–capsule: one closed-form contact; MJX collides a
  capsule with the URDF's cylinder by iterated SDF optimisation) that collide with the
  fingers only; the fingers collide with nothing else of the chest (no finger–box
  pairs), the door and lid are moved through their handles alone.
* **ChestPush handle 0.02 m toward the door's trailing edge** (door-local y −0.02 instead of
  the door centre): with the tip's y ≤ 0.20, no +y-facing finger surface reaches past
  y 0.251 (the open left finger's outer side), but a centred handle must be pushed to
  y_c + 0.105 to latch the door: out of reach for a chest at y_c > 0.146. Moved, every chest
  y can be opened (the scripted push: fingers closed for y_c ≤ 0, open beyond). The
  ChestPickAndPlace handle keeps its place: pushed along −x by one open finger, it stays in
  the workspace.
* **No door stopper geom** (the front-door URDF's stopper has a door-sized collision box that
  would block the opening; the joint range does its job).
* **The block meets the chest through a collision proxy**: a sphere inscribed in the block
  (radius 0.015, massless) collides with the chest walls, door and lid (sphere–box: one contact
  each) instead of the block's box (box–box: 4 contacts and the costliest MJX pair; 14 instead
  of 26 contacts, 65 instead of 113 constraint rows, 1.6× the env steps/s on the CPU). Face-on the
  two are the same; a turned block can poke a corner up to 6 mm (11 mm if also tilted) into
  a 10 mm wall, but cannot pass it. The back wall is visual only: with the tip's x ≥ −0.67
  the block cannot get there.
* the door latch is a clamp of the door joint in ``step`` (see :meth:`ChestEnv._hold`): no
  constraint rows, no model change, exact. The same clamp keeps a door slammed shut at ≥ 0.
* the door (0.05 kg, damping 1 N·s/m) and lid are light: the fingers' position servos (kp 300)
  must push them without yielding much.
* the fingers stay live in ChestPush (the scene's 4-D action; the authors' ChestPush has a
  3-D action and no grasp). Its goal holds no finger width.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from envs_mjx.gripper import scene
from envs_mjx.core import State, register

CHEST_BASE = (-0.70, 0.0, 0.21)   # v1.2 object_initial_pos['chest'] (getBasePositionAndOrientation)
CHEST_Y_RANGE = 0.15             # the range of the ``chest_y_range`` option
CENTRE_DX = 0.05                 # chest centre = base + 0.05 in x
CHEST_TOP_Z = 0.3
OBJ_LO, OBJ_HI = (-0.54, -0.15), (-0.40, 0.15)
LATCH_TOL = 0.01
HOLD_WIDTH = 0.03
DROP_WIDTH = 0.06
WALL = 8                         # contact bit: chest walls ↔ the block's proxy sphere
HANDLE_R = 0.005
CHEST_ARMATURE = 100.0           # kg (and N·s/m of damping) on the chest's y joint
DOOR_DAMPING = 1.0               # N·s/m on the door joint


@dataclasses.dataclass(frozen=True)
class ChestPushConfig:
    """ChestPush task config (the authors' numbers, original-code-notes.md)."""

    episode_length: int = 50
    """control steps per episode (authors' code 50; thesis text 30)"""
    distance_threshold: float = 0.05
    """Euclidean goal tolerance (m)"""
    chest_y_range: float = dataclasses.field(default=0.0, metadata={"before": 0.15})
    """0: the chest fixed at y = 0 (the authors' v1.2 env); > 0: its y ~ U(±chest_y_range)
    every episode (``CHEST_Y_RANGE`` 0.15: the range v1.2 sets but never uses; a run recorded
    without this field drew it so)"""
    scene: scene.SceneConfig = scene.A2_SCENE
    """physics settings"""


@dataclasses.dataclass(frozen=True)
class ChestPickAndPlaceConfig:
    """ChestPickAndPlace task config (the authors' numbers, original-code-notes.md)."""

    episode_length: int = 50
    """control steps per episode"""
    distance_threshold: float = 0.03
    """Euclidean goal tolerance (m)"""
    chest_y_range: float = dataclasses.field(default=0.0, metadata={"before": 0.15})
    """0: the chest fixed at y = 0 (the authors' v1.2 env); > 0: its y ~ U(±chest_y_range)
    every episode (a run recorded without this field drew it from ±0.15)"""
    scene: scene.SceneConfig = scene.A2_SCENE
    """physics settings"""


def sample_block_xy(key, n=64):
    """Block xy in the chest tasks' object range, ≥ 0.06 from the gripper's start (rejection
    sampling over ``n`` candidates; the first valid one, else the farthest)."""
    cand = jax.random.uniform(key, (n, 2), minval=jnp.array(OBJ_LO), maxval=jnp.array(OBJ_HI))
    gap = jnp.linalg.norm(cand - jnp.array(scene.GRIPPER_START[:2]), axis=-1)
    ok = gap >= 0.06
    return cand[jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(gap))]


def _box(name, pos, half, bits, rgba="0.8 0.5 0.3 1", mass=None):
    m = f' mass="{mass}"' if mass is not None else ""
    return (f'<geom name="{name}" type="box" pos="{pos[0]} {pos[1]} {pos[2]}" '
            f'size="{half[0]} {half[1]} {half[2]}" rgba="{rgba}" contype="{bits}" '
            f'conaffinity="0"{m}/>')


def _handle(a, b):
    return (f'<geom name="handle" type="capsule" '
            f'fromto="{a[0]} {a[1]} {a[2]} {b[0]} {b[1]} {b[2]}" '
            f'size="{HANDLE_R}" mass="0.01" rgba="0.3 0.3 0.3 1" contype="0" '
            f'conaffinity="{scene.FINGER}" priority="1" solref="0.008 1" '
            f'solimp="0.95 0.99 0.001"/>')


class ChestEnv(scene.GripperEnv):
    """Shared by both chest tasks; subclasses give the door geometry and the goal layout."""

    obs_size = 44
    #: door joint: upper limit (fully open), axis and origin in the chest frame
    door_upper: float
    door_axis: tuple
    door_origin: tuple
    #: keypoints in the door frame: the two side edges, the handle tip
    keypoints: tuple
    #: the goal holds the finger width (grasp tasks)
    with_width: bool

    def __init__(self, config):
        self.episode_length = config.episode_length
        self.distance_threshold = config.distance_threshold
        super().__init__(config, config.scene)
        m = self.mj_model
        self._door_qpos = int(m.jnt_qposadr[m.joint("door").id])
        self._door_qvel = int(m.jnt_dofadr[m.joint("door").id])
        self._block_qpos = self.free_joint("block")[0]
        self._chest_qpos = int(m.jnt_qposadr[m.joint("chest").id])
        self._chest_qvel = int(m.jnt_dofadr[m.joint("chest").id])
        self._axis = jnp.array(self.door_axis)
        self._kp = jnp.array(self.keypoints) + jnp.array(self.door_origin)   # chest frame, q = 0

    # --- model -------------------------------------------------------------------------------
    def chest_xml(self) -> str:
        raise NotImplementedError

    def _chest_body(self, closing_wall: str, door_geoms: str) -> str:
        """The chest's back and side walls, the task's fixed wall (``closing_wall``) and the
        sliding door body (joint along ``door_axis`` from ``door_origin``) with its geoms."""
        ox, oy, oz = self.door_origin
        ax = " ".join(f"{a:g}" for a in self.door_axis)
        return (_box("chest_back", (0, 0, 0), (0.005, 0.07, 0.05), 0)
                + closing_wall
                + _box("chest_left", (0.05, 0.065, 0), (0.045, 0.005, 0.05), WALL)
                + _box("chest_right", (0.05, -0.065, 0), (0.045, 0.005, 0.05), WALL)
                + f'<body name="door" pos="{ox} {oy} {oz}">'
                f'<joint name="door" type="slide" axis="{ax}" range="0 {self.door_upper}" '
                f'damping="{DOOR_DAMPING}"/>'
                + door_geoms + "</body>")

    def objects_xml(self) -> str:
        block = scene.block_xml("block", (-0.47, 0.1, scene.BLOCK_Z), scene.COLORS[0],
                                mass=self.config.scene.block_mass,
                                inertia_scaling=self.config.scene.block_inertia_scaling)
        proxy = (f'<geom name="block_proxy" type="sphere" size="{scene.BLOCK_HALF}" mass="0" '
                 f'rgba="0 0 0 0" contype="0" conaffinity="{WALL}"/>')
        block = block.replace("</body>", proxy + "</body>")
        x, y, z = CHEST_BASE
        # the chest's y is a joint held at its reset value (see the module docstring)
        return (f'<body name="chest" pos="{x} {y} {z}">'
                f'<joint name="chest" type="slide" axis="0 1 0" armature="{CHEST_ARMATURE}" '
                f'damping="{CHEST_ARMATURE}"/>'
                f'<inertial pos="{CENTRE_DX} 0 0" mass="2" diaginertia="0.01 0.01 0.01"/>'
                f'{self.chest_xml()}</body>' + block)

    def goal_parts(self) -> dict[str, int]:
        return {"block": 1, "tip": 4}

    # --- state readers -------------------------------------------------------------------------
    def door(self, data) -> tuple[jax.Array, jax.Array]:
        return data.qpos[self._door_qpos], data.qvel[self._door_qvel]

    def chest_obs(self, data, chest_pos) -> jax.Array:
        """(20): door position, velocity, 3 keypoints (xyz, linear velocity each)."""
        q, v = self.door(data)
        kp = chest_pos + self._kp + q * self._axis
        kv = jnp.broadcast_to(v * self._axis, kp.shape)
        return jnp.concatenate([jnp.stack([q, v]), jnp.concatenate([kp, kv], axis=1).reshape(-1)])

    def achieved_goal(self, data) -> jax.Array:
        parts = [self.door(data)[0][None], self.object_pos(data, "block"), self.tip_pos(data)]
        if self.with_width:
            parts.append(self.finger_width(data))
        return jnp.concatenate(parts)

    def observation(self, data, chest_pos) -> jax.Array:
        return jnp.concatenate([self.gripper_obs(data), self.object_obs(data, "block"),
                                self.chest_obs(data, chest_pos)])

    def _obs(self, data, chest_pos, goal) -> dict:
        return {"observation": self.observation(data, chest_pos),
                "achieved_goal": self.achieved_goal(data), "desired_goal": goal}

    @staticmethod
    def centre(chest_pos) -> jax.Array:
        """Chest centre: the authors' chest base + 0.05 x, on the table (z 0.175)."""
        return jnp.array([chest_pos[0] + CENTRE_DX, chest_pos[1], scene.BLOCK_Z])

    @staticmethod
    def top(chest_pos) -> jax.Array:
        return jnp.array([chest_pos[0] + CENTRE_DX, chest_pos[1], CHEST_TOP_Z])

    # --- goals ---------------------------------------------------------------------------------
    def _goal(self, block, tip, width=None) -> jax.Array:
        parts = [jnp.array([self.door_upper]), block, tip]
        if self.with_width:
            parts.append(jnp.reshape(width, (1,)))
        return jnp.concatenate(parts).astype(jnp.float32)

    def goal_for(self, chest_pos) -> jax.Array:
        """The final goal of a chest at ``chest_pos``."""
        raise NotImplementedError

    def final_goal(self, state: State) -> jax.Array:
        return state.obs["desired_goal"]

    # --- dynamics ------------------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        k_chest, k_block = jax.random.split(rng)
        r = self.config.chest_y_range
        cy = jax.random.uniform(k_chest, (), minval=-r, maxval=r)
        chest_pos = jnp.array(CHEST_BASE).at[1].set(cy)
        qpos = self.initial_qpos()
        ga, ba = self.gripper_qpos, self._block_qpos
        qpos = qpos.at[ga:ga + 3].set(jnp.array(scene.GRIPPER_START))
        qpos = qpos.at[ba:ba + 3].set(jnp.append(sample_block_xy(k_block), scene.BLOCK_Z))
        qpos = qpos.at[ba + 3:ba + 7].set(jnp.array([1.0, 0.0, 0.0, 0.0]))
        qpos = qpos.at[self._door_qpos].set(0.0).at[self._chest_qpos].set(cy)
        data = self.physics_reset(qpos)
        goal = self.goal_for(chest_pos)
        obs = self._obs(data, chest_pos, goal)
        info = {"chest_pos": chest_pos, "door_latched": jnp.array(False), "t": jnp.int32(0)}
        zero = jnp.float32(0.0)
        return State(data, obs, self.compute_reward(obs["achieved_goal"], goal), zero, {}, info)

    def _hold(self, data, chest_y, latched):
        """After every control step: the chest back at its y, at rest; the door, once within
        ``LATCH_TOL`` of fully open, at its upper limit, at rest (the latch), else inside its
        range (the soft joint limit lets a door slammed shut by the fast gripper overshoot by
        centimetres). Clamping a few qpos / qvel entries costs nothing in MJX, where an
        equality constraint would add solver rows to every substep of every env and a stiff
        spring would need a smaller timestep."""
        q, v = self.door(data)
        latched = latched | (q >= self.door_upper - LATCH_TOL)
        q_new = jnp.where(latched, self.door_upper, jnp.maximum(q, 0.0))
        v_new = jnp.where(latched, 0.0, jnp.where(q < 0.0, jnp.maximum(v, 0.0), v))
        qpos = data.qpos.at[self._door_qpos].set(q_new).at[self._chest_qpos].set(chest_y)
        qvel = data.qvel.at[self._door_qvel].set(v_new).at[self._chest_qvel].set(0.0)
        return data.replace(qpos=qpos, qvel=qvel), latched

    def step(self, state: State, action: jax.Array) -> State:
        data = self.physics_step(state.pipeline_state, action)
        data, latched = self._hold(data, state.info["chest_pos"][1], state.info["door_latched"])
        goal = state.obs["desired_goal"]
        obs = self._obs(data, state.info["chest_pos"], goal)
        info = dict(state.info, door_latched=latched, t=state.info["t"] + 1)
        return state.replace(pipeline_state=data, obs=obs, info=info,
                             reward=self.compute_reward(obs["achieved_goal"], goal))

    # --- scripted-controller helpers -----------------------------------------------------------
    def _move(self, data, dest, gain=1.0):
        """The action that moves the commanded target toward ``dest``: ``gain`` × the gap from
        the tip (``target="tip"``, where the gain > 1 makes up for the weld's lag) or at most
        1 × the gap from the mocap (``target="mocap"``, an accumulating target: a gain > 1
        would overshoot)."""
        if self.scene.target == "mocap":
            gain = jnp.minimum(gain, 1.0)
        return jnp.clip(gain * (dest - self.command_base(data)) / self.scene.max_move, -1.0, 1.0)

    def _via(self, tip, dest, safe_z):
        """Toward ``dest``, over ``safe_z`` while far from it in xy."""
        far = jnp.linalg.norm(dest[:2] - tip[:2]) > 0.012
        low = tip[2] < safe_z - 0.02
        up = jnp.array([tip[0], tip[1], safe_z])
        above = jnp.array([dest[0], dest[1], safe_z])
        return jnp.where(far & low, up, jnp.where(far, above, dest))


# --- ChestPush --------------------------------------------------------------------------------
FRONT_HANDLE_Y = -0.02           # door-local y of the handle (URDF: 0, see the module docstring)
FRONT_HANDLE_Z = 0.04            # door-local z of the handle (table top + 0.09)
HANDLE_FRONT_X = -0.528          # tip x clear of the handle rods' ends (−0.55) by a finger
PUSH_SPEED = 0.04                # m per step, the fastest commanded push
SLIDE_DECEL = 6.0                # m/s², a lower bound of a sliding block's deceleration (μ g)
STEER_POS = 0.5                  # pusher lean (m) per m the block is off its line
STEER_VEL = 0.02                 # pusher lean (m) per m/s of the block's sideways drift
SAFE_Z = 0.21                    # tip z whose fingers pass over a block and under the handle


class ChestPush(ChestEnv):
    goal_size = 7
    num_subgoals = 3
    door_upper = 0.12
    door_axis = (0.0, 1.0, 0.0)
    door_origin = (0.105, 0.0, 0.0)
    keypoints = ((0.0, -0.07, 0.0), (0.0, 0.07, 0.0),
                 (0.045, FRONT_HANDLE_Y, FRONT_HANDLE_Z))
    with_width = False

    def chest_xml(self) -> str:
        h = FRONT_HANDLE_Y
        return self._chest_body(
            _box("chest_lid", (0.05, 0, 0.056), (0.055, 0.07, 0.005), WALL),
            _box("door", (0, 0, 0), (0.005, 0.07, 0.05), WALL, "0.3 0.3 0.3 1", 0.05)
            + _handle((0.005, h, FRONT_HANDLE_Z), (0.045, h, FRONT_HANDLE_Z)))

    def goal_for(self, chest_pos):
        c = self.centre(chest_pos)
        return self._goal(c, c + jnp.array([0.03, 0.0, 0.0]))

    def subgoals(self, state: State) -> jax.Array:
        """open → reach (tip 0.03 behind the block in x) → push into the chest (final)."""
        ag = state.obs["achieved_goal"]
        block, tip = ag[1:4], ag[4:7]
        behind = jnp.array([0.03, 0.0, 0.0])
        c = self.centre(state.info["chest_pos"])
        return jnp.stack([self._goal(block, tip), self._goal(block, block + behind),
                          self._goal(c, c + behind)])

    def scripted_action(self, state: State) -> jax.Array:
        """Solves ChestPush from the state alone. Door: with the fingers' +y side (fingers
        closed for a chest at y ≤ 0, open beyond, so that the push stays in the workspace) in
        front of the handle rod's −y side, then along −x next to it, push it along +y until the
        door latches. Block: closed fingers, axis-aligned pushes only (a pusher this narrow
        turns a block pushed diagonally): along y until the block faces the opening, then along
        −x into the chest; before each push the tip goes over the block to its back."""
        d = state.pipeline_state
        chest = state.info["chest_pos"]
        tip, width = self.tip_pos(d), self.finger_width(d)[0]
        q, _ = self.door(d)
        b = self.object_pos(d, "block")
        cy = chest[1]

        # -- door: the handle rod's -y side, pushed along +y
        hx = chest[0] + self.door_origin[0] + 0.027
        hy = cy + FRONT_HANDLE_Y + q
        hz = chest[2] + FRONT_HANDLE_Z - 0.012           # the finger's centre is 0.01 above the tip
        face = d.qpos[self._finger_qpos[0]] + 0.016      # tip → the left finger's +y surface
        contact_y = hy - HANDLE_R - face
        lag = contact_y - tip[1]                          # > 0: the finger is short of the handle
        beside = (jnp.abs(tip[0] - hx) < 0.01) & (jnp.abs(tip[2] - hz) < 0.012)
        engaged = beside & (lag > -0.01) & (lag < 0.025)
        lined_up = (jnp.abs(lag - 0.012) < 0.008) & (jnp.abs(tip[2] - hz) < 0.012)
        push_door = jnp.array([hx, tip[1] + 0.05, hz])
        front = jnp.array([jnp.maximum(tip[0], HANDLE_FRONT_X), contact_y - 0.012, hz])
        door_dest = jnp.where(engaged, push_door,
                              jnp.where(lined_up, front.at[0].set(hx), front))
        door_grip = jnp.where(cy > 0.0, 1.0, -1.0)

        # -- block: along y to face the opening, then along -x into the chest (a block that
        # drifts sideways while pushed along x is pushed on unless it drifts far)
        c = self.centre(chest)
        dy = cy - b[1]
        x_push = jnp.array([-1.0, 0.0])
        pushing_x = self._behind(tip, b, x_push)
        sideways = (jnp.abs(dy) > jnp.where(pushing_x, 0.03, 0.012)) & (b[0] > -0.57)
        u = jnp.where(sideways, jnp.array([0.0, jnp.sign(dy)]), x_push)
        dist = jnp.where(sideways, jnp.abs(dy), jnp.maximum(b[0] - c[0], 0.0))
        vel = d.qvel[self.free_joint("block")[1]:][:2]
        # along x the block is steered onto the chest's y (along y only its drift is damped)
        off_line = jnp.where(sideways, 0.0, b[1] - cy)
        block_dest, pushing = self._push_dest(tip, b, u, dist, vel, off_line)
        # leaving the door toward +y: first back off along +x, clear of the handle
        at_door = ((tip[0] < HANDLE_FRONT_X) & (tip[2] > SAFE_Z + 0.01)
                   & (jnp.abs(tip[1] - hy) < 0.07) & (block_dest[1] > tip[1]))
        block_dest = jnp.where(at_door, tip.at[0].set(HANDLE_FRONT_X + 0.01), block_dest)
        opened = q >= self.door_upper - 0.005
        dest = jnp.where(opened, block_dest, door_dest)
        grip = jnp.where(opened, -1.0, door_grip)
        gain = jnp.where((opened & pushing) | (~opened & engaged), 1.0, 1.5)
        return jnp.append(self._move(d, dest, gain), grip)

    @staticmethod
    def _pusher(u):
        """Contact distance, along the unit xy axis ``u``, of the closed-finger pusher (x
        half-size 0.008, y half-size 0.016) from the centre of a block it touches."""
        return scene.BLOCK_HALF + 0.008 * jnp.abs(u[0]) + 0.016 * jnp.abs(u[1])

    def _behind(self, tip, b, u):
        """Whether the tip is at the block's back for a push along ``u``."""
        off = self._pusher(u)
        rel = tip[:2] - b[:2]
        along, lateral = rel @ u, rel @ jnp.array([-u[1], u[0]])
        return ((along < -off + 0.012) & (along > -off - 0.015) & (jnp.abs(lateral) < 0.01)
                & (tip[2] < scene.BLOCK_Z + 0.012))

    def _push_dest(self, tip, b, u, dist, vel, off_line):
        """Tip destination that pushes the block at ``b`` by ``dist`` along the unit xy axis
        ``u`` with the closed fingers: to its back (over the block), then follow through;
        the pusher holds back once the block, moving at ``vel``, would slide the rest of the
        way on its own (deceleration ``SLIDE_DECEL``), and near the end pushes slowly.
        Steering (tuned by trial): the contact point leads the block toward its line — at
        μ = 1 between finger and block and between block and table, the finger's friction
        drags the block sideways more than the off-centre push turns it the other way — by
        ``off_line`` (m, the block's offset from its line along −``perp``), plus a small lean
        toward the side it drifts to. Returns the destination and whether it is a push."""
        perp = jnp.array([-u[1], u[0]])
        lateral = (tip[:2] - b[:2]) @ perp
        v = vel @ u
        coasting = jnp.maximum(v, 0.0) ** 2 / (2 * SLIDE_DECEL) >= dist
        speed = jnp.where(coasting, 0.0, jnp.clip(0.5 * dist, 0.003, PUSH_SPEED))
        lean = jnp.clip(STEER_POS * off_line + STEER_VEL * (vel @ perp), -0.007, 0.007)
        push = jnp.append(tip[:2] + u * speed + perp * (lean - lateral), scene.BLOCK_Z)
        pre = jnp.append(b[:2] - u * (self._pusher(u) + 0.008), scene.BLOCK_Z)
        pre = jnp.clip(pre, self._lo + 0.002, self._hi - 0.002)
        done = dist < 0.003
        behind = self._behind(tip, b, u)
        return jnp.where(behind, jnp.where(done, tip, push), self._via(tip, pre, SAFE_Z)), behind


# --- ChestPickAndPlace ------------------------------------------------------------------------
LID_HANDLE = ((0.045, 0.065, 0.0), (0.095, 0.065, 0.0))    # lid-local rod ends (URDF)


class ChestPickAndPlace(ChestEnv):
    goal_size = 8
    num_subgoals = 4
    door_upper = 0.10
    door_axis = (-1.0, 0.0, 0.0)
    door_origin = (0.05, 0.0, 0.057)
    keypoints = ((0.05, 0.07, 0.0), (0.05, -0.07, 0.0), LID_HANDLE[1])
    with_width = True

    def chest_xml(self) -> str:
        return self._chest_body(
            _box("chest_front", (0.10, 0, 0), (0.005, 0.07, 0.05), WALL),
            _box("lid", (0, 0, 0), (0.055, 0.07, 0.005), WALL, "0.3 0.3 0.3 1", 0.05)
            + _handle(*LID_HANDLE))

    def goal_for(self, chest_pos):
        return self._goal(self.centre(chest_pos), self.top(chest_pos), DROP_WIDTH)

    def subgoals(self, state: State) -> jax.Array:
        """open → pick (tip at the block, width 0.03) → above the chest (block and tip at the
        chest top) → drop (final: block at the centre, tip at the top, width 0.06)."""
        ag = state.obs["achieved_goal"]
        block, tip, width = ag[1:4], ag[4:7], ag[7]
        chest = state.info["chest_pos"]
        top = self.top(chest)
        return jnp.stack([self._goal(block, tip, width), self._goal(block, block, HOLD_WIDTH),
                          self._goal(top, top, HOLD_WIDTH),
                          self._goal(self.centre(chest), top, DROP_WIDTH)])

    def scripted_action(self, state: State) -> jax.Array:
        """Solves ChestPickAndPlace from the state alone: push the lid handle's tip along −x
        with the open left finger until the lid latches; fetch the block (above it, down,
        close); once held, lift it to z 0.3, carry it over the chest centre and open the
        fingers to 0.06 there: the block drops into the chest."""
        d = state.pipeline_state
        chest = state.info["chest_pos"]
        tip, width = self.tip_pos(d), self.finger_width(d)[0]
        q, _ = self.door(d)
        b = self.object_pos(d, "block")
        top = self.top(chest)

        # -- lid: push the handle's end with the +y finger (its centre 0.043 from the tip)
        end = chest + jnp.array(self.door_origin) + jnp.array(LID_HANDLE[1]) + q * self._axis
        fy = end[1] - (width / 2 + 0.008)
        fz = end[2] - 0.01
        contact_x = end[0] + HANDLE_R + 0.008
        lag = tip[0] - contact_x                          # > 0: the finger is short of the end
        aligned = (jnp.abs(tip[1] - fy) < 0.006) & (jnp.abs(tip[2] - fz) < 0.008)
        engaged = aligned & (lag > -0.004) & (lag < 0.02)
        push_lid = jnp.array([tip[0] - 0.03, fy, fz])
        pre_lid = jnp.array([jnp.maximum(contact_x + 0.012, tip[0]), fy, fz])
        pre_lid = jnp.where(aligned, pre_lid.at[0].set(contact_x + 0.012), pre_lid)
        lid_dest = jnp.where(engaged, push_lid, pre_lid)

        # -- block
        c_xy = top[:2]
        v_tip = d.qvel[self._gripper_qvel:self._gripper_qvel + 3]
        near = jnp.linalg.norm(tip - b) < 0.01
        held = (jnp.linalg.norm(tip - b) < 0.02) & (width < 0.036)
        # released over the chest (or falling / lying in it): stay at the top, fingers at 0.06
        in_chest = ((jnp.abs(b[0] - c_xy[0]) < 0.045) & (jnp.abs(b[1] - c_xy[1]) < 0.06)
                    & (b[2] < CHEST_TOP_Z + 0.02))
        at_top = ((jnp.linalg.norm(b[:2] - c_xy) < 0.008) & (b[2] > CHEST_TOP_Z - 0.015)
                  & (jnp.linalg.norm(tip - top) < 0.01) & (jnp.linalg.norm(v_tip) < 0.15))
        release = (held & at_top) | (in_chest & ~held)
        lift = jnp.where(tip[2] > CHEST_TOP_Z - 0.02, top,
                         jnp.array([tip[0], tip[1], CHEST_TOP_Z]))
        above_b = jnp.array([b[0], b[1], jnp.maximum(tip[2], 0.23)])
        fetch = jnp.where(jnp.linalg.norm(tip[:2] - b[:2]) > 0.008, above_b, b)
        block_dest = jnp.where(release, top, jnp.where(held, lift, fetch))
        block_grip = jnp.where(release, DROP_WIDTH / scene.FINGER_MAX - 1.0,
                               jnp.where(held | near, -1.0, 1.0))
        # carrying: slow down on the way in, so that the block arrives at rest
        gain = jnp.where(held, 0.6, 1.5)

        opened = q >= self.door_upper - 0.005
        dest = jnp.where(opened, block_dest, lid_dest)
        grip = jnp.where(opened, block_grip, 1.0)
        gain = jnp.where(opened, gain, 1.0)
        return jnp.append(self._move(d, dest, gain), grip)


register("chest_push", ChestPush, ChestPushConfig)
register("chest_pick_and_place", ChestPickAndPlace, ChestPickAndPlaceConfig)

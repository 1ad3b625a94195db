"""The GAM hook scenes in MJX (thesis 6.4.1, Fig. 6.4–6.5; original-code-notes.md, "GAM").

Hooks C, C+ and S are unions of box geoms with the authors' half-sizes, offsets and masses
(0.02 kg main bar, 0.01 kg every other part), one free body each, lying on the shared table of
:mod:`envs_mjx.gripper.scene` next to its floating parallel-jaw gripper. Tasks "2C", "3C", "4C", "3C+"
and "3S" (thesis 6.4.1). Pure, vmappable functions on ``mjx.Data``:

* :meth:`HookScene.keypoints`: the world keypoints of every hook (thesis 6.3.3 "State");
* :meth:`HookScene.generate`: ``key → settled mjx.Data``, a dropped pile of hooks (6.4.1);
* :meth:`HookScene.grasp`: the open gripper put at a pose, fingers closed (a recorded TAG);
* :meth:`HookScene.lift`: the straight lift after the episode and its label (6.3.3).

Deviations and choices:

* **Geometry**: what the notes leave open is read as follows: the C+ arms stay at x = ±0.043 (C's),
  its end bars point inwards (x 0.02…0.05, flush with the arm tops); the S end bars sit at x = 0 and
  its arms pair the signs, (+0.018, +0.032) and (−0.018, −0.032), so the shape is an S, not a closed
  8; every part is 0.014 m thick. Keypoints follow the notes: C 3, C+ 5, S 4 (no centre point for
  S); the hook state's quaternion is that of the main bar's centre, the hook body origin.
* **Frame and gripper**: the gripper and table are :func:`envs_mjx.gripper.scene.scene_xml`'s, unchanged
  (the Kuka arm of the original is replaced by the mocap-welded gripper, as in chapter 4/5 tasks).
  The weld holds the full pose, so ``mocap_quat`` orients the gripper: identity is a top-down grasp
  closing along world y. The GAM workspace centre is the table centre (−0.52, 0, 0.16), so the
  notes' xy ∈ [−0.15, 0.15]² is relative to it. As in the shared scene the fingers (capsules, not
  the original pads) touch objects only, not the table, and the palm touches nothing.
* **Scene generation**: the thesis randomises the hook orientations "one by one to form a tangled
  state" and drops them together from 0.1 m over the workspace centre; how overlaps were resolved is
  not stated. Here each hook gets a uniform random orientation and an xy offset within
  ±``xy_jitter`` = 0.02 m of the centre, and is placed, one by one, at the lowest of a ladder of
  heights (the first hook's centre 0.1 m above the table, then ``place_dz`` = 0.01 m apart) where it
  keeps 2 mm (``PLACE_GAP``) from the hooks already placed (checked with the physics' own
  collision, so parts may nest inside other hooks' openings). The stack then falls together for ``settle_steps`` = 500 physics
  steps (2 s); :meth:`HookScene.settled` flags the few scenes still moving (CPU, two seeds × 32 "3C"
  scenes: 31 and 32 settled, 30 and 31 with hooks in contact). No GraspNet, point clouds or TAG
  scores here.
* **Options** (:class:`HookConfig`), chosen for MJX speed: timestep 0.004 s (as the shared scene;
  0.002 s gave no smaller penetrations), 8 solver / 8 line-search iterations (4 solver iterations
  left about 1 scene in 8 creeping after 2 s), pyramidal cones, condim 3. Hook contacts use solref
  (0.01, 1) instead of MuJoCo's (0.02, 1): the transient penetrations of the 0.014 m thick parts at
  impact shrink (8 "4C" drops: deepest 9.6 → 5.7 mm; up to 9 mm in some "3S" drops), < 0.5 mm at
  rest. Box–box pairs are the costly ones (MJX's box–box always yields 4 contacts); parts of one
  hook never collide (one body), the fingers touch hooks only, the palm nothing. MJX's
  ``max_contact_points`` keeps the deepest 4 per hook box + 24 contacts (60 for "3C", 84 for
  "3C+"/"3S", of 180–420 candidates; at most 76 were active in any step of the uncapped drops
  tried), which makes a CPU step 1.4× ("3C") to 2× ("3S") cheaper. ``max_geom_pairs``
  (bounding-sphere culling) is not used: elongated parts make it unsafe.
* **Physics implementation** (``HookConfig.impl``, as the gripper tasks'
  :attr:`envs_mjx.gripper.scene.SceneConfig.impl`): MJX-JAX or MuJoCo Warp. MuJoCo Warp does not
  read ``max_contact_points``: it keeps every contact, as MuJoCo does, in one pool for all worlds
  of a physics call, sized when the data is made (``HookConfig.worlds`` ×
  :func:`~envs_mjx.gripper.scene.physics_capacity`); the contact readers pick this world's
  entries by :func:`world_index`. MuJoCo Warp reports a pair only within its margin (0), MJX-JAX
  every candidate pair at its distance: the placement check collides, under Warp, a copy of the
  model with margin ``2 · PLACE_GAP``, so both report every pair nearer than ``PLACE_GAP``.
* **Lift test**: straight up ``lift_height`` = 0.15 m (thesis 6.3.3; the notes allow 0.10–0.15) over
  ``lift_steps`` = 100 (0.4 s), then ``hold_steps`` = 50 with the gripper still, so hooks that are
  merely disturbed fall back. Success: the grasped hook's centre rose by more than half the lift
  (else *dropped*) and no other hook's centre rose by more than ``carry_threshold`` = 0.02 m (else
  *carried*: other hooks came along). The thresholds are ours; the thesis only says "lifted up
  alone".
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from envs_mjx.gripper import scene
from envs_mjx.gripper.scene import FINGER, FINGER_MAX, OBJECT, STATIC, TABLE_Z

CENTRE = (-0.52, 0.0, TABLE_Z)          # workspace centre on the table top
_BAR = (0.05, 0.007, 0.007)
_ARM = (0.007, 0.007, 0.025)

# hook kind -> parts ((half-sizes), (position), mass), the main bar first
HOOK_PARTS = {
    "C": ((_BAR, (0.0, 0.0, 0.0), 0.02),
          (_ARM, (0.043, 0.0, 0.018), 0.01), (_ARM, (-0.043, 0.0, 0.018), 0.01)),
    "C+": ((_BAR, (0.0, 0.0, 0.0), 0.02),
           ((0.007, 0.007, 0.03), (0.043, 0.0, 0.023), 0.01),
           ((0.007, 0.007, 0.03), (-0.043, 0.0, 0.023), 0.01),
           ((0.015, 0.007, 0.007), (0.035, 0.0, 0.046), 0.01),
           ((0.015, 0.007, 0.007), (-0.035, 0.0, 0.046), 0.01)),
    "S": (((0.025, 0.007, 0.007), (0.0, 0.0, 0.0), 0.02),
          (_ARM, (0.018, 0.0, 0.032), 0.01), (_ARM, (-0.018, 0.0, -0.032), 0.01),
          ((0.025, 0.007, 0.007), (0.0, 0.0, 0.064), 0.01),
          ((0.025, 0.007, 0.007), (0.0, 0.0, -0.064), 0.01)),
}
# hook kind -> keypoints in the hook frame (Fig. 6.4: the inner faces of the arms / end bars)
KEYPOINTS = {
    "C": ((0.0, 0.0, 0.0), (0.036, 0.0, 0.018), (-0.036, 0.0, 0.018)),
    "C+": ((0.0, 0.0, 0.0), (0.036, 0.0, 0.018), (-0.036, 0.0, 0.018),
           (0.02, 0.0, 0.046), (-0.02, 0.0, 0.046)),
    "S": ((0.011, 0.0, 0.032), (-0.011, 0.0, -0.032), (0.0, 0.0, 0.057), (0.0, 0.0, -0.057)),
}
TASKS = {"2C": ("C", 2), "3C": ("C", 3), "4C": ("C", 4), "3C+": ("C+", 3), "3S": ("S", 3)}
HOOK_COLORS = ("0.9 0.9 0.9 1", "0.2 0.7 0.3 1", "0.9 0.5 0.1 1", "0.2 0.4 0.9 1")
PLACE_GAP = 0.002                       # a placed hook keeps this distance (m) from the others


@jax.custom_batching.custom_vmap
def world_index(x: jax.Array) -> jax.Array:
    """() int32: the index of this world among the worlds of the ``jax.vmap`` levels over which
    ``x`` is batched, flattened outer-major as MuJoCo Warp flattens a nested vmap's batch into its
    worlds (``contact.worldid``); 0 outside any vmap. ``x``: a per-world leaf of the data that the
    physics call returned (e.g. ``qpos``), so that its batched levels are the call's."""
    del x
    return jnp.zeros((), jnp.int32)


@world_index.def_vmap
def _world_index_vmap(axis_size, in_batched, x):
    del in_batched                      # the rule runs only where x, the one argument, is batched
    return world_index(x[0]) * axis_size + jnp.arange(axis_size, dtype=jnp.int32), True


@dataclasses.dataclass(frozen=True)
class HookConfig:
    """Physics and scene-generation settings of the hook tasks (see the module docstring); the
    physics implementation and MuJoCo Warp's batch size as
    :class:`envs_mjx.gripper.scene.SceneConfig`'s."""

    task: str = "3C"
    """one of ``TASKS``"""
    timestep: float = 0.004
    """physics timestep (s)"""
    iterations: int = 8
    """constraint solver iterations (4 leaves some piles creeping; 8 costs ~5 % more on CPU)"""
    ls_iterations: int = 8
    """line-search iterations"""
    solref: tuple[float, float] = (0.01, 1.0)
    """contact solref of the hook geoms (time constant, damping ratio)"""
    max_contact_points: int = 0
    """contacts kept per step (the deepest); 0: 4 per hook box + 24, −1: all"""
    drop_height: float = 0.1
    """height of the first hook's centre above the table (m), thesis 6.4.1"""
    xy_jitter: float = 0.02
    """hooks dropped within ± this of the workspace centre (m)"""
    place_dz: float = 0.01
    """spacing of the candidate drop heights (m)"""
    place_candidates: int = 32
    """candidate drop heights per hook"""
    settle_steps: int = 500
    """physics steps after the drop (2 s; a few tangled S/C+ scenes need ~1.9 s)"""
    settle_tol: float = 0.2
    """largest hook |qvel| entry of a settled scene (m/s, rad/s)"""
    close_steps: int = 50
    """physics steps to close the fingers on a grasp"""
    lift_height: float = 0.15
    """straight lift after the episode (m), thesis 6.3.3"""
    lift_steps: int = 100
    """physics steps of the lift"""
    hold_steps: int = 50
    """physics steps with the gripper still after the lift"""
    carry_threshold: float = 0.02
    """rise of another hook's centre (m) that counts as brought along"""
    impl: str = "jax"
    """physics implementation: ``jax`` (MJX-JAX, any device), ``warp`` (MuJoCo Warp through MJX)
    or ``auto`` (:func:`envs_mjx.gripper.scene.resolve_impl`: warp on a CUDA device when warp-lang
    imports, else jax), resolved when the :class:`HookScene` is built (``HookScene.impl``); jax
    by default, as :class:`~envs_mjx.gripper.scene.SceneConfig`, since warp needs ``worlds``
    sized for the batch"""
    worlds: int = 1
    """(warp) worlds in the largest batch one physics call steps, every vmapped axis flattened
    (e.g. scenes × placement candidates in :meth:`HookScene.drop_qpos`): MuJoCo Warp's contact
    pool is this × :func:`envs_mjx.gripper.scene.physics_capacity`'s contacts of one world"""


def hook_xml(name: str, kind: str, pos=(0.0, 0.0, 0.0), color: str = HOOK_COLORS[0],
             solref=(0.02, 1.0)) -> str:
    """A free hook body: one box geom per part, colliding with the table, objects and fingers."""
    x, y, z = pos
    geoms = "".join(
        f'<geom name="{name}_{i}" type="box" size="{h[0]} {h[1]} {h[2]}" '
        f'pos="{p[0]} {p[1]} {p[2]}" mass="{m}" rgba="{color}" contype="{OBJECT}" '
        f'conaffinity="{STATIC | OBJECT | FINGER}" solref="{solref[0]} {solref[1]}"/>'
        for i, (h, p, m) in enumerate(HOOK_PARTS[kind]))
    return f'<body name="{name}" pos="{x} {y} {z}"><freejoint name="{name}"/>{geoms}</body>'


def random_quat(key: jax.Array) -> jax.Array:
    """A uniformly random unit quaternion (w, x, y, z)."""
    q = jax.random.normal(key, (4,))
    return q / jnp.linalg.norm(q)


@struct.dataclass
class LiftResult:
    """Outcome of :meth:`HookScene.lift` (thesis 6.3.3)."""

    success: jax.Array      # the grasped hook came up alone
    dropped: jax.Array      # the grasped hook did not come up
    carried: jax.Array      # another hook came up with it
    rise: jax.Array         # (n_hooks,) rise of each hook's centre (m)
    data: mjx.Data          # the state after the lift


class HookScene:
    """A hook task's model and its pure functions (see the module docstring). ``impl`` is the
    resolved physics implementation; under ``warp`` ``sys`` is MuJoCo Warp's model, its data
    (:meth:`make_data`) holds ``naconmax`` contacts for ``cfg.worlds`` worlds and ``njmax``
    constraint rows per world, and :meth:`physics_overflow` tells a world that ran out of room."""

    def __init__(self, cfg: HookConfig = HookConfig()):
        self.cfg = cfg
        self.kind, self.n_hooks = TASKS[cfg.task]
        self.names = tuple(f"hook{i}" for i in range(self.n_hooks))
        objects = "".join(hook_xml(n, self.kind, (CENTRE[0] + 0.2 * i, 0.3, 0.3),
                                   HOOK_COLORS[i], cfg.solref) for i, n in enumerate(self.names))
        cap = cfg.max_contact_points or 4 * self.n_hooks * len(HOOK_PARTS[self.kind]) + 24
        extra = (f'<custom><numeric name="max_contact_points" data="{cap}"/></custom>'
                 if cap > 0 else "")
        sc = scene.SceneConfig(timestep=cfg.timestep, iterations=cfg.iterations,
                               ls_iterations=cfg.ls_iterations)
        self.xml = scene.scene_xml(objects, sc, extra)
        self.mj_model = m = mujoco.MjModel.from_xml_string(self.xml)
        self.impl = scene.resolve_impl(cfg.impl)
        if self.impl == "warp":
            self.sys = self._warp_model(m)
            gap = mujoco.MjModel.from_xml_string(self.xml)
            gap.geom_margin[:] = 2 * PLACE_GAP
            self._gap_sys = self._warp_model(gap)
        else:
            self.sys = self._gap_sys = mjx.put_model(m)
        contacts, rows = scene.physics_capacity(m)
        #: MuJoCo Warp's contact room for a whole call's batch, and constraint rows per world
        self.naconmax, self.njmax = contacts * max(1, cfg.worlds), rows
        self.gripper_qpos = int(m.jnt_qposadr[m.joint("gripper").id])
        self.gripper_qvel = int(m.jnt_dofadr[m.joint("gripper").id])
        self.finger_qpos = np.array([m.jnt_qposadr[m.joint(f).id]
                                     for f in ("finger_l", "finger_r")])
        self.hook_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.names])
        self.hook_qvel = np.array([m.jnt_dofadr[m.joint(n).id] for n in self.names])
        self.hook_body = np.array([m.body(n).id for n in self.names])
        self.local_keypoints = jnp.array(KEYPOINTS[self.kind])
        self.park = jnp.array([CENTRE[0], CENTRE[1], CENTRE[2] + 0.6])  # gripper out of the way

    @staticmethod
    def _warp_model(m: mujoco.MjModel) -> mjx.Model:
        """MuJoCo Warp's model of ``m``, printing only capacity overflows."""
        sys = mjx.put_model(m, impl="warp")
        opt = sys.opt
        return sys.replace(opt=opt.replace(_impl=opt._impl.replace(
            warn_overflow=scene.WARP_CAPACITY_OVERFLOWS)))

    def make_data(self) -> mjx.Data:
        """A fresh ``mjx.Data`` of this scene's physics implementation (warp: sized for
        ``cfg.worlds`` worlds)."""
        if self.impl == "warp":
            return mjx.make_data(self.mj_model, impl="warp", naconmax=self.naconmax,
                                 njmax=self.njmax)
        return mjx.make_data(self.sys)

    def contacts(self, data: mjx.Data) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(geom1, geom2, dist) of the contacts of ``data`` (after a step, forward or collision);
        under warp the pool's slots of other worlds and the unused ones have dist +inf."""
        if self.impl == "warp":
            i = data._impl
            mine = (jnp.arange(i.contact__dist.shape[0]) < i.nacon[0]) \
                & (i.contact__worldid == world_index(data.qpos))
            return i.contact__geom[:, 0], i.contact__geom[:, 1], \
                jnp.where(mine, i.contact__dist, jnp.inf)
        c = data._impl.contact
        return c.geom1, c.geom2, c.dist

    def physics_overflow(self, data: mjx.Data) -> jax.Array:
        """Bool scalar: MuJoCo Warp ran out of room in this world since its data was made
        (contacts, candidate pairs or constraint rows dropped: its ``overflow`` bitmask, which a
        step sets and which only grows until the next :meth:`make_data`), or the last call found
        more contacts than the pool holds (``nacon`` > ``naconmax``: a forward or collision call
        sets no bit; every world of the call counts); always False under MJX-JAX."""
        if self.impl != "warp":
            return jnp.bool_(False)
        i = data._impl
        return ((i.overflow & scene.WARP_CAPACITY_OVERFLOWS) != 0) | (i.nacon[0] > i.naconmax)

    # --- state readers -------------------------------------------------------------------------
    def keypoints(self, data: mjx.Data) -> jax.Array:
        """(n_hooks, K, 3) world keypoints of every hook."""
        pos, mat = data.xpos[self.hook_body], data.xmat[self.hook_body]
        return pos[:, None] + jnp.einsum("hij,kj->hki", mat, self.local_keypoints)

    def hook_pos(self, data: mjx.Data) -> jax.Array:
        """(n_hooks, 3) hook centres (the main bar's centre)."""
        return data.qpos[self.hook_qpos[:, None] + np.arange(3)]

    def hook_quat(self, data: mjx.Data) -> jax.Array:
        """(n_hooks, 4) hook orientations."""
        return data.qpos[self.hook_qpos[:, None] + np.arange(3, 7)]

    def hook_speed(self, data: mjx.Data) -> jax.Array:
        """(n_hooks,) largest |qvel| entry of each hook (m/s or rad/s)."""
        return jnp.max(jnp.abs(data.qvel[self.hook_qvel[:, None] + np.arange(6)]), axis=-1)

    def settled(self, data: mjx.Data) -> jax.Array:
        """Whether every hook is still (max |qvel| entry < ``settle_tol``)."""
        return jnp.max(self.hook_speed(data)) < self.cfg.settle_tol

    def penetration(self, data: mjx.Data) -> jax.Array:
        """Deepest penetration (m, ≥ 0) among the contacts of ``data`` (after a step/forward)."""
        return jnp.maximum(-jnp.min(self.contacts(data)[2]), 0.0)

    # --- building states -----------------------------------------------------------------------
    def make_state(self, qpos: jax.Array, tip=None, quat=None, fingers=FINGER_MAX) -> mjx.Data:
        """A resting ``mjx.Data`` at ``qpos`` with the gripper welded at (tip, quat) — parked above
        the table by default — and the finger targets at ``fingers``."""
        tip = self.park if tip is None else jnp.asarray(tip, jnp.float32)
        quat = jnp.array([1.0, 0, 0, 0]) if quat is None else jnp.asarray(quat, jnp.float32)
        g = self.gripper_qpos
        qpos = qpos.at[g:g + 3].set(tip).at[g + 3:g + 7].set(quat)
        d = self.make_data()
        d = d.replace(qpos=qpos, mocap_pos=d.mocap_pos.at[0].set(tip),
                      mocap_quat=d.mocap_quat.at[0].set(quat),
                      ctrl=jnp.full(self.mj_model.nu, fingers))
        return mjx.forward(self.sys, d)

    def set_hooks(self, qpos: jax.Array, pos: jax.Array, quat: jax.Array) -> jax.Array:
        """``qpos`` with hook i at ``pos[i]``, ``quat[i]``."""
        qpos = qpos.at[self.hook_qpos[:, None] + np.arange(3)].set(pos)
        return qpos.at[self.hook_qpos[:, None] + np.arange(3, 7)].set(quat)

    def steps(self, data: mjx.Data, n: int) -> mjx.Data:
        return jax.lax.fori_loop(0, n, lambda _, d: mjx.step(self.sys, d), data)

    def _hook_gap(self, data: mjx.Data, i: int) -> jax.Array:
        """Smallest contact distance between hook i and the other hooks (collision only; under
        warp at least the placement model's margin, 2 · ``PLACE_GAP``, or +inf, when no pair is
        nearer)."""
        if self.impl == "warp":
            from mujoco.mjx.warp import collision_driver
            d = collision_driver.collision(self._gap_sys, mjx.kinematics(self._gap_sys, data))
        else:
            d = mjx.collision(self.sys, mjx.kinematics(self.sys, data))
        geom1, geom2, dist = self.contacts(d)
        body = jnp.asarray(self.mj_model.geom_bodyid)
        b1, b2 = body[geom1], body[geom2]
        hooks = jnp.asarray(self.hook_body)
        is_hook = lambda b: jnp.any(b[:, None] == hooks, axis=-1)
        mine = ((b1 == hooks[i]) & is_hook(b2)) | ((b2 == hooks[i]) & is_hook(b1))
        return jnp.min(jnp.where(mine, dist, jnp.inf))

    def drop_qpos(self, key: jax.Array) -> jax.Array:
        """Random orientations, small xy offsets; each hook at the lowest free candidate height."""
        cfg = self.cfg
        k_quat, k_xy = jax.random.split(key)
        quat = jax.vmap(random_quat)(jax.random.split(k_quat, self.n_hooks))
        xy = jnp.array(CENTRE[:2]) + jax.random.uniform(
            k_xy, (self.n_hooks, 2), minval=-cfg.xy_jitter, maxval=cfg.xy_jitter)
        # unplaced hooks wait far apart, high above the table
        far = jnp.array([[CENTRE[0] + 0.3 * (i + 1), 0.5, 1.0] for i in range(self.n_hooks)])
        qpos = self.set_hooks(jnp.asarray(self.mj_model.qpos0), far, quat)
        d0 = self.make_data()
        heights = TABLE_Z + cfg.drop_height + cfg.place_dz * jnp.arange(cfg.place_candidates)
        for i in range(self.n_hooks):
            a = self.hook_qpos[i]
            cand = jax.vmap(lambda z, a=a, i=i: qpos.at[a:a + 3].set(
                jnp.array([xy[i, 0], xy[i, 1], z])))(heights)
            gap = jax.vmap(lambda q, i=i: self._hook_gap(d0.replace(qpos=q), i))(cand)
            free = gap > PLACE_GAP
            k = jnp.where(jnp.any(free), jnp.argmax(free), cfg.place_candidates - 1)
            qpos = cand[k]
        return qpos

    def generate(self, key: jax.Array) -> mjx.Data:
        """``key → settled mjx.Data``: the hooks dropped together and stepped ``settle_steps``
        times, the gripper parked above, fingers open (thesis 6.4.1)."""
        return self.steps(self.make_state(self.drop_qpos(key)), self.cfg.settle_steps)

    def batch_generator(self, n: int):
        """A jitted ``key → n settled scenes`` (one vmapped program)."""
        return jax.jit(lambda key: jax.vmap(self.generate)(jax.random.split(key, n)))

    def grasp(self, data: mjx.Data, tip: jax.Array, quat: jax.Array) -> mjx.Data:
        """The open gripper put at (tip, quat) in ``data``'s scene (velocities zeroed), then
        ``close_steps`` physics steps with the fingers closing (a recorded grasp, thesis 6.4.1).
        The pose is not checked for collisions: a TAG generator proposes free ones."""
        d = self.make_state(data.qpos, tip, quat).replace(qvel=jnp.zeros_like(data.qvel))
        d = d.replace(qpos=d.qpos.at[self.finger_qpos].set(FINGER_MAX),
                      ctrl=jnp.zeros(self.mj_model.nu))
        return self.steps(d, self.cfg.close_steps)

    def lift(self, data: mjx.Data, hook: jax.Array) -> LiftResult:
        """The straight lift of the grasped ``hook`` and its label (thesis 6.3.3)."""
        cfg = self.cfg
        start = data.mocap_pos[0]
        z0 = self.hook_pos(data)[:, 2]

        def up(i, d):
            frac = jnp.minimum((i + 1.0) / cfg.lift_steps, 1.0)
            target = start + jnp.array([0.0, 0.0, cfg.lift_height]) * frac
            return mjx.step(self.sys, d.replace(mocap_pos=d.mocap_pos.at[0].set(target)))

        d = jax.lax.fori_loop(0, cfg.lift_steps + cfg.hold_steps, up, data)
        rise = self.hook_pos(d)[:, 2] - z0
        others = jnp.arange(self.n_hooks) != hook
        dropped = rise[hook] < 0.5 * cfg.lift_height
        carried = jnp.any(others & (rise > cfg.carry_threshold))
        return LiftResult(success=~dropped & ~carried, dropped=dropped, carried=carried,
                          rise=rise, data=d)

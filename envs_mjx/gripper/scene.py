"""The MJX gripper scene shared by the manipulation tasks (thesis 4.3; original-code-notes.md).

A table top, a floating parallel-jaw gripper and the task's objects, in the authors' frame
(table top z = 0.16, 0.03 m blocks resting at z = 0.175, gripper start (−0.52, 0, 0.25),
workspace x ∈ [−0.67, −0.37], y ∈ [−0.20, 0.20], z ∈ [0.175, 0.55]). The Kuka arm of the
original is replaced by what the policy actually commands: a Cartesian displacement of the
gripper tip and a finger width.

* **Gripper**: a free body welded to a mocap body (Fetch-style). Each control step the mocap
  target is ``a[:3] · max_move`` from the mocap itself (``SceneConfig.target="mocap"``: the
  commanded target accumulates, as the authors' Kuka target and Fetch's mocap do; the A2
  tasks) or from the measured tip (``"tip"``), clipped to the workspace, reached
  by linear interpolation over the substeps (no impulse on a held block). Two slide fingers
  under position control (kp 300, ``finger_kp``): the target pad distance from the centre is
  ``(a[3] + 1) / 2 · 0.035``, so the finger width (pad to pad) lies in [0, 0.07] and reads
  0.03 when a block is held. The gripper's origin is the grasp centre ("tip"). A finger's
  inner face (its pad) lies at its joint's value from the centre, whatever its shape.
* **Geoms chosen for MJX speed**: the table is a plane (plane–box is the cheapest box
  contact), fingers are capsules (capsule–box, not the costly box–box; one per finger, two
  with ``finger_pad_dx``) unless ``finger_shape="box"`` asks for the authors' finger boxes,
  blocks stay boxes (flat faces for stacking). contype/conaffinity
  bits keep the candidate pairs to the ones that matter: 1 static (table, chest walls), 2
  movable objects, 4 fingers; fingers touch objects only (the workspace floor keeps them off
  the table), the gripper body touches nothing.
* **Options**: timestep 0.004 s × 10 substeps = 0.04 s per control step, Fetch's control
  period (0.002 × 20); 0.004 s holds grasps and stacks as well as 0.002 s (DESIGN.md) at half
  the physics cost. 5 substeps (0.02 s) were tried: at ``max_move`` 0.05 m the weld cannot follow
  2.5 m/s (the tip covered 0.029 m per full step) and a held block is shaken; at 0.04 s the tip
  covers ≈ 0.036 m per full step. Pyramidal cones, condim 3, friction 1, 4 solver / 8
  line-search iterations, dense Jacobian, Euler with eulerdamp, frictionloss and contact
  override off. The authors' PyBullet setting (0.002 × 20 × 5 = 0.2 s per step, a Kuka arm
  in the loop) is not reproduced: a mocap gripper needs no arm settling time, and 5× the
  substeps would cost 5× the physics. Moves are therefore 5× faster than theirs (up to 0.05 m
  per 0.04 s against per 0.2 s), which a grasp's friction must also bear.

:class:`GripperEnv` is the base of every task: it builds the model from the task's MJCF
snippet, steps the physics, and reads the gripper and object states the observations need.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs_mjx.gripper import fixed_solver
from envs_mjx.core import GoalEnv, State

TABLE_Z = 0.16
BLOCK_HALF = 0.015
BLOCK_Z = TABLE_Z + BLOCK_HALF          # 0.175, a block resting on the table
GRIPPER_START = (-0.52, 0.0, 0.25)
WORKSPACE_LO = (-0.67, -0.20, BLOCK_Z)
WORKSPACE_HI = (-0.37, 0.20, 0.55)
FINGER_MAX = 0.035                      # pad distance from the centre when fully open
FINGER_RADIUS = 0.008
#: half sizes (x, y, z) of the authors' finger box (``iiwa14_parallel_jaw.urdf``, v1.2, links
#: ``iiwa_gripper_finger{1,2}``: collision ``<box size="0.025, 0.01, 0.08"/>``, full sizes; y is
#: the closing axis), for ``SceneConfig.finger_shape="box"``
FINGER_BOX_HALF = (0.0125, 0.005, 0.04)
#: the finger box's centre above the tip (m): the URDF puts the finger link (the box's centre)
#: 0.055 + 0.04 = 0.095 below ``iiwa_link_7`` and the tip 0.12 below it, so the box reaches
#: 0.015 below the tip (a resting block's bottom when the tip is at its centre) and 0.065 above
FINGER_BOX_Z = 0.025
COLORS = ("0.2 0.3 0.9 1", "0.2 0.8 0.3 1", "0.9 0.2 0.2 1", "0.9 0.8 0.2 1")

# contype / conaffinity bits: static, movable objects, fingers
STATIC, OBJECT, FINGER = 1, 2, 4

SOLVER_LOOPS = ("while", "fixed")
FINGER_SHAPES = ("capsule", "box")
#: SceneConfig.jacobian -> MuJoCo's opt.jacobian
JACOBIANS = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
             "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}
TARGETS = ("mocap", "tip")
IMPLS = ("jax", "warp", "auto")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Physics settings shared by the gripper tasks (see the module docstring)."""

    timestep: float = 0.004
    """physics timestep (s)"""
    substeps: int = 10
    """physics steps per control step"""
    max_move: float = 0.05
    """largest tip displacement per control step (m), the authors' a[:3] · 0.05"""
    iterations: int = 4
    """constraint solver iterations"""
    ls_iterations: int = 8
    """line-search iterations"""
    block_mass: float = 0.05
    """kg per block. The authors' ``block.urdf`` has 2 kg, squeezed by 50 N position motors
    per finger (``kuka.py`` ``move_finger``: ``forces`` 50, any target inside the block) at
    friction 1: 100 N of friction for 19.6 N of weight. Our fingers squeeze at most
    ``finger_kp`` × 0.015 = 4.5 N: a 2 kg block does not come up at all. Fingers stiff and
    force-limited like theirs (``finger_kp`` 25000, ``finger_force`` 50, ``finger_armature`` 0.6,
    ``finger_damping`` 150) lift it but, at our 5× faster moves, it slips 7–13 mm in a 0.18 m
    lift, and a grasp 1–1.5 cm off its centre turns it 5–24° even with the wide pads
    (docs/ab_physics.md). 0.05 kg is held with 9 N of friction for 0.5 N of weight"""
    block_inertia_scaling: float = 1.0
    """a block's inertia as a multiple of the solid cube's (mass · 0.03² / 6), the URDF's
    ``<inertia_scaling>``: the A2 tasks use 3 (:data:`A2_SCENE`)"""
    target: str = "tip"
    """what a control step's mocap target is built from (:meth:`GripperEnv.command_base`; the
    A2 tasks use ``mocap``, :data:`A2_SCENE`): ``mocap`` — the mocap's own position
    + a[:3]·max_move, the commanded target accumulating as the authors' Kuka
    (``kuka.py`` ``apply_action``: ``end_effector_target += a[:3] * 0.05``) and gym's Fetch
    (``mocap_set_action``) do; ``tip`` — the measured tip + a[:3]·max_move, which re-bases the
    target on a tip that hangs below the mocap by the weld's sag, so a zero action sinks the
    gripper every step (0.084 mm, 4.2 mm an episode: ``tests/test_blocks.py``)"""
    max_lead: float = 0.05
    """``target="mocap"``: the mocap is kept within this distance (m, per axis) of the tip, so
    that a blocked gripper (a block against a wall) pushes with a bounded weld force as the
    Kuka's torque-limited joints do, instead of the mocap running away up to the workspace
    bounds; the weld's sag (≈ 0.1 mm) and its lag in a full-speed move (≈ 0.02 m) pass"""
    unroll: bool = False
    """unroll the substep loop (fewer device-side loop iterations, a larger program)"""
    finger_kp: float = 300.0
    """finger position-actuator gain (N/m): the squeeze of a block is kp × (block face − target)"""
    finger_force: float = 0.0
    """largest squeeze (N) of each finger's actuator, 0: unlimited (kp × error)"""
    finger_armature: float = 0.001
    """armature (kg) of each finger's slide joint"""
    finger_damping: float = 5.0
    """damping (N·s/m) of each finger's slide joint"""
    finger_max: float = FINGER_MAX
    """pad distance from the centre when fully open (m); the finger width lies in
    [0, 2 · finger_max]. The UOF stacking tasks use 0.05 (thesis 5.3.2: width in [0, 0.1])"""
    finger_pad_dx: float = 0.0
    """0: each finger is one vertical capsule; > 0: two, at x = ±finger_pad_dx, a pad wide
    along x like the authors' box fingers (the A2 tasks: 0.0125, :data:`A2_SCENE`; one capsule
    lets a block grasped 1.25 cm off its centre turn ≈ 11° and one at 1.5 cm, where the capsule
    meets its edge, flip out: ``tests/test_blocks.py``; two cost ≈ 17 % more CPU physics,
    ``bench/finger_geometry.py``). GAM's contact
    reads (``hook_manip.finger_geoms``) and grasp checks (``mjxa2/gam/grasp_sampler.py``) assume one.
    Capsule fingers only: with ``finger_shape="box"`` it must be 0"""
    finger_shape: str = "capsule"
    """``capsule``: each finger one vertical capsule (radius 0.008, half-length 0.015, centre
    0.01 above the tip), or two with ``finger_pad_dx``. ``box``: each finger one box of the
    authors' size, 0.025 (x) × 0.01 (y, the closing axis) × 0.08 (z) m full sizes
    (:data:`FINGER_BOX_HALF`, ``iiwa14_parallel_jaw.urdf``), placed so that its inner face lies
    where the capsule's surface was — the box's centre 0.005 m outward of the joint's value, so
    that each finger's ``(a[3] + 1) / 2 · finger_max`` is still its pad's distance from the
    centre and the finger width is pad to pad — with its centre 0.025 m above the tip as in the
    URDF (:data:`FINGER_BOX_Z`: from 0.015 m below the tip to 0.065 m above it); mass 0.02 kg,
    contype / conaffinity and friction as the capsule's. A finger on a block is then a box–box
    contact (at most 4 contacts per pair in MJX-JAX and in MuJoCo Warp's default convex
    multi-contact; :func:`physics_capacity` counts 8; the cost: ``bench/finger_geometry.py``).
    GAM's grasp checks (``mjxa2/gam/grasp_sampler.py``) assume the capsule"""
    solver_loop: str = "while"
    """``while``: MJX's solver loop (data-dependent, its predicate read on the host each iteration
    on a GPU); ``fixed``: the same iterations as a loop of known trip count, the same result
    (:mod:`envs_mjx.gripper.fixed_solver`; an experiment for the latency-bound loop, not yet timed on a GPU)"""
    impl: str = "jax"
    """physics implementation: ``jax`` (MJX-JAX, any device), ``warp`` (MuJoCo Warp through
    MJX: its CUDA kernels on an NVIDIA GPU, warp-lang's CPU kernels elsewhere) or ``auto``
    (:func:`resolve_impl`: warp on a CUDA device when warp-lang imports, else jax)"""
    worlds: int = 1
    """(warp) worlds in the largest batch one physics call steps — every vmapped axis
    flattened, e.g. members × envs: MuJoCo Warp allocates contacts for the whole batch
    (``naconmax``), so it must be known when the data is made (:func:`physics_capacity`)"""
    jacobian: str = "auto"
    """the layout of the constraint Jacobian and the mass matrix (MuJoCo's ``opt.jacobian``):
    ``auto`` — each simulator's own rule (dense for every task here: MJX-JAX below 60 dofs,
    MuJoCo Warp up to 32), ``dense`` or ``sparse``. The same equations in another layout, so
    the same physics up to float rounding. Under MuJoCo Warp the dense weld kernel walks every
    dof of the model in one thread per world — the largest kernel of a BlockStack rollout on
    an H100 (``bench/results/warp_h100_9fd22d1/``) — and the sparse one only the welded
    gripper's dofs; ``sparse`` is there to time that (``--jacobian`` of the benches)"""

    def __post_init__(self):
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {', '.join(JACOBIANS)}, "
                             f"got {self.jacobian!r}")
        if self.finger_shape not in FINGER_SHAPES:
            raise ValueError(f"finger_shape must be one of {', '.join(FINGER_SHAPES)}, "
                             f"got {self.finger_shape!r}")
        if self.finger_shape == "box" and self.finger_pad_dx != 0:
            raise ValueError(f"finger_pad_dx applies to capsule fingers: finger_shape box needs "
                             f"finger_pad_dx 0, got {self.finger_pad_dx:g} (A2_SCENE has 0.0125; "
                             f"replace both, or use with_physics(finger_shape='box'))")


#: the A2 tasks' scene (BlockStack, ChestPush, ChestPickAndPlace), as pybullet_multigoal_gym v1.2
#: has it (docs/ab_physics.md): the block's inertia 3 × the solid cube's (``block.urdf``
#: ``<inertia_scaling>`` 3), the target accumulating (``kuka.py`` ``end_effector_target``), finger
#: pads 0.025 wide along x (``iiwa14_parallel_jaw.urdf``: finger boxes 0.025 × 0.01 × 0.08) as
#: two capsules per finger at x = ±0.0125 — what keeps a block grasped 1.5 cm off its centre level
#: (the boxes themselves: ``finger_shape="box"``, with ``finger_pad_dx`` 0).
#: The block's mass stays 0.05 kg (theirs: 2 kg; see ``SceneConfig.block_mass``).
A2_SCENE = SceneConfig(block_inertia_scaling=3.0, target="mocap", finger_pad_dx=0.0125)


def warp_available() -> bool:
    """Whether MuJoCo Warp can run here (warp-lang imports)."""
    try:
        import warp  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_impl(impl: str) -> str:
    """``auto`` → ``warp`` on a CUDA device when warp-lang imports, else ``jax``; ``jax`` and
    ``warp`` stay (``warp`` without warp-lang: ValueError). A run records the resolved value,
    so that its resume, evaluation and videos use the same physics."""
    if impl not in IMPLS:
        raise ValueError(f"physics impl must be one of {', '.join(IMPLS)}, got {impl!r}")
    if impl == "auto":
        return "warp" if jax.default_backend() == "gpu" and warp_available() else "jax"
    if impl == "warp" and not warp_available():
        raise ValueError("physics impl warp needs warp-lang (pip install -e \".[cuda]\")")
    return impl


WARP_CAPACITY_OVERFLOWS = 0b1001_1111_1111
"""MuJoCo Warp's ``OverflowType`` bits that mean dropped work — constraint rows (NEFC,
NJMAX_NNZ), candidate pairs and contacts (BROADPHASE, NARROWPHASE, CCD, HFIELD, EPA_HORIZON),
CONTACT_MATCH, NVMAX, TACTILE — and not ITERATIONS / LS_ITERATIONS (bits 9, 10: the solver
stopped at its iteration count, as MJX-JAX does by design with 4 / 8)"""

# most contacts MuJoCo (and MuJoCo Warp) makes for one geom pair, by geom types
_PAIR_CONTACTS = {frozenset({"plane", "box"}): 4, frozenset({"plane", "capsule"}): 2,
                  frozenset({"plane", "sphere"}): 1, frozenset({"box"}): 8,
                  frozenset({"box", "capsule"}): 2, frozenset({"box", "sphere"}): 1,
                  frozenset({"capsule"}): 2, frozenset({"capsule", "sphere"}): 1,
                  frozenset({"sphere"}): 1}


def physics_capacity(m: mujoco.MjModel) -> tuple[int, int]:
    """(contacts, constraint rows) one world of ``m`` can need at most: every geom pair that
    may collide (contype/conaffinity, not within one body, not parent–child unless the parent
    is the world) at the most contacts its types make (:data:`_PAIR_CONTACTS`, 8 for others;
    box–box — ``finger_shape="box"`` fingers on a block — 8, the most of MuJoCo's and of MuJoCo
    Warp's primitive box–box, where MJX-JAX and MuJoCo Warp's default convex multi-contact keep
    4), each contact ``2 (condim − 1)`` pyramidal rows (1 for condim 1), plus the equality and
    joint-limit rows. MuJoCo Warp's ``naconmax`` is the first times the worlds of a call, its
    ``njmax`` the second: an upper bound, so a contact can never be dropped for room."""
    names = {int(v): k.removeprefix("mjGEOM_").lower()
             for k, v in mujoco.mjtGeom.__members__.items()}
    contacts = rows = 0
    for i in range(m.ngeom):
        for j in range(i + 1, m.ngeom):
            bi, bj = m.geom_bodyid[i], m.geom_bodyid[j]
            if bi == bj:
                continue
            if (m.body_weldid[m.body_parentid[bj]] == m.body_weldid[bi] and bi != 0) or \
                    (m.body_weldid[m.body_parentid[bi]] == m.body_weldid[bj] and bj != 0):
                continue
            if not (m.geom_contype[i] & m.geom_conaffinity[j]
                    or m.geom_contype[j] & m.geom_conaffinity[i]):
                continue
            n = _PAIR_CONTACTS.get(frozenset({names[int(m.geom_type[i])],
                                              names[int(m.geom_type[j])]}), 8)
            condim = max(m.geom_condim[i], m.geom_condim[j])
            contacts += n
            rows += n * (1 if condim == 1 else 2 * (condim - 1))
    for i, j in zip(m.pair_geom1, m.pair_geom2):      # explicit <pair>s
        n = _PAIR_CONTACTS.get(frozenset({names[int(m.geom_type[i])],
                                          names[int(m.geom_type[j])]}), 8)
        contacts += n
        rows += n * 2 * (max(m.geom_condim[i], m.geom_condim[j], 2) - 1)
    eq_rows = {int(mujoco.mjtEq.mjEQ_CONNECT): 3, int(mujoco.mjtEq.mjEQ_WELD): 6}
    rows += sum(eq_rows.get(int(t), 1) for t in m.eq_type)
    rows += int(np.sum(m.jnt_limited))
    return contacts, rows


def parse_solver(text: str) -> tuple[int, int]:
    """``"IT/LS"`` → (solver iterations, line-search iterations), both ≥ 1; ValueError else."""
    try:
        it, ls = (int(x) for x in text.split("/"))
    except ValueError:
        raise ValueError(f"--solver takes IT/LS (two integers, e.g. 2/4), got {text!r}") from None
    if it < 1 or ls < 1:
        raise ValueError(f"--solver iterations must be >= 1, got {text!r}")
    return it, ls


def with_physics(cfg: SceneConfig, substeps: int | None = None,
                 solver: tuple[int, int] | None = None,
                 finger_kp: float | None = None,
                 finger_pad_dx: float | None = None,
                 solver_loop: str | None = None,
                 finger_shape: str | None = None) -> SceneConfig:
    """``cfg`` with ``substeps`` physics steps per control step (the control period kept, so the
    timestep becomes period / substeps) and / or ``solver`` = (iterations, ls_iterations).
    At 0.04 s: 6 substeps (0.00667 s) solve the scripted tasks as 10 do, 5 (0.008 s) go unstable
    (``bench/solver_settings.py``). ``finger_kp``: the fingers' actuator gain (at 0.004 s, 1000
    is stable with the 0.02 kg fingers, 3000 is not; at 0.00667 s, 1000 is not either:
    ``experiments/probes/uof_place_physics.py``). ``finger_pad_dx``: two capsules per finger at x = ±dx;
    ``solver_loop``: ``while`` or ``fixed`` (:mod:`envs_mjx.gripper.fixed_solver`);
    ``finger_shape``: ``capsule`` or ``box`` (``SceneConfig.finger_shape``; ``box`` sets
    ``finger_pad_dx`` to 0 where none is given: a nonzero one given with it is a ValueError)."""
    if substeps is not None:
        period = cfg.timestep * cfg.substeps
        cfg = dataclasses.replace(cfg, substeps=substeps, timestep=period / substeps)
    if solver is not None:
        cfg = dataclasses.replace(cfg, iterations=solver[0], ls_iterations=solver[1])
    if finger_kp is not None:
        cfg = dataclasses.replace(cfg, finger_kp=float(finger_kp))
    if finger_shape is not None and finger_shape not in FINGER_SHAPES:
        raise ValueError(f"finger_shape must be one of {', '.join(FINGER_SHAPES)}, "
                         f"got {finger_shape!r}")
    shape = cfg.finger_shape if finger_shape is None else finger_shape
    if finger_pad_dx is None and finger_shape == "box":
        finger_pad_dx = 0.0
    if finger_pad_dx is not None or finger_shape is not None:
        pad = cfg.finger_pad_dx if finger_pad_dx is None else float(finger_pad_dx)
        cfg = dataclasses.replace(cfg, finger_pad_dx=pad, finger_shape=shape)
    if solver_loop is not None:
        if solver_loop not in SOLVER_LOOPS:
            raise ValueError(f"solver_loop must be one of {SOLVER_LOOPS}, got {solver_loop!r}")
        cfg = dataclasses.replace(cfg, solver_loop=solver_loop)
    return cfg


def block_xml(name: str, pos, color: str = COLORS[0], half: float = BLOCK_HALF,
              mass: float = 0.05, inertia_scaling: float = 1.0) -> str:
    """A free box that collides with the table, other objects and the fingers; its inertia is
    ``inertia_scaling`` × the solid cube's, as PyBullet applies a URDF's ``<inertia_scaling>``
    (``URDF2Bullet.cpp``: the shape's inertia × the scaling; the URDF's ``<inertia>`` is read
    only with ``URDF_USE_INERTIA_FROM_FILE``, which the authors' env does not pass)."""
    x, y, z = pos
    i = inertia_scaling * mass * (2 * half) ** 2 / 6
    body = f'<inertial pos="0 0 0" mass="{mass}" diaginertia="{i:.6g} {i:.6g} {i:.6g}"/>'
    body = body if inertia_scaling != 1.0 else ""
    return (f'<body name="{name}" pos="{x} {y} {z}"><freejoint name="{name}"/>{body}'
            f'<geom name="{name}" type="box" size="{half} {half} {half}" mass="{mass}" '
            f'rgba="{color}" contype="{OBJECT}" conaffinity="{STATIC | OBJECT | FINGER}"/></body>')


def scene_xml(objects: str, cfg: SceneConfig, extra: str = "") -> str:
    """The full MJCF: options, table, gripper (+ mocap weld, finger actuators), ``objects``
    (bodies inside the worldbody) and ``extra`` (top-level elements, e.g. more actuators)."""
    gx, gy, gz = GRIPPER_START
    r = FINGER_RADIUS
    finger = (f'type="capsule" size="{r} 0.015" mass="0.02" rgba="0.3 0.3 0.3 1" '
              f'contype="{FINGER}" conaffinity="{OBJECT}" friction="1 0.005 0.0001"')
    hx, hy, hz = FINGER_BOX_HALF
    box = finger.replace(f'type="capsule" size="{r} 0.015"', f'type="box" size="{hx} {hy} {hz}"')
    dx = cfg.finger_pad_dx
    f = cfg.finger_force
    force = f' forcerange="{-f} {f}"' if f > 0 else ""

    def pads(name, y):
        if cfg.finger_shape == "box":      # inner face at the body's y = 0, as the capsule's
            return f'<geom name="{name}" pos="0 {hy if y > 0 else -hy} {FINGER_BOX_Z}" {box}/>'
        if dx <= 0:
            return f'<geom name="{name}" pos="0 {y} 0.01" {finger}/>'
        return "".join(f'<geom name="{name}{k}" pos="{x} {y} 0.01" {finger}/>'
                       for k, x in (("", -dx), ("_2", dx)))
    return f"""
<mujoco model="mjxa2_gripper">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep}" iterations="{cfg.iterations}"
          ls_iterations="{cfg.ls_iterations}" cone="pyramidal" jacobian="dense">
    <flag eulerdamp="disable" frictionloss="disable" override="disable"/>
  </option>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default><geom condim="3" friction="1 0.005 0.0001"/></default>
  <worldbody>
    <light pos="-0.5 0 1.2" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="front" pos="0.05 0 0.55" xyaxes="0 1 0 -0.5 0 0.87"/>
    <camera name="side" pos="-0.52 -0.65 0.45" xyaxes="1 0 0 0 0.5 0.87"/>
    <geom name="table" type="plane" pos="-0.52 0 {TABLE_Z}" size="0.3 0.35 0.01"
          rgba="0.75 0.65 0.5 1" contype="{STATIC}" conaffinity="0"/>
    <body name="mocap" mocap="true" pos="{gx} {gy} {gz}"/>
    <body name="gripper" pos="{gx} {gy} {gz}">
      <freejoint name="gripper"/>
      <geom name="palm" type="box" size="0.012 0.05 0.01" pos="0 0 0.045" mass="0.2"
            rgba="0.4 0.4 0.4 1" contype="0" conaffinity="0"/>
      <body name="finger_l">
        <joint name="finger_l" type="slide" axis="0 1 0" range="0 {cfg.finger_max}"
               damping="{cfg.finger_damping}" armature="{cfg.finger_armature}"/>
        {pads("finger_l", r)}
      </body>
      <body name="finger_r">
        <joint name="finger_r" type="slide" axis="0 -1 0" range="0 {cfg.finger_max}"
               damping="{cfg.finger_damping}" armature="{cfg.finger_armature}"/>
        {pads("finger_r", -r)}
      </body>
    </body>
    {objects}
  </worldbody>
  <equality><weld body1="mocap" body2="gripper" solref="0.01 1"/></equality>
  <actuator>
    <position name="finger_l" joint="finger_l" kp="{cfg.finger_kp}"
              ctrlrange="0 {cfg.finger_max}"{force}/>
    <position name="finger_r" joint="finger_r" kp="{cfg.finger_kp}"
              ctrlrange="0 {cfg.finger_max}"{force}/>
  </actuator>
  {extra}
</mujoco>"""


class GripperEnv(GoalEnv):
    """Base of the gripper tasks: builds ``mj_model`` / ``sys`` from :meth:`objects_xml`, steps
    the physics, reads states. Subclasses set the GoalEnv attributes and write reset/step/obs.

    Action (4): tip displacement (3, scaled by ``max_move``) and finger opening (1), in [−1, 1].
    """

    num_actions = 0

    def __init__(self, config, scene: SceneConfig):
        super().__init__(config)
        self.scene = scene
        xml = scene_xml(self.objects_xml(), scene, self.extra_xml())
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self.mj_model.opt.jacobian = JACOBIANS[scene.jacobian]
        if scene.impl not in ("jax", "warp"):
            raise ValueError(f"scene impl must be jax or warp (resolve auto first: "
                             f"scene.resolve_impl), got {scene.impl!r}")
        self.sys = mjx.put_model(self.mj_model, impl=scene.impl)
        if scene.impl == "warp":   # print only capacity overflows (not the solver's iteration cap)
            opt = self.sys.opt
            self.sys = self.sys.replace(opt=opt.replace(
                _impl=opt._impl.replace(warn_overflow=WARP_CAPACITY_OVERFLOWS)))
        contacts, rows = physics_capacity(self.mj_model)
        #: MuJoCo Warp's contact room for a whole call's batch, and constraint rows per world
        self.naconmax, self.njmax = contacts * max(1, scene.worlds), rows
        m = self.mj_model
        self.gripper_qpos = m.jnt_qposadr[m.joint("gripper").id]
        self._gripper_qvel = m.jnt_dofadr[m.joint("gripper").id]
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(f).id] for f in ("finger_l", "finger_r")])
        self._finger_qvel = np.array([m.jnt_dofadr[m.joint(f).id] for f in ("finger_l", "finger_r")])
        self._lo, self._hi = jnp.array(WORKSPACE_LO), jnp.array(WORKSPACE_HI)

    # --- hooks for subclasses ------------------------------------------------------------------
    def objects_xml(self) -> str:
        return ""

    def extra_xml(self) -> str:
        return ""

    def goal_parts(self) -> dict[str, int]:
        """Where xyz targets sit in the goal vector: block geom name (or ``"tip"``) → offset.
        Used to draw the goal (:func:`mjxa2.core.render.goal_markers`)."""
        return {}

    # --- brax Env API --------------------------------------------------------------------------
    @property
    def action_size(self) -> int:
        return 4

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.scene.timestep * self.scene.substeps

    # --- physics -------------------------------------------------------------------------------
    def free_joint(self, name: str) -> tuple[int, int]:
        """(qpos address, qvel address) of a free joint."""
        j = self.mj_model.joint(name).id
        return int(self.mj_model.jnt_qposadr[j]), int(self.mj_model.jnt_dofadr[j])

    def physics_reset(self, qpos: jax.Array, sys: mjx.Model | None = None) -> mjx.Data:
        """A resting ``mjx.Data`` at ``qpos`` (gripper pose included), mocap at the tip.
        ``sys`` replaces ``self.sys`` (e.g. with per-episode geom sizes)."""
        sys = self.sys if sys is None else sys
        data = self.make_data()
        tip = qpos[self.gripper_qpos:self.gripper_qpos + 3]
        ctrl = jnp.full(self.mj_model.nu, self.scene.finger_max)
        data = data.replace(qpos=qpos, mocap_pos=data.mocap_pos.at[0].set(tip), ctrl=ctrl)
        with fixed_solver.patched(self.scene.solver_loop == "fixed"):
            return mjx.forward(sys, data)

    def make_data(self) -> mjx.Data:
        """A fresh ``mjx.Data`` of this scene's physics implementation (warp: sized for
        ``scene.worlds`` worlds by :func:`physics_capacity`)."""
        if self.scene.impl == "warp":
            return mjx.make_data(self.mj_model, impl="warp", naconmax=self.naconmax,
                                 njmax=self.njmax)
        return mjx.make_data(self.sys)

    def initial_qpos(self) -> jax.Array:
        """``qpos0`` of the model (bodies where the MJCF puts them), fingers open."""
        q = jnp.asarray(self.mj_model.qpos0)
        return q.at[self._finger_qpos].set(self.scene.finger_max)

    def physics_step(self, data: mjx.Data, action: jax.Array, yaw: jax.Array | None = None,
                     sys: mjx.Model | None = None) -> mjx.Data:
        """One control step: mocap target = mocap + a[:3]·max_move (``SceneConfig.target``; the
        mocap kept within ``max_lead`` of the tip) or tip + a[:3]·max_move, clipped to the
        workspace, interpolated over the substeps; finger targets (a[3] + 1)/2 · ``finger_max``.
        ``yaw`` (rad), when given, is a target yaw of the mocap about the world z axis, also
        interpolated from the mocap's current yaw; ``sys`` replaces ``self.sys``."""
        sys = self.sys if sys is None else sys
        a = jnp.clip(action, -1.0, 1.0)
        start = data.mocap_pos[0]
        target = jnp.clip(self.command_base(data) + a[:3] * self.scene.max_move,
                          self._lo, self._hi)
        fingers = jnp.full(self.mj_model.nu, (a[3] + 1.0) * 0.5 * self.scene.finger_max)
        data = data.replace(ctrl=fingers)
        n = self.scene.substeps
        if yaw is not None:
            q0 = data.mocap_quat[0]
            yaw0 = 2.0 * jnp.arctan2(q0[3], q0[0])

        def sub(i, d):
            frac = (i + 1.0) / n
            d = d.replace(mocap_pos=d.mocap_pos.at[0].set(start + frac * (target - start)))
            if yaw is not None:
                h = 0.5 * (yaw0 + frac * (yaw - yaw0))
                quat = jnp.array([jnp.cos(h), 0.0, 0.0, jnp.sin(h)])
                d = d.replace(mocap_quat=d.mocap_quat.at[0].set(quat))
            with fixed_solver.patched(self.scene.solver_loop == "fixed"):
                return mjx.step(sys, d)

        return jax.lax.fori_loop(0, n, sub, data, unroll=n if self.scene.unroll else 1)

    def command_base(self, data: mjx.Data) -> jax.Array:
        """The point the next mocap target is a[:3]·max_move away from: the mocap (kept within
        ``max_lead`` of the tip) for ``SceneConfig.target == "mocap"``, else the tip."""
        if self.scene.target not in TARGETS:
            raise ValueError(f"SceneConfig.target must be one of {TARGETS}, "
                             f"got {self.scene.target!r}")
        tip = self.tip_pos(data)
        if self.scene.target == "tip":
            return tip
        lead = self.scene.max_lead
        return jnp.clip(data.mocap_pos[0], tip - lead, tip + lead)

    # --- state readers -------------------------------------------------------------------------
    def tip_pos(self, data: mjx.Data) -> jax.Array:
        return data.qpos[self.gripper_qpos:self.gripper_qpos + 3]

    def finger_width(self, data: mjx.Data) -> jax.Array:
        return jnp.sum(data.qpos[self._finger_qpos])[None]

    def gripper_obs(self, data: mjx.Data) -> jax.Array:
        """(8): tip xyz, finger width, tip velocity, finger width velocity."""
        v = data.qvel[self._gripper_qvel:self._gripper_qvel + 3]
        return jnp.concatenate([self.tip_pos(data), self.finger_width(data), v,
                                jnp.sum(data.qvel[self._finger_qvel])[None]])

    def object_obs(self, data: mjx.Data, joint: str) -> jax.Array:
        """(16) for a free object: xyz, tip − xyz, quaternion, tip − object linear velocity,
        −angular velocity (the gripper does not rotate)."""
        qa, va = self.free_joint(joint)
        pos, quat = data.qpos[qa:qa + 3], data.qpos[qa + 3:qa + 7]
        v_tip = data.qvel[self._gripper_qvel:self._gripper_qvel + 3]
        return jnp.concatenate([pos, self.tip_pos(data) - pos, quat,
                                v_tip - data.qvel[va:va + 3], -data.qvel[va + 3:va + 6]])

    def object_pos(self, data: mjx.Data, joint: str) -> jax.Array:
        qa, _ = self.free_joint(joint)
        return data.qpos[qa:qa + 3]

    def physics_overflow(self, state: State) -> jax.Array:
        """Bool scalar: MuJoCo Warp ran out of room in this world since its reset (contacts,
        candidate pairs or constraint rows dropped: its per-world ``overflow`` bitmask, which
        only grows until the next ``make_data``); always False under MJX-JAX."""
        return self.data_overflow(state.pipeline_state)

    def data_overflow(self, data: mjx.Data) -> jax.Array:
        """:meth:`physics_overflow` of one world's ``mjx.Data``."""
        if self.scene.impl != "warp":
            return jnp.bool_(False)
        return (data._impl.overflow & WARP_CAPACITY_OVERFLOWS) != 0

    def physics_fault(self, state: State) -> jax.Array:
        """Non-finite physics, or a body absurdly far from the table (> 2 m) or fast (a qvel
        entry > 200 m/s or rad/s; random actions spin a block at up to ~50 rad/s), or physics
        that dropped contacts (:meth:`physics_overflow`)."""
        d = state.pipeline_state
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        far = jnp.any(jnp.abs(d.xpos - jnp.array([-0.52, 0.0, TABLE_Z])) > 2.0)
        fast = jnp.any(jnp.abs(d.qvel) > 200.0)
        return ~finite | far | fast | self.physics_overflow(state)

"""Task-agnostic 6-DoF grasps from a partial point cloud (thesis 6.3.1).

The thesis takes its task-agnostic grasps (TAGs) and a 256-d scene feature per grasp from a
pre-trained GraspNet (Fang et al., 2020a; Fig. 6.3) whose weights are not available here. Three
modules replace it with a geometric generator and a small self-supervised PointNet:

* :func:`mjxa2.gam.camera.point_cloud`: the partial point cloud, analytic normals;
* :func:`antipodal_grasps`: ``n_seeds`` seeds drawn among ``n_points`` cloud points, the seed
  normal as the closing axis, ``n_angles`` approach directions about it and ``depths`` finger
  depths (3072 candidates by default). For each candidate the fingers' swept slab (pad half-width
  ``pad_half``) gives the two contacts (the outermost points along the closing axis: what the
  closing fingers touch first) and the width. Quality, as GraspNet-1Billion's label: the friction
  coefficient μ the antipodal condition needs (tangent of the largest angle between a contact
  normal and the contact line or the closing axis), score = 1.1 − μ, + ``depth_bonus`` per m of
  finger depth, − ``lever_weight`` per m of gravity lever about the contact line, measured from
  the centroid of the contacts' cloud segment (connected components at ``segment_radius``, a
  proxy for the centre of mass: grasps far from it let the part pivot between the capsule
  fingers, which have no torsional friction at condim 3). Rejected: μ > ``friction`` (0.5; the
  simulation's is 1), width outside (``min_width``, 0.066 m) (the 0.07 m opening less
  clearance), contacts' midpoint > ``max_offset`` off the gripper's centre plane, a pad touching
  only edge points (points with a differently oriented neighbour within ``edge_radius``) or only
  with the capsules' round ends, cloud points inside an open finger or the palm, the capsule
  segments or the palm below the table top (the round 8 mm finger ends may dip into it: the
  fingers do not touch the table in :mod:`envs_mjx.hooks.hook_scene`, and the ends stand in for the thin pads
  of the original fingers; without this, a 0.014 m bar lying flat is only touched by the round
  ends and slips), an approach from below the horizontal. The ``k`` best are kept after a greedy
  grasp-NMS (``nms_dist`` / ``nms_angle``, the gripper's 180° symmetry counted). The generator sees
  points and normals only: nothing of the task, the hooks or their number.
* :class:`mjxa2.gam.pointnet.PointNetEncoder` / :func:`mjxa2.gam.pointnet.features`: the
  grasp's 256-d scene feature.

Deviations from GraspNet (thesis 6.3.1) and what they mean:

* No learning in the generator: its grasps are exactly as good as the geometric model (rigid
  boxes, capsule fingers, friction cone); GraspNet's were ∼10 % successful without fine-tuning
  (thesis 6.3.1), these are far more often stable, so GAM's stability filter (6.4.1) drops fewer.
  Measured with the defaults (CPU, :meth:`HookScene.grasp` then :meth:`HookScene.lift`): in 24
  single-hook scenes (a C flat, upright or inverted, random yaw and offset) the best grasp lifted
  its hook in 20 and 87 % of all 240 top-10 grasps did; in 24 dropped "2C" scenes (86 % of the
  top-10 slots filled) the best grasp held its hook in 22 and lifted it alone in 19 (the others
  brought the second hook along: the failures GAM's affordance filter is for); of all 207 valid
  top-10 grasps 86 % held, 71 % alone.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs_mjx.gripper.scene import FINGER_MAX, FINGER_RADIUS, TABLE_Z
from mjxa2.gam.camera import Cloud, subsample


# gripper geometry in the gripper frame (envs_mjx.gripper.scene): fingers close along y; capsules of
# radius FINGER_RADIUS over z ∈ [−0.013, 0.033] (segment −0.005…0.025); palm z 0.035…0.055
FINGER_Z = (-0.013, 0.033)
FINGER_SEG = (-0.005, 0.025)
PALM_HALF = (0.012, 0.05)
PALM_Z = (0.035, 0.055)


@dataclasses.dataclass(frozen=True)
class GraspConfig:
    """Candidate sampling, antipodal test and selection (see the module docstring)."""

    n_points: int = 2048
    """cloud points the candidates are tested against (a random subset of the valid ones)"""
    n_seeds: int = 128
    """seed points (closing axis = the seed normal)"""
    n_angles: int = 8
    """approach directions around the closing axis"""
    depths: tuple[float, ...] = (0.008, 0.014, 0.02)
    """finger length below the contacts' midpoint (m); the capsules are 0.046 long"""
    pad_half: float = 0.005
    """half-width of the pad slab that makes contact (m), across and along the fingers"""
    clearance: float = 0.002
    """free space kept inside the open fingers and around the gripper (m)"""
    min_width: float = 0.004
    """narrowest grasp (m)"""
    friction: float = 0.5
    """largest friction coefficient a grasp may need (the simulation's is 1)"""
    max_offset: float = 0.01
    """largest distance of the contacts' midpoint from the gripper's centre plane (m)"""
    edge_radius: float = 0.003
    """points with a differently oriented neighbour this close are edge points (m)"""
    patch_tol: float = 0.002
    """cloud points this close (m) behind a contact along the closing axis form its patch"""
    table_margin: float = -FINGER_RADIUS
    """the fingers' lowest points and the palm stay this far above the table top (m); the
    capsules' round ends (radius 0.008) may dip into the table, which the fingers do not touch
    (:mod:`envs_mjx.hooks.hook_scene`): their segments, the thin pads of the original fingers, stay above"""
    depth_bonus: float = 2.0
    """score per m of finger depth (prefers deep grasps among equally antipodal ones)"""
    lever_weight: float = 5.0
    """score per m of gravity lever about the contact line (from the contacts' segment centroid)"""
    segment_radius: float = 0.01
    """points closer than this (m) belong to one segment"""
    segment_iterations: int = 12
    """label-propagation rounds (each at least doubles the reach, with pointer jumping)"""
    nms_dist: float = 0.015
    """grasps closer than this (m) …"""
    nms_angle: float = 30.0
    """… and within this rotation (degrees) of a better one are dropped"""


@struct.dataclass
class Grasps:
    """Grasps in :meth:`envs_mjx.hooks.hook_scene.HookScene.grasp`'s convention: ``tip`` is the gripper origin
    (between the fingers), ``rot``'s columns the gripper axes in the world (y: closing, z: from
    the fingers to the palm, −z the approach), ``quat`` the same as (w, x, y, z)."""

    tip: jax.Array        # (..., 3)
    rot: jax.Array        # (..., 3, 3)
    quat: jax.Array       # (..., 4)
    width: jax.Array      # (...,) contact distance (m)
    score: jax.Array      # (...,) 1.1 − required friction + depth bonus − lever penalty
    valid: jax.Array      # (...,) bool
    contacts: jax.Array   # (..., 2, 3) the contacts on the +y and −y finger


def mat_to_quat(r: jax.Array) -> jax.Array:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    t = jnp.trace(r)
    cands = jnp.stack([
        jnp.array([1 + t, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
        jnp.array([r[2, 1] - r[1, 2], 1 + 2 * r[0, 0] - t, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]),
        jnp.array([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 + 2 * r[1, 1] - t, r[1, 2] + r[2, 1]]),
        jnp.array([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 + 2 * r[2, 2] - t])])
    q = cands[jnp.argmax(jnp.array([t, r[0, 0], r[1, 1], r[2, 2]]))]
    q = q / jnp.linalg.norm(q)
    return q * jnp.where(q[0] < 0, -1.0, 1.0)


def grasp_frames(normal: jax.Array, n_angles: int) -> jax.Array:
    """(n_angles, 3, 3) gripper frames closing along ``normal`` (y), approaches −z evenly spaced
    about it."""
    helper = jnp.where(jnp.abs(normal[2]) < 0.9, jnp.array([0.0, 0, 1]), jnp.array([1.0, 0, 0]))
    u = jnp.cross(normal, helper)
    u = u / jnp.linalg.norm(u)
    v = jnp.cross(normal, u)
    phi = 2 * jnp.pi * jnp.arange(n_angles) / n_angles
    z = -(jnp.cos(phi)[:, None] * u + jnp.sin(phi)[:, None] * v)     # −approach
    y = jnp.broadcast_to(normal, z.shape)
    return jnp.stack([jnp.cross(y, z), y, z], axis=-1)


def edge_points(points: jax.Array, normals: jax.Array, valid: jax.Array,
                radius: float) -> jax.Array:
    """(N,) points with a valid neighbour within ``radius`` whose normal differs by > 45°
    (on or near an edge of the surface)."""
    near = jnp.sum((points[:, None] - points[None]) ** 2, axis=-1) < radius ** 2
    turn = normals @ normals.T < np.cos(np.pi / 4)
    return jnp.any(near & turn & valid[None], axis=-1)


def segment_centroids(points: jax.Array, valid: jax.Array, radius: float,
                      iterations: int) -> jax.Array:
    """(N, 3) centroid of each point's segment: the connected components of the valid points
    closer than ``radius`` (min-label propagation with pointer jumping), a proxy for the centre of
    mass of the object a point lies on."""
    n = points.shape[0]
    adj = (jnp.sum((points[:, None] - points[None]) ** 2, axis=-1) < radius ** 2)
    adj &= valid[:, None] & valid[None]
    big = jnp.int32(n)

    def hop(_, lab):
        lab = jnp.min(jnp.where(adj, lab[None], big), axis=-1)
        lab = jnp.where(valid, lab, big)
        return jnp.where(valid, lab[jnp.minimum(lab, n - 1)], big)

    lab = jax.lax.fori_loop(0, iterations, hop, jnp.where(valid, jnp.arange(n), big))
    seg = jnp.minimum(lab, n - 1)
    w = valid.astype(points.dtype)
    total = jax.ops.segment_sum(points * w[:, None], seg, num_segments=n)
    count = jax.ops.segment_sum(w, seg, num_segments=n)
    return total[seg] / jnp.maximum(count[seg], 1.0)[:, None]


def evaluate(points: jax.Array, normals: jax.Array, valid: jax.Array, edge: jax.Array,
             centroid: jax.Array, seed: jax.Array, rot: jax.Array, depth: float,
             cfg: GraspConfig = GraspConfig()) -> Grasps:
    """One candidate: the grasp closing along ``rot``'s y through ``seed``, contacts ``depth`` above
    the finger bottoms, tested against the cloud (see the module docstring)."""
    x, y, z = rot[:, 0], rot[:, 1], rot[:, 2]
    big = 1.0
    # centre along the closing axis: outermost points of the slab through the seed
    rel = points - seed
    lx, ly, lz = rel @ x, rel @ y, rel @ z
    slab = valid & (jnp.abs(lx) < cfg.pad_half) & (jnp.abs(lz) < cfg.pad_half)
    slab &= (ly > -2 * FINGER_MAX) & (ly < cfg.pad_half)
    lo = jnp.min(jnp.where(slab, ly, big))
    hi = jnp.maximum(jnp.max(jnp.where(slab, ly, -big)), 0.0)
    centre = seed + 0.5 * (lo + hi) * y
    tip = centre - (FINGER_Z[0] + depth) * z
    # points in the gripper frame
    loc = (points - tip) @ rot
    lx, ly, lz = loc[:, 0], loc[:, 1], loc[:, 2]
    c = cfg.clearance
    inner_y = FINGER_MAX - c
    inside = valid & (jnp.abs(lx) < cfg.pad_half) & (lz > FINGER_Z[0]) & (lz < FINGER_Z[1])
    inside &= jnp.abs(ly) < inner_y
    i_hi = jnp.argmax(jnp.where(inside, ly, -big))
    i_lo = jnp.argmin(jnp.where(inside, ly, big))
    finger = (jnp.abs(lx) < FINGER_RADIUS + c) & (lz > FINGER_Z[0] - c) & (lz < FINGER_Z[1] + c)
    finger &= (jnp.abs(ly) >= inner_y) & (jnp.abs(ly) < FINGER_MAX + 2 * FINGER_RADIUS + c)
    palm = (jnp.abs(lx) < PALM_HALF[0] + c) & (jnp.abs(ly) < PALM_HALF[1] + c)
    palm &= (lz > FINGER_Z[1] - c) & (lz < PALM_Z[1] + c)
    collide = jnp.any(valid & (finger | palm))
    # table: capsule end points and palm corners above the table top
    fy = FINGER_MAX + FINGER_RADIUS
    ends = jnp.array([[0.0, s * fy, e] for s in (-1, 1) for e in FINGER_SEG])
    corners = jnp.array([[sx * PALM_HALF[0], sy * PALM_HALF[1], PALM_Z[0]]
                         for sx in (-1, 1) for sy in (-1, 1)])
    low = jnp.minimum(jnp.min(tip[2] + ends @ rot[2]) - FINGER_RADIUS,
                      jnp.min(tip[2] + corners @ rot[2]) + cfg.table_margin)
    above = (low >= TABLE_Z + cfg.table_margin) & (z[2] >= 0.0)
    # antipodal quality: normals against the contact line and the closing axis
    p_hi, p_lo = points[i_hi], points[i_lo]
    n_hi, n_lo = normals[i_hi], normals[i_lo]
    d = p_hi - p_lo
    width = jnp.linalg.norm(d)
    dh = d / jnp.maximum(width, 1e-9)
    cos = jnp.min(jnp.array([n_hi @ dh, -(n_lo @ dh), n_hi @ y, -(n_lo @ y)]))
    mu = jnp.sqrt(jnp.maximum(1 - cos ** 2, 0.0)) / jnp.maximum(cos, 1e-6)   # tan of the angle
    offset = jnp.abs(0.5 * (ly[i_hi] + ly[i_lo]))
    # each pad touches a face, not only an edge: a patch point near the contact, off every edge
    # and level with the cylinder of the capsule
    cone = 1 / np.sqrt(1 + cfg.friction ** 2)
    n_y = normals @ y
    pad = inside & ~edge & (lz > FINGER_SEG[0])       # the capsules' cylinders, not their ends
    face = lambda ext, sign: jnp.any(pad & (sign * n_y > cone)
                                     & (sign * (ly - ext) > -cfg.patch_tol))
    on_faces = face(ly[i_hi], 1.0) & face(ly[i_lo], -1.0)
    ok = jnp.any(inside) & ~collide & above & (cos > 0) & (mu <= cfg.friction) & on_faces
    ok &= (width > cfg.min_width) & (width < 2 * inner_y) & (offset < cfg.max_offset)
    # gravity's lever about the contact line (its pivot): the segment's centroid off the line
    lever = jnp.abs(jnp.cross(centroid[i_hi] - 0.5 * (p_hi + p_lo), jnp.array([0.0, 0, -1])) @ dh)
    score = 1.1 - jnp.minimum(mu, 1.1) + cfg.depth_bonus * depth - cfg.lever_weight * lever
    return Grasps(tip=tip, rot=rot, quat=mat_to_quat(rot), width=width,
                  score=jnp.where(ok, score, -1.0), valid=ok,
                  contacts=jnp.stack([p_hi, p_lo]))


def candidates(key: jax.Array, points: jax.Array, normals: jax.Array, valid: jax.Array,
               cfg: GraspConfig = GraspConfig()) -> Grasps:
    """Every candidate of one cloud, flat (n_seeds · n_angles · len(depths)), scored."""
    cloud = subsample(key, Cloud(points, normals, valid, jnp.zeros(valid.shape, jnp.int32)),
                      cfg.n_points)
    p, n, v = cloud.points, cloud.normals, cloud.valid
    edge = edge_points(p, n, v, cfg.edge_radius)
    centroid = segment_centroids(p, v, cfg.segment_radius, cfg.segment_iterations)
    seeds = jnp.arange(cfg.n_seeds) % jnp.maximum(jnp.sum(v), 1)   # valid points come first
    depths = jnp.asarray(cfg.depths)

    def per_seed(i):
        rots = grasp_frames(n[i], cfg.n_angles)
        return jax.vmap(lambda r: jax.vmap(lambda dp: evaluate(
            p, n, v, edge, centroid, p[i], r, dp, cfg))(depths))(rots)

    g = jax.vmap(per_seed)(seeds)
    g = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[3:]), g)
    return g.replace(valid=g.valid & v[seeds].repeat(cfg.n_angles * len(cfg.depths)))


def select(g: Grasps, k: int, cfg: GraspConfig = GraspConfig()) -> Grasps:
    """The ``k`` best valid grasps after greedy grasp-NMS (invalid ones fill up, not ``valid``)."""
    flip = jnp.diag(jnp.array([-1.0, -1.0, 1.0]))            # the gripper's 180° symmetry
    cos_max = np.cos(np.radians(cfg.nms_angle))

    def pick(score, _):
        i = jnp.argmax(score)
        rel = jnp.einsum("ji,njk->nik", g.rot[i], g.rot)
        tr = jnp.maximum(jnp.trace(rel, axis1=1, axis2=2),
                         jnp.trace(rel @ flip, axis1=1, axis2=2))
        near = (jnp.linalg.norm(g.tip - g.tip[i], axis=-1) < cfg.nms_dist) & \
               ((tr - 1) / 2 > cos_max)
        return jnp.where(near, -2.0, score).at[i].set(-3.0), (i, score[i] > -1.0)

    _, (idx, ok) = jax.lax.scan(pick, jnp.where(g.valid, g.score, -1.0), None, length=k)
    out = jax.tree_util.tree_map(lambda x: x[idx], g)
    return out.replace(valid=ok & out.valid)


def antipodal_grasps(key: jax.Array, points: jax.Array, normals: jax.Array, valid: jax.Array,
                     k: int = 10, cfg: GraspConfig = GraspConfig()) -> Grasps:
    """The ``k`` best antipodal grasps of a partial cloud (the TAGs of thesis 6.3.1)."""
    return select(candidates(key, points, normals, valid, cfg), k, cfg)

"""Task-agnostic 6-DoF grasps from a partial point cloud and their feature (thesis 6.3.1).

The thesis takes its task-agnostic grasps (TAGs) and a 256-d scene feature per grasp from a
pre-trained GraspNet (Fang et al., 2020a; Fig. 6.3) whose weights are not available here. This
module replaces it with a geometric generator and a small self-supervised PointNet:

* :func:`point_cloud`: simulated depth cameras looking down at the workspace centre, a grid of
  ``mjx.ray`` rays per view; only hits on the target geoms (the hooks) are kept — the table
  occludes but is dropped, the gripper is ignored (as if the arm were out of view). Normals are
  **analytic**: every hook part is a box, so the normal of a hit is the box face whose
  size-normalised local coordinate is largest (exact, noise-free; a real sensor would estimate
  them from neighbours).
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
* :class:`PointNetEncoder` / :func:`features`: the cloud within ``radius`` of the grasp, in the
  grasp frame, through a shared MLP (64-128-256) and a max-pool: the 256-d feature of GAP's input
  (thesis 6.3.2). **Training** (:func:`train_encoder`) is self-supervised, no downstream labels:
  from the feature of a crop seen through a random half of its points, small heads predict (i)
  the occupancy of a 4×4×4 grid over the full crop (masked-point completion, a stand-in for
  GraspNet's point auto-encoder) and (ii) the geometric grasp quality of the candidate (valid:
  BCE; score: smooth-L1 on valid ones), candidates drawn half from the valid, half uniformly.

Deviations from GraspNet (thesis 6.3.1) and what they mean:

* Several oblique views are fused (default 4, elevation 55°, azimuths 45°, 135°, 225°, 315°):
  a single depth image of 0.014 m thick parts hides the face opposite every visible side face, so
  an analytic antipodal test would hardly ever see both contacts. GraspNet infers the hidden side
  from learned shape priors; here the cloud is still partial (bottoms and occluded faces unseen).
* No learning in the generator: its grasps are exactly as good as the geometric model (rigid
  boxes, capsule fingers, friction cone); GraspNet's were ∼10 % successful without fine-tuning
  (thesis 6.3.1), these are far more often stable, so GAM's stability filter (6.4.1) drops fewer.
  Measured with the defaults (CPU, :meth:`HookScene.grasp` then :meth:`HookScene.lift`): in 24
  single-hook scenes (a C flat, upright or inverted, random yaw and offset) the best grasp lifted
  its hook in 20 and 87 % of all 240 top-10 grasps did; in 24 dropped "2C" scenes (86 % of the
  top-10 slots filled) the best grasp held its hook in 22 and lifted it alone in 19 (the others
  brought the second hook along: the failures GAM's affordance filter is for); of all 207 valid
  top-10 grasps 86 % held, 71 % alone.
* The feature is local (a crop around each grasp) and learned from geometry only, where
  GraspNet's is its backbone's seed feature, trained on real grasp labels of 88 objects.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from mujoco import mjx

from envs_mjx.hooks.hook_scene import CENTRE
from envs_mjx.gripper.scene import FINGER_MAX, FINGER_RADIUS, TABLE_Z

# gripper geometry in the gripper frame (envs_mjx.gripper.scene): fingers close along y; capsules of
# radius FINGER_RADIUS over z ∈ [−0.013, 0.033] (segment −0.005…0.025); palm z 0.035…0.055
FINGER_Z = (-0.013, 0.033)
FINGER_SEG = (-0.005, 0.025)
PALM_HALF = (0.012, 0.05)
PALM_Z = (0.035, 0.055)


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The simulated depth cameras (see the module docstring)."""

    resolution: int = 64
    """rays per side of each view's square grid"""
    fov: float = 30.0
    """full field of view of each view (degrees); 0.24 m across at the target"""
    distance: float = 0.45
    """camera to target (m)"""
    views: tuple[tuple[float, float], ...] = ((45.0, 55.0), (135.0, 55.0), (225.0, 55.0),
                                              (315.0, 55.0))
    """(azimuth, elevation) of each view (degrees); elevation 90 looks straight down"""
    target: tuple[float, float, float] = CENTRE
    """the point every view looks at: the workspace centre on the table"""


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
class Cloud:
    """A point cloud; ``geom`` (the hit geom id, −1 for none) is for labels and tests only."""

    points: jax.Array     # (N, 3)
    normals: jax.Array    # (N, 3) outward unit normals
    valid: jax.Array      # (N,) bool
    geom: jax.Array       # (N,) int32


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


# --- point cloud ---------------------------------------------------------------------------------
def camera_rays(cam: CameraConfig = CameraConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unit directions (V·R², 3) of every view's pinhole ray grid."""
    origins, dirs = [], []
    r = cam.resolution
    t = np.tan(np.radians(cam.fov) / 2) * ((np.arange(r) + 0.5) / r * 2 - 1)
    target = np.asarray(cam.target)
    for az, el in cam.views:
        a, e = np.radians(az), np.radians(el)
        fwd = -np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        side = np.cross(fwd, [0.0, 0.0, 1.0]) if el < 89.9 else np.array([0.0, 1.0, 0.0])
        side /= np.linalg.norm(side)
        up = np.cross(side, fwd)
        d = fwd + t[:, None, None] * up + t[None, :, None] * side
        dirs.append((d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3))
        origins.append(np.broadcast_to(target - cam.distance * fwd, (r * r, 3)))
    return np.concatenate(origins), np.concatenate(dirs)


def box_normal(data: mjx.Data, size: jax.Array, geom: jax.Array, point: jax.Array) -> jax.Array:
    """Outward normal of box ``geom`` at a surface ``point``: the face whose size-normalised local
    coordinate is largest."""
    local = data.geom_xmat[geom].T @ (point - data.geom_xpos[geom])
    u = local / size[geom]
    k = jnp.argmax(jnp.abs(u))
    return data.geom_xmat[geom] @ (jax.nn.one_hot(k, 3) * jnp.sign(u[k]))


def point_cloud(sys: mjx.Model, data: mjx.Data, keep_geoms: Sequence[int],
                exclude_bodies: Sequence[int] = (), cam: CameraConfig = CameraConfig()) -> Cloud:
    """The fused depth images of ``cam`` as a cloud of V·R² points: hits on ``keep_geoms`` (box
    geoms, e.g. :func:`hook_geoms`) are valid; other geoms occlude; ``exclude_bodies`` (e.g. the
    gripper's) are transparent."""
    origins, dirs = camera_rays(cam)
    exclude = [int(b) for b in exclude_bodies] or -1
    if sys.mat_rgba.shape[0] == 0:      # mjx.ray indexes mat_rgba even when no geom has one
        sys = sys.replace(mat_rgba=jnp.ones((1, 4)))
    dist, geom = jax.vmap(lambda p, v: mjx.ray(sys, data, p, v, bodyexclude=exclude))(
        jnp.asarray(origins), jnp.asarray(dirs))
    keep = jnp.zeros(sys.ngeom, bool).at[jnp.asarray(keep_geoms)].set(True)
    valid = (dist >= 0) & keep[jnp.maximum(geom, 0)] & (geom >= 0)
    points = jnp.asarray(origins) + jnp.maximum(dist, 0.0)[:, None] * jnp.asarray(dirs)
    g = jnp.maximum(geom, 0)
    size = jnp.asarray(sys.geom_size)
    normals = jax.vmap(lambda gi, p: box_normal(data, size, gi, p))(g, points)
    zero = jnp.zeros_like(points)
    return Cloud(points=jnp.where(valid[:, None], points, zero),
                 normals=jnp.where(valid[:, None], normals, zero),
                 valid=valid, geom=jnp.where(valid, geom, -1).astype(jnp.int32))


def hook_geoms(scene) -> np.ndarray:
    """Geom ids of every hook part of an :class:`envs_mjx.hooks.hook_scene.HookScene`."""
    return np.flatnonzero(np.isin(scene.mj_model.geom_bodyid, scene.hook_body))


def gripper_bodies(scene) -> np.ndarray:
    """Body ids of the gripper (palm and fingers), transparent to the cameras."""
    m = scene.mj_model
    return np.array([m.body(n).id for n in ("gripper", "finger_l", "finger_r")])


def subsample(key: jax.Array, cloud: Cloud, n: int) -> Cloud:
    """``n`` points of ``cloud``, valid ones first in random order (no repeats)."""
    order = jnp.argsort(jnp.where(cloud.valid, jax.random.uniform(key, cloud.valid.shape), 2.0))
    return jax.tree_util.tree_map(lambda x: x[order[:n]], cloud)


# --- rotations -----------------------------------------------------------------------------------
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


# --- antipodal grasps ----------------------------------------------------------------------------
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


# --- the per-grasp point-cloud feature -----------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class EncoderConfig:
    """The PointNet feature and its self-supervised training (see the module docstring)."""

    radius: float = 0.06
    """crop radius around the grasp tip (m)"""
    n_crop: int = 128
    """points per crop (the nearest within the radius)"""
    hidden: tuple[int, ...] = (64, 128)
    """shared MLP before the 256-d output layer"""
    feature: int = 256
    """feature size (thesis 6.3.2: 256)"""
    grid: int = 4
    """occupancy grid per side over the crop cube"""
    keep: float = 0.5
    """fraction of the crop's points the encoder sees in training"""
    lr: float = 1e-3
    """Adam learning rate"""
    batch: int = 64
    """grasps per step"""
    steps: int = 200
    """training steps"""
    grasp_cfg: GraspConfig = GraspConfig()
    """candidate generation for the quality targets"""


class PointNetEncoder(nn.Module):
    """Shared ReLU MLP per point → masked max-pool → feature (Qi et al., 2017's PointNet)."""

    hidden: Sequence[int] = (64, 128)
    feature: int = 256

    @nn.compact
    def __call__(self, x: jax.Array, mask: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        x = nn.Dense(self.feature)(x)
        x = jnp.max(jnp.where(mask[..., None], x, -jnp.inf), axis=-2)
        return jnp.where(jnp.isfinite(x), x, 0.0)


class PretextModel(nn.Module):
    """The encoder and its pretext heads: occupancy logits (grid³), quality (validity, score)."""

    cfg: EncoderConfig

    def setup(self):
        self.encoder = PointNetEncoder(self.cfg.hidden, self.cfg.feature)
        self.occupancy = nn.Dense(self.cfg.grid ** 3)
        self.quality = nn.Dense(2)

    def __call__(self, x, mask):
        f = self.encoder(x, mask)
        h = nn.relu(f)
        return f, self.occupancy(h), self.quality(h)


def crop(points: jax.Array, valid: jax.Array, tip: jax.Array, rot: jax.Array,
         cfg: EncoderConfig = EncoderConfig()) -> tuple[jax.Array, jax.Array]:
    """The ``n_crop`` nearest valid points within ``radius`` of a grasp, in its frame / radius."""
    dist = jnp.where(valid, jnp.linalg.norm(points - tip, axis=-1), jnp.inf)
    neg, idx = jax.lax.top_k(-dist, cfg.n_crop)
    return ((points[idx] - tip) @ rot) / cfg.radius, -neg < cfg.radius


def occupancy(local: jax.Array, mask: jax.Array, grid: int) -> jax.Array:
    """(grid³,) occupied cells of the crop cube [−1, 1]³."""
    cell = jnp.clip(((local + 1) / 2 * grid).astype(jnp.int32), 0, grid - 1)
    flat = (cell[:, 0] * grid + cell[:, 1]) * grid + cell[:, 2]
    return jnp.zeros(grid ** 3).at[flat].max(mask.astype(jnp.float32))


def init_encoder(key: jax.Array, cfg: EncoderConfig = EncoderConfig()):
    """Parameters of :class:`PretextModel` (the encoder's are ``params["params"]["encoder"]``)."""
    x = jnp.zeros((1, cfg.n_crop, 3))
    return PretextModel(cfg).init(key, x, jnp.ones((1, cfg.n_crop), bool))


def features(params, points: jax.Array, valid: jax.Array, grasps: Grasps,
             cfg: EncoderConfig = EncoderConfig()) -> jax.Array:
    """(…, 256) features of ``grasps`` (any batch shape) in one cloud (points (N, 3))."""
    local, mask = jax.vmap(lambda t, r: crop(points, valid, t, r, cfg))(
        grasps.tip.reshape(-1, 3), grasps.rot.reshape(-1, 3, 3))
    f = PretextModel(cfg).apply(params, local, mask)[0]
    return f.reshape(grasps.tip.shape[:-1] + (cfg.feature,))


def pretext_loss(params, local, mask, seen, valid, score, cfg: EncoderConfig = EncoderConfig()):
    """Occupancy BCE of the full crop from the ``seen`` points + quality BCE / smooth-L1."""
    occ = jax.vmap(lambda l, m: occupancy(l, m, cfg.grid))(local, mask)
    _, occ_logit, q = PretextModel(cfg).apply(params, local, mask & seen)
    l_occ = optax.sigmoid_binary_cross_entropy(occ_logit, occ).mean()
    l_valid = optax.sigmoid_binary_cross_entropy(q[:, 0], valid.astype(jnp.float32)).mean()
    l_score = jnp.sum(valid * optax.huber_loss(q[:, 1], score, delta=0.1))
    l_score = l_score / jnp.maximum(valid.sum(), 1)
    return l_occ + l_valid + l_score, (l_occ, l_valid, l_score)


def train_encoder(key: jax.Array, clouds: Cloud, cands: Grasps | None = None,
                  cfg: EncoderConfig = EncoderConfig()):
    """Self-supervised training on a batch of clouds (S, N) and their :func:`candidates` (S, C),
    computed here when not given: ``→ (params, losses (steps, 4))``, columns total, occupancy,
    validity, score. One jittable program (a ``lax.scan``)."""
    k_init, k_cand, k_steps = jax.random.split(key, 3)
    params = init_encoder(k_init, cfg)
    s = clouds.points.shape[0]
    cand = cands if cands is not None else jax.vmap(
        lambda k, c: candidates(k, c.points, c.normals, c.valid, cfg.grasp_cfg))(
        jax.random.split(k_cand, s), clouds)
    c = cand.valid.shape[1]
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), cand)
    good = jnp.argsort(~flat.valid)                  # valid candidates first
    n_good, n_all = jnp.maximum(flat.valid.sum(), 1), flat.valid.size
    opt = optax.adam(cfg.lr)

    def step(carry, k):
        params, opt_state = carry
        k_good, k_any, k_seen = jax.random.split(k, 3)
        half = cfg.batch // 2
        idx = jnp.concatenate([good[jax.random.randint(k_good, (half,), 0, n_good)],
                               jax.random.randint(k_any, (cfg.batch - half,), 0, n_all)])
        scene = idx // c
        local, mask = jax.vmap(lambda si, t, r: crop(clouds.points[si], clouds.valid[si], t, r,
                                                     cfg))(scene, flat.tip[idx], flat.rot[idx])
        seen = jax.random.uniform(k_seen, mask.shape) < cfg.keep
        (loss, parts), grads = jax.value_and_grad(pretext_loss, has_aux=True)(
            params, local, mask, seen, flat.valid[idx], flat.score[idx], cfg)
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), jnp.stack([loss, *parts])

    (params, _), losses = jax.lax.scan(step, (params, opt.init(params)),
                                       jax.random.split(k_steps, cfg.steps))
    return params, losses

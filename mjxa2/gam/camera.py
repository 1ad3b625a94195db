"""Simulated depth cameras over the workspace: a partial point cloud of the target geoms with
analytic normals, the grasp sampler's input (thesis 6.3.1; :mod:`mjxa2.gam.grasp_sampler` says
what replaces GraspNet).

* :func:`point_cloud`: simulated depth cameras looking down at the workspace centre, a grid of
  ``mjx.ray`` rays per view; only hits on the target geoms (the hooks) are kept — the table
  occludes but is dropped, the gripper is ignored (as if the arm were out of view). Normals are
  **analytic**: every hook part is a box, so the normal of a hit is the box face whose
  size-normalised local coordinate is largest (exact, noise-free; a real sensor would estimate
  them from neighbours).

Deviations from GraspNet (thesis 6.3.1) and what they mean:

* Several oblique views are fused (default 4, elevation 55°, azimuths 45°, 135°, 225°, 315°):
  a single depth image of 0.014 m thick parts hides the face opposite every visible side face, so
  an analytic antipodal test would hardly ever see both contacts. GraspNet infers the hidden side
  from learned shape priors; here the cloud is still partial (bottoms and occluded faces unseen).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from envs_mjx.hooks.hook_scene import CENTRE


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


@struct.dataclass
class Cloud:
    """A point cloud; ``geom`` (the hit geom id, −1 for none) is for labels and tests only."""

    points: jax.Array     # (N, 3)
    normals: jax.Array    # (N, 3) outward unit normals
    valid: jax.Array      # (N,) bool
    geom: jax.Array       # (N,) int32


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

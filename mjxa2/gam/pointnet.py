"""The grasp's scene feature: a small self-supervised PointNet over the cloud around the grasp
(thesis 6.3.1–6.3.2; :mod:`mjxa2.gam.grasp_sampler` says what replaces GraspNet).

* :class:`PointNetEncoder` / :func:`features`: the cloud within ``radius`` of the grasp, in the
  grasp frame, through a shared MLP (64-128-256) and a max-pool: the 256-d feature of GAP's input
  (thesis 6.3.2). **Training** (:func:`train_encoder`) is self-supervised, no downstream labels:
  from the feature of a crop seen through a random half of its points, small heads predict (i)
  the occupancy of a 4×4×4 grid over the full crop (masked-point completion, a stand-in for
  GraspNet's point auto-encoder) and (ii) the geometric grasp quality of the candidate (valid:
  BCE; score: smooth-L1 on valid ones), candidates drawn half from the valid, half uniformly.

Deviations from GraspNet (thesis 6.3.1) and what they mean:

* The feature is local (a crop around each grasp) and learned from geometry only, where
  GraspNet's is its backbone's seed feature, trained on real grasp labels of 88 objects.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from mjxa2.gam.camera import Cloud
from mjxa2.gam.grasp_sampler import GraspConfig, Grasps, candidates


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

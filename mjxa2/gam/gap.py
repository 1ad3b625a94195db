"""General action-consequence prediction (GAP) and the grasp filter MAGF (thesis 6.3.2).

GAP maps a grasp — position (3), flattened rotation matrix (9) and the 256-d point-cloud
feature around it — to three predicted consequences of manipulating from that grasp with the
manipulation policy: ``y1`` the grasped hook is separated (probability), ``y2`` it is dropped
(probability) and ``y3`` the mean movement of the other hooks. A 512-512-256 ReLU MLP, sigmoid
heads trained with binary cross-entropy for y1 and y2, a linear head with smooth-L1 for y3,
Adam 1e-3, batch 1024, 10000 steps (thesis 6.3.2; original-code-notes.md). One addition: the
inputs are standardised with the training set's mean and std (std floor 0.01, clipped to ±5, as
the RL input normaliser; kept with the parameters), since grasp positions (~0.1 m) and
features (~1) differ in scale by an order of magnitude.

MAGF keeps the grasps whose predictions afford the intents (ϵ = 0, thesis Definition 2):

* I:   ``y1_min ≤ ỹ1``        (separation probability at least the intent),
* II:  ``ỹ3 ≤ y3_max``        (other hooks move at most the intent),
* III: both.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjxa2.core.nets import MLP

STRATEGIES = ("I", "II", "III")


@dataclasses.dataclass(frozen=True)
class GAPConfig:
    """GAP training settings (thesis 6.3.2)."""

    hidden: tuple[int, ...] = (512, 512, 256)
    """MLP hidden layers"""
    learning_rate: float = 1e-3
    """Adam step size"""
    batch_size: int = 1024
    """grasps per step"""
    steps: int = 10000
    """optimisation steps"""


class Labels(NamedTuple):
    separated: jax.Array   # (N,) 0/1
    dropped: jax.Array     # (N,) 0/1
    movement: jax.Array    # (N,) mean movement of the non-grasped hooks (m)


def grasp_input(position: jax.Array, rotation: jax.Array, feature: jax.Array) -> jax.Array:
    """``[p (3) ‖ vec(R) (9) ‖ feature]`` per grasp."""
    return jnp.concatenate([position, rotation.reshape(*rotation.shape[:-2], 9), feature], -1)


def model(config: GAPConfig = GAPConfig()) -> nn.Module:
    """The GAP network; outputs ``(logit y1, logit y2, y3)``."""
    return MLP(hidden=config.hidden, out=3)


def _apply(params, net, x):
    return net.apply(params["net"], jnp.clip((x - params["mean"]) / params["std"], -5.0, 5.0))


def loss_fn(params, net, x, labels: Labels):
    """BCE(y1) + BCE(y2) + smooth-L1(y3)."""
    out = _apply(params, net, x)
    bce = optax.sigmoid_binary_cross_entropy
    parts = {"separated": jnp.mean(bce(out[:, 0], labels.separated)),
             "dropped": jnp.mean(bce(out[:, 1], labels.dropped)),
             "movement": jnp.mean(optax.huber_loss(out[:, 2], labels.movement, delta=1.0))}
    return sum(parts.values()), parts


def train(key: jax.Array, x: jax.Array, labels: Labels, config: GAPConfig = GAPConfig()):
    """Fit GAP on ``x`` (N, D) in one jitted scan; returns ``(params, losses per step)``."""
    net = model(config)
    opt = optax.adam(config.learning_rate)
    k_init, k_batch = jax.random.split(key)
    params = {"net": net.init(k_init, x[:1]), "mean": jnp.mean(x, 0),
              "std": jnp.maximum(jnp.std(x, 0), 1e-2)}

    def step(carry, k):
        net_params, opt_state = carry
        idx = jax.random.randint(k, (config.batch_size,), 0, x.shape[0])
        (loss, _), g = jax.value_and_grad(loss_fn, has_aux=True)(
            params | {"net": net_params}, net, x[idx], jax.tree.map(lambda a: a[idx], labels))
        updates, opt_state = opt.update(g["net"], opt_state, net_params)
        return (optax.apply_updates(net_params, updates), opt_state), loss

    net_params = params["net"]
    run = jax.jit(lambda p, ks: jax.lax.scan(step, (p, opt.init(p)), ks))
    (net_params, _), losses = run(net_params, jax.random.split(k_batch, config.steps))
    return params | {"net": net_params}, losses


def predict(params, x: jax.Array, config: GAPConfig = GAPConfig()) -> Labels:
    """Predicted consequences: probabilities for y1, y2 and the movement y3."""
    out = _apply(params, model(config), x)
    return Labels(jax.nn.sigmoid(out[:, 0]), jax.nn.sigmoid(out[:, 1]), out[:, 2])


def keep(pred: Labels, strategy: str, y1_min: float = 0.5, y3_max: float = 0.01) -> jax.Array:
    """MAGF: boolean mask of the grasps kept by strategy I, II or III."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown filter {strategy!r}; valid: {', '.join(STRATEGIES)}")
    ok1 = pred.separated >= y1_min
    ok2 = pred.movement <= y3_max
    return {"I": ok1, "II": ok2, "III": ok1 & ok2}[strategy]


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (Mann–Whitney U with mid-ranks for ties)."""
    score, label = np.asarray(score, np.float64), np.asarray(label).astype(bool)
    n_pos, n_neg = label.sum(), (~label).sum()
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(score, kind="mergesort")
    ranks = np.empty(len(score))
    s = score[order]
    i = 0
    while i < len(s):                         # mid-ranks over runs of equal scores
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1
        i = j + 1
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))

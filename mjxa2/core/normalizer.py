"""Input normalisation from running statistics of everything observed (thesis 4.3.1), via
brax's ``running_statistics``; inputs are clipped to ±5 as in the authors' code."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics

CLIP = 5.0
STD_MIN = 1e-2  # the HER normaliser's eps: constant features map to 0, not to ±clip


def init(size: int) -> running_statistics.RunningStatisticsState:
    """Empty statistics; every leaf strongly typed (brax's ``std_eps`` default, a Python float,
    would be weak-typed in a jitted state and strong in a restored checkpoint: the resumed
    epoch would be a different program, compiled again)."""
    return running_statistics.init_state(jnp.zeros((size,), jnp.float32),
                                         std_eps=jnp.float32(0.0))


def update(state, batch: jax.Array, weights: jax.Array | None = None):
    """Add the rows of ``batch[..., size]`` (weighted 0/1 by ``weights[...]``)."""
    flat = batch.reshape(-1, batch.shape[-1])
    w = None if weights is None else weights.reshape(-1).astype(jnp.float32)
    return running_statistics.update(state, flat, weights=w, std_min_value=STD_MIN)


def normalize(state, x: jax.Array) -> jax.Array:
    return running_statistics.normalize(x, state, max_abs_value=CLIP)

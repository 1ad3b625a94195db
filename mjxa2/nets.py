"""flax.linen networks (thesis 4.3.1: ReLU hidden layers, tanh actor outputs, linear critics)."""

from __future__ import annotations

from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

orthogonal = nn.initializers.orthogonal


class MLP(nn.Module):
    """ReLU MLP with a linear output layer."""

    hidden: Sequence[int]
    out: int
    kernel_init: Callable = nn.linear.default_kernel_init

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for h in self.hidden:
            x = nn.relu(nn.Dense(h, kernel_init=self.kernel_init)(x))
        return nn.Dense(self.out, kernel_init=self.kernel_init)(x)


class QNetwork(MLP):
    """Goal-conditioned Q(s, g, ·) over discrete actions: input ``[obs ‖ goal]``."""


class DeterministicActor(nn.Module):
    """π(s, g) ∈ [−1, 1]^A (DDPG): tanh on the last layer."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, x):
        return jnp.tanh(MLP(self.hidden, self.action_size, orthogonal(jnp.sqrt(2.0)))(x))


class GaussianActor(nn.Module):
    """Mean and log-std of the pre-tanh Gaussian of a tanh-Gaussian policy (SAC)."""

    hidden: Sequence[int]
    action_size: int
    log_std_range: tuple[float, float] = (-6.0, 1.0)

    @nn.compact
    def __call__(self, x):
        out = MLP(self.hidden, 2 * self.action_size, orthogonal(jnp.sqrt(2.0)))(x)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, *self.log_std_range)


def _stacked(init: Callable, n: int) -> Callable:
    """``n`` independent draws of ``init`` stacked on a leading axis (one QR per head, not a
    batched one: see loop.vmapped on batched QR decompositions on the CPU)."""
    def draw(key, shape, dtype=jnp.float32):
        return jnp.stack([init(k, shape[1:], dtype) for k in jax.random.split(key, n)])
    return draw


class TwinCritic(nn.Module):
    """Two independent Q(s, g, a) heads on ``[obs ‖ goal ‖ action]``; returns ``(..., 2)``.

    The heads are computed together — each layer's weights stacked as ``(2, in, out)`` — so a
    layer is one batched matmul for both heads instead of two (half the small kernels of an
    update on a GPU); each head is the ReLU MLP of :class:`MLP`."""

    hidden: Sequence[int]
    heads: int = 2

    @nn.compact
    def __call__(self, x, action):
        h = jnp.concatenate([x, action], axis=-1)
        init = _stacked(orthogonal(jnp.sqrt(2.0)), self.heads)
        sizes = (*self.hidden, 1)
        for i, size in enumerate(sizes):
            kernel = self.param(f"kernel_{i}", init, (self.heads, h.shape[-1], size))
            bias = self.param(f"bias_{i}", nn.initializers.zeros, (self.heads, size))
            h = (jnp.einsum("...i,hio->...ho", h, kernel) if i == 0
                 else jnp.einsum("...hi,hio->...ho", h, kernel)) + bias
            if i < len(sizes) - 1:
                h = nn.relu(h)
        return h[..., 0]

"""flax.linen networks (thesis 4.3.1: ReLU hidden layers, tanh actor outputs, linear critics).

The actor-critic networks are orthogonally initialised with gain ``gain`` on every layer, biases
0; the A2 authors' ``orthogonal_init`` (DRL_Implementation ``networks_mlp.py``) uses gain 1.
"""

from __future__ import annotations

from typing import Callable, Sequence

import flax.linen as nn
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
    gain: float = 2.0 ** 0.5

    @nn.compact
    def __call__(self, x):
        return jnp.tanh(MLP(self.hidden, self.action_size, orthogonal(self.gain))(x))


class GaussianActor(nn.Module):
    """Mean and log-std of the pre-tanh Gaussian of a tanh-Gaussian policy (SAC)."""

    hidden: Sequence[int]
    action_size: int
    log_std_range: tuple[float, float] = (-6.0, 1.0)
    gain: float = 2.0 ** 0.5

    @nn.compact
    def __call__(self, x):
        out = MLP(self.hidden, 2 * self.action_size, orthogonal(self.gain))(x)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, *self.log_std_range)


class TwinCritic(nn.Module):
    """Two independent Q(s, g, a) heads on ``[obs ‖ goal ‖ action]``; returns ``(..., 2)``."""

    hidden: Sequence[int]
    gain: float = 2.0 ** 0.5

    @nn.compact
    def __call__(self, x, action):
        xa = jnp.concatenate([x, action], axis=-1)
        qs = [MLP(self.hidden, 1, orthogonal(self.gain))(xa)[..., 0] for _ in range(2)]
        return jnp.stack(qs, axis=-1)

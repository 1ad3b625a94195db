"""flax.linen networks (thesis 4.3.1: ReLU hidden layers, no output activation for critics)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp


class MLP(nn.Module):
    """ReLU MLP with a linear output layer."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out)(x)


class QNetwork(MLP):
    """Goal-conditioned Q(s, g, ·) over discrete actions: input ``[obs ‖ goal]``."""

"""Pieces shared by the actor-critic agents: config fields, input normalisation, the clipped
twin-critic target (thesis 4.3.1: min of the twin critics, targets clipped to [−50, 0])."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjxa2.core import normalizer


@dataclasses.dataclass(frozen=True)
class ActorCriticConfig:
    """Settings shared by DDPG and SAC (thesis 4.3.1 and original-code-notes.md)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """actor and critic hidden layers"""
    learning_rate: float = 1e-3
    """Adam step size of every network (the sweepable leaf)"""
    gamma: float = 0.98
    """discount γ"""
    tau: float = 0.05
    """Polyak rate of the target networks"""
    value_clip: tuple[float, float] = (-50.0, 0.0)
    """targets are clipped into this range"""
    init_gain: float = 2.0 ** 0.5
    """orthogonal-init gain of every actor and critic layer: √2 here (the UOF agents keep it);
    the A2 agents (``agents.make``) use :data:`A2_INIT_GAIN`, the authors' gain 1"""


A2_INIT_GAIN = 1.0
"""the A2 authors' ``orthogonal_init`` (DRL_Implementation ``networks_mlp.py``): every layer's
weight ``nn.init.orthogonal_`` with its default gain 1, biases 0"""


class ActorCritic(NamedTuple):
    """Pure functions of an actor-critic agent; the loop vmaps them over members."""
    config: ActorCriticConfig
    init: callable
    act: callable
    update: callable
    observe: callable
    exploration: callable
    critic_loss: callable
    actor_loss: callable


def inputs(norm, obs, goal):
    """Normalised network input ``[s ‖ g]``."""
    return normalizer.normalize(norm, jnp.concatenate([obs, goal], -1))


def observe(state, obs, achieved_goal, weights):
    """Add observed ``[s ‖ g]`` to the normaliser of ``state`` (any agent with ``.norm``)."""
    x = jnp.concatenate([obs, achieved_goal], -1)
    return state.replace(norm=normalizer.update(state.norm, x, weights))


def clipped_target(reward, discount, next_q, gamma, value_clip):
    """``clip(r + γ d q', lo, hi)`` without gradient."""
    lo, hi = value_clip
    return jax.lax.stop_gradient(jnp.clip(reward + gamma * discount * next_q, lo, hi))


def twin_critic_loss(q_pair, target):
    """Mean squared TD error of both critics (Eq. 4.3 / 4.5), summed over the twins."""
    return jnp.mean(jnp.sum(0.5 * (q_pair - target[:, None]) ** 2, axis=-1))

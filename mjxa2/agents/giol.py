"""The universal high-level policy of UOF, trained by goal-conditioned intra-option learning
(GIOL, thesis 5.3.3, Eq. 5.4–5.5) with the authors' settings (original-code-notes.md, UOF).

A goal-conditioned twin Q over the I subtask actions, ``Q(s, g_H, ·)``. Every high-level
transition ``(s, g_H, a_H, r_H, b, s')`` is used, whether or not the option terminated:
``b`` = 1 when the low-level goal of ``a_H`` is achieved in ``s'``. The target is the option
value upon arrival (Eq. 5.4), with the min of the twin target networks for ``q̃⁻``:

    ũ = (1 − b) q̃⁻(s', g_H, a_H) + b max_a' q̃⁻(s', g_H, a')
    y = clip(r_H + γ d ũ, −50, 0)                                 (Eq. 5.5, target clipped)

``d`` is the transition's bootstrap mask: 0 at the training episode's time limit in the UOF loop
(the authors' ``1 − time_done``, :class:`mjxa2.uof.framework.UOFConfig`), 1 elsewhere.

smooth-L1 loss of both heads, Adam 1e-3, Polyak τ 0.1 after every gradient step; ε-greedy
decayed exponentially per episode from 1.0 towards 0.02 with β_ε = 30000 episodes (the
authors' ``ExpDecayGreedy``). The UOF loop acts with the target heads (``optor_target``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxa2.core import explore, normalizer
from mjxa2.agents import common
from mjxa2.core.nets import QNetwork


@dataclasses.dataclass(frozen=True)
class GIOLConfig:
    """High-level Q hyper-parameters (thesis 5.4, original-code-notes.md UOF)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """hidden layers of each Q head"""
    learning_rate: float = 1e-3
    """Adam step size"""
    gamma: float = 0.98
    """discount γ"""
    tau: float = 0.1
    """Polyak rate of the target heads"""
    value_clip: tuple[float, float] = (-50.0, 0.0)
    """target range (the authors' ``HIGH_LEVEL_CLIP_VALUE`` = −50, config/config_uof.py)"""
    epsilon_start: float = 1.0
    """ε of the first episode"""
    epsilon_end: float = 0.02
    """ε that the decay tends to"""
    epsilon_episodes: float = 30000.0
    """β_ε, in episodes, of the exponential decay (thesis 5.4.1; the authors' ``ExpDecayGreedy``)"""


class HighTransition(NamedTuple):
    """One high-level step: ``b`` = 1 where the chosen option's low-level goal is achieved in
    ``next_obs`` (the deterministic termination of Eq. 5.4)."""
    obs: jax.Array
    goal: jax.Array
    action: jax.Array
    reward: jax.Array
    option_done: jax.Array
    next_obs: jax.Array
    discount: jax.Array


@struct.dataclass
class GIOLState:
    params: dict          # twin heads, stacked on a leading axis of 2
    target_params: dict
    opt_state: optax.OptState
    norm: normalizer.running_statistics.RunningStatisticsState


class Agent(NamedTuple):
    config: GIOLConfig
    init: callable
    act: callable
    update: callable
    observe: callable
    epsilon: callable
    td_loss: callable
    q_values: callable


def arrival_value(q_next: jax.Array, action: jax.Array, option_done: jax.Array) -> jax.Array:
    """Eq. 5.4: ``(1 − b) q(s', a) + b max_a' q(s', a')`` for ``q_next`` of shape (B, I)."""
    q_a = jnp.take_along_axis(q_next, action[:, None].astype(jnp.int32), axis=-1)[:, 0]
    return (1.0 - option_done) * q_a + option_done * jnp.max(q_next, axis=-1)


def giol_target(batch: HighTransition, q_next_twin: jax.Array, gamma: float,
                value_clip: tuple[float, float]) -> jax.Array:
    """Eq. 5.5's target from the twin target heads ``q_next_twin`` (2, B, I): min over the
    twins, option value upon arrival, clipped."""
    u = arrival_value(jnp.min(q_next_twin, axis=0), batch.action, batch.option_done)
    return common.clipped_target(batch.reward, batch.discount, u, gamma, value_clip)


def make_giol(obs_size: int, goal_size: int, num_options: int,
              config: GIOLConfig = GIOLConfig()) -> Agent:
    net = QNetwork(hidden=config.hidden, out=num_options)
    optimizer = optax.adam(config.learning_rate)

    def init(key: jax.Array) -> GIOLState:
        x = jnp.zeros((1, obs_size + goal_size))
        params = jax.vmap(lambda k: net.init(k, x))(jax.random.split(key, 2))
        return GIOLState(params=params, target_params=params, opt_state=optimizer.init(params),
                         norm=normalizer.init(obs_size + goal_size))

    def q_twin(params, norm, obs, goal):
        """(2, B, I) values of both heads."""
        x = common.inputs(norm, obs, goal)
        return jax.vmap(lambda p: net.apply(p, x))(params)

    def q_values(state: GIOLState, obs, goal):
        """(B, I) min of the twin heads: what the greedy policy maximises."""
        return jnp.min(q_twin(state.params, state.norm, obs, goal), axis=0)

    def act(state: GIOLState, obs, goal, key, epsilon=None):
        """ε-greedy subtask over the min of the twin heads; ``epsilon=None`` is greedy."""
        q = q_values(state, obs, goal)
        if epsilon is None:
            return jnp.argmax(q, axis=-1).astype(jnp.int32)
        return explore.epsilon_greedy(key, q, epsilon)

    def td_loss(params, target_params, norm, batch: HighTransition):
        y = giol_target(batch, q_twin(target_params, norm, batch.next_obs, batch.goal),
                        config.gamma, config.value_clip)
        q = q_twin(params, norm, batch.obs, batch.goal)
        idx = jnp.broadcast_to(batch.action[None, :, None].astype(jnp.int32), (2, len(y), 1))
        q_a = jnp.take_along_axis(q, idx, axis=-1)[..., 0]
        return jnp.sum(jnp.mean(optax.huber_loss(q_a, y[None], delta=1.0), axis=-1)), jnp.mean(q_a)

    def update(state: GIOLState, batch: HighTransition):
        (loss, q_mean), grads = jax.value_and_grad(td_loss, has_aux=True)(
            state.params, state.target_params, state.norm, batch)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        target = optax.incremental_update(params, state.target_params, config.tau)
        return (state.replace(params=params, target_params=target, opt_state=opt_state),
                {"loss": loss, "q": q_mean})

    def epsilon(episodes: jax.Array) -> jax.Array:
        """Episode-wise exponential decay, ε = ε_end + (ε_start − ε_end)·exp(−k / β_ε) after k
        episodes (thesis 5.4.1)."""
        decay = jnp.exp(-jnp.asarray(episodes, jnp.float32) / config.epsilon_episodes)
        return config.epsilon_end + (config.epsilon_start - config.epsilon_end) * decay

    return Agent(config, init, act, update, common.observe, epsilon, td_loss, q_values)

"""The GAM manipulation DQN (thesis 6.3.3 "Training and network"; original-code-notes.md, "GAM").

Not goal-conditioned, twin Q networks: ``y = r + γ d max_a' min_j Q⁻_j(s', a')``, smooth-L1 loss
of both ``Q_j(s, a)`` against it (summed over the twins), Adam 1e-4, the target networks a hard
copy of the online ones every ``target_period`` = 1000 updates, ε-greedy on ``min_j Q_j`` with ε
linear from 1.0 to 0.05 over 50000 env steps, random actions for the first 2000 (warm-up)
steps, one update per env step, 256×3 ReLU MLPs, batch 128, γ 0.99 (the loop is
:mod:`mjxa2.gam.policy`).

Choices not in the thesis: the smooth-L1 loss (as the chapter-4 DQN, :mod:`mjxa2.agents.dqn`), no
target clipping (returns lie in about [−12, 10]); observations are normalised by running
statistics (``normalize``, as every other agent here: keypoints differ by centimetres while
quaternions span ±1); actions are chosen with the online networks.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxa2.core import explore, normalizer
from mjxa2.core.nets import QNetwork
from mjxa2.core.replay import Transition


@dataclasses.dataclass(frozen=True)
class GamDQNConfig:
    """Manipulation-DQN hyper-parameters (thesis 6.3.3 and original-code-notes.md)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """hidden layers of each Q network"""
    learning_rate: float = 1e-4
    """Adam step size"""
    gamma: float = 0.99
    """discount γ"""
    batch_size: int = 128
    """transitions per update"""
    buffer_size: int = 1_000_000
    """replay capacity (transitions)"""
    epsilon_start: float = 1.0
    """ε at the first env step"""
    epsilon_end: float = 0.05
    """ε after ``epsilon_steps``"""
    epsilon_steps: int = 50_000
    """env steps of the linear ε decay"""
    warmup_steps: int = 2_000
    """env steps of random actions before the first update"""
    target_period: int = 1_000
    """updates between hard copies of the online into the target networks"""
    normalize: bool = True
    """normalise observations by running statistics (not in the thesis)"""


@struct.dataclass
class GamDQNState:
    params: dict              # twin parameters, leading axis 2
    target_params: dict
    opt_state: optax.OptState
    norm: normalizer.running_statistics.RunningStatisticsState
    updates: jax.Array        # () int32 gradient steps taken


class GamAgent(NamedTuple):
    """Pure functions of the manipulation DQN; the loop vmaps them over seeds."""
    config: GamDQNConfig
    init: callable
    q_values: callable
    act: callable
    update: callable
    observe: callable
    epsilon: callable
    td_loss: callable


def make_gam_dqn(obs_size: int, num_actions: int,
                 config: GamDQNConfig = GamDQNConfig()) -> GamAgent:
    net = QNetwork(hidden=config.hidden, out=num_actions)
    optimizer = optax.adam(config.learning_rate)

    def init(key: jax.Array) -> GamDQNState:
        params = jax.vmap(lambda k: net.init(k, jnp.zeros((1, obs_size))))(jax.random.split(key))
        return GamDQNState(params=params, target_params=params, opt_state=optimizer.init(params),
                           norm=normalizer.init(obs_size), updates=jnp.zeros((), jnp.int32))

    def q_values(params, norm, obs):
        """(2, ..., A) Q values of both networks."""
        x = normalizer.normalize(norm, obs) if config.normalize else obs
        return jax.vmap(net.apply, in_axes=(0, None))(params, x)

    def act(state: GamDQNState, obs, key, epsilon=None):
        """ε-greedy on min_j Q_j; ``epsilon=None`` is the greedy test policy."""
        q = jnp.min(q_values(state.params, state.norm, obs), axis=0)
        if epsilon is None:
            return jnp.argmax(q, axis=-1).astype(jnp.int32)
        return explore.epsilon_greedy(key, q, epsilon)

    def td_loss(params, target_params, norm, batch: Transition):
        """Smooth-L1 TD loss of both networks against the twin-min target."""
        q_next = jnp.min(q_values(target_params, norm, batch.next_obs), axis=0)
        y = batch.reward + config.gamma * batch.discount * jnp.max(q_next, axis=-1)
        y = jax.lax.stop_gradient(y)
        q = q_values(params, norm, batch.obs)
        a = batch.action.astype(jnp.int32)
        q_a = jnp.take_along_axis(q, jnp.broadcast_to(a[None, :, None], q.shape[:2] + (1,)),
                                  axis=-1)[..., 0]
        loss = jnp.sum(jnp.mean(optax.huber_loss(q_a, y[None], delta=1.0), axis=-1))
        return loss, jnp.mean(q_a)

    def update(state: GamDQNState, batch: Transition):
        """One Adam step; the target networks copied after every ``target_period``-th."""
        (loss, q_mean), grads = jax.value_and_grad(td_loss, has_aux=True)(
            state.params, state.target_params, state.norm, batch)
        upd, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, upd)
        n = state.updates + 1
        copy = n % config.target_period == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), params, state.target_params)
        return (state.replace(params=params, target_params=target, opt_state=opt_state,
                              updates=n), {"loss": loss, "q": q_mean})

    def observe(state: GamDQNState, obs, weights=None):
        """Add observations to the normaliser."""
        return state.replace(norm=normalizer.update(state.norm, obs, weights))

    def epsilon(env_steps):
        """ε: 1 during the warm-up, then linear from ``epsilon_start`` to ``epsilon_end``."""
        k = jnp.asarray(env_steps, jnp.float32)
        frac = jnp.clip(k / config.epsilon_steps, 0.0, 1.0)
        eps = config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
        return jnp.where(k < config.warmup_steps, 1.0, eps)

    return GamAgent(config, init, q_values, act, update, observe, epsilon, td_loss)

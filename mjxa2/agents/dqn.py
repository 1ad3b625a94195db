"""Goal-conditioned DQN (thesis Eq. 4.3) with the authors' settings.

``y = clip(r + γ d max_a' Q⁻(s', a', g), −50, 0)``, smooth-L1 loss on ``Q(s, a, g) − y``,
Adam, Polyak-averaged target network after every gradient step, inputs ``[s ‖ g]`` as they
are (``normalize``: by running statistics instead), orthogonal init (``init``). Exploration: ε-greedy with the exponential decay of thesis 4.2.4 or the
adaptive ε of Eq. 4.8.

As in the authors' ``dqn_her_ta2.py``, actions are chosen with the target network
(``act_with_target``); set it False for the textbook online-network choice.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxa2.core import explore, normalizer
from mjxa2.agents import common
from mjxa2.core.nets import QNetwork
from mjxa2.core.replay import Transition


INITS = ("orthogonal", "lecun")


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """DQN hyper-parameters (thesis 4.3.1 and original-code-notes.md)."""

    hidden: tuple[int, ...] = (64, 128, 64)
    """Q-network hidden layers"""
    learning_rate: float = 1e-3
    """Adam step size (a pytree leaf: sweepable with --grid lr=...)"""
    gamma: float = 0.98
    """discount γ"""
    tau: float = 0.05
    """Polyak rate of the target network, applied after every gradient step"""
    value_clip: tuple[float, float] = (-50.0, 0.0)
    """targets are clipped into this range"""
    epsilon_start: float = 1.0
    """ε upper bound (baseline start, Eq. 4.8 ε_start)"""
    epsilon_end: float = 0.05
    """ε lower bound"""
    epsilon_decay: float = 5e5
    """β of the baseline exponential decay, in env steps"""
    act_with_target: bool = True
    """choose actions with the target network, as the authors' code"""
    normalize: bool = False
    """normalise ``[s ‖ g]`` by running statistics; the authors' ``dqn_her_ta2.py`` feeds the raw
    inputs to its networks (its ``normalizer`` is never applied), so False"""
    init: str = "orthogonal"
    """``orthogonal``: every layer's weights orthogonal with gain 1, biases 0 (the authors'
    ``Critic`` with DRL_Implementation's ``orthogonal_init``); ``lecun``: flax's default"""


@struct.dataclass
class DQNState:
    params: dict
    target_params: dict
    opt_state: optax.OptState
    norm: normalizer.running_statistics.RunningStatisticsState


class Agent(NamedTuple):
    """Pure functions of one agent; the loop vmaps them over seeds and grid members."""
    config: DQNConfig
    init: callable
    act: callable
    update: callable
    observe: callable
    exploration: callable
    td_loss: callable


def make_dqn(obs_size: int, goal_size: int, num_actions: int,
             config: DQNConfig = DQNConfig()) -> Agent:
    if config.init not in INITS:
        raise ValueError(f"unknown init {config.init!r}; valid: {', '.join(INITS)}")
    kernel_init = (nn.initializers.orthogonal(1.0) if config.init == "orthogonal"
                   else nn.linear.default_kernel_init)
    net = QNetwork(hidden=config.hidden, out=num_actions, kernel_init=kernel_init)
    optimizer = optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate)
    lo, hi = config.value_clip

    def init(key: jax.Array, learning_rate: jax.Array | None = None) -> DQNState:
        params = net.init(key, jnp.zeros((1, obs_size + goal_size)))
        opt_state = optimizer.init(params)
        if learning_rate is not None:
            opt_state.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
        return DQNState(params=params, target_params=params, opt_state=opt_state,
                        norm=normalizer.init(obs_size + goal_size))

    def q_values(params, norm, obs, goal):
        if config.normalize:
            return net.apply(params, common.inputs(norm, obs, goal))
        return net.apply(params, jnp.concatenate([obs, goal], -1))

    def act(state: DQNState, obs, goal, key, epsilon=None):
        """ε-greedy action(s); ``epsilon=None`` is the greedy test policy."""
        params = state.target_params if config.act_with_target else state.params
        q = q_values(params, state.norm, obs, goal)
        if epsilon is None:
            return jnp.argmax(q, axis=-1).astype(jnp.int32)
        return explore.epsilon_greedy(key, q, epsilon)

    def td_loss(params, target_params, norm, batch: Transition):
        """Smooth-L1 TD loss of Eq. 4.3 (with the authors' clipped target)."""
        q_next = q_values(target_params, norm, batch.next_obs, batch.goal)
        y = batch.reward + config.gamma * batch.discount * jnp.max(q_next, axis=-1)
        y = jax.lax.stop_gradient(jnp.clip(y, lo, hi))
        q = q_values(params, norm, batch.obs, batch.goal)
        q_a = jnp.take_along_axis(q, batch.action[:, None].astype(jnp.int32), axis=-1)[:, 0]
        return jnp.mean(optax.huber_loss(q_a, y, delta=1.0)), jnp.mean(q_a)

    def update(state: DQNState, batch: Transition, key=None):
        (loss, q_mean), grads = jax.value_and_grad(td_loss, has_aux=True)(
            state.params, state.target_params, state.norm, batch)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        target = optax.incremental_update(params, state.target_params, config.tau)
        return (state.replace(params=params, target_params=target, opt_state=opt_state),
                {"loss": loss, "q": q_mean})

    def exploration(success: jax.Array, env_steps: jax.Array, adaptive: jax.Array) -> jax.Array:
        """Per-subgoal ε: Eq. 4.8 from the success estimates where ``adaptive``, else the
        baseline exponential decay."""
        ada = explore.adaptive_epsilon(success, config.epsilon_start, config.epsilon_end)
        eps = explore.exp_decay_epsilon(env_steps, config.epsilon_start, config.epsilon_end,
                                        config.epsilon_decay)
        return jnp.where(adaptive, ada, jnp.full(success.shape, eps))

    return Agent(config, init, act, update, common.observe, exploration, td_loss)

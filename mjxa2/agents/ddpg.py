"""Goal-conditioned DDPG (thesis Eq. 4.3–4.4) with twin critics, as the authors' code.

Critic: ``y = clip(r + γ d min_j Q⁻_j(s', π⁻(s', g), g), −50, 0)``, squared TD error on both
critics. Actor: maximise ``min_j Q_j(s, π(s, g), g)``. Polyak τ = 0.05 for actor and critic
targets after every step. Exploration: ε-Gaussian (Eq. 4.9), ε = 0.2, σ = 0.05, or their
adaptive forms ε(1 − S), σ(1 − S) (Eq. 4.10).
"""

from __future__ import annotations

import dataclasses
import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxa2.core import explore, normalizer
from mjxa2.agents import common
from mjxa2.core.nets import DeterministicActor, TwinCritic
from mjxa2.core.replay import Transition


@dataclasses.dataclass(frozen=True)
class DDPGConfig(common.ActorCriticConfig):
    """DDPG hyper-parameters: the shared actor-critic settings plus these."""

    epsilon: float = 0.2
    """ε of ε-Gaussian exploration (upper bound for AE)"""
    sigma: float = 0.05
    """σ of ε-Gaussian exploration (upper bound for AE)"""


@struct.dataclass
class DDPGState:
    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    norm: normalizer.running_statistics.RunningStatisticsState


Agent = common.ActorCritic


def make_ddpg(obs_size: int, goal_size: int, action_size: int,
              config: DDPGConfig = DDPGConfig()) -> Agent:
    actor = DeterministicActor(config.hidden, action_size, gain=config.init_gain)
    critic = TwinCritic(config.hidden, gain=config.init_gain)
    opt = optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate)

    def init(key, learning_rate=None) -> DDPGState:
        k_a, k_c = jax.random.split(key)
        x = jnp.zeros((1, obs_size + goal_size))
        pa, pc = actor.init(k_a, x), critic.init(k_c, x, jnp.zeros((1, action_size)))
        oa, oc = opt.init(pa), opt.init(pc)
        if learning_rate is not None:
            for o in (oa, oc):
                o.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
        return DDPGState(pa, pc, pa, pc, oa, oc, normalizer.init(obs_size + goal_size))

    def act(state: DDPGState, obs, goal, key, params=None):
        """ε-Gaussian action; ``params=None`` is the deterministic test policy."""
        a = actor.apply(state.actor, common.inputs(state.norm, obs, goal))
        if params is None:
            return a
        eps, sigma = params
        return explore.epsilon_gaussian(key, a, eps, sigma)

    def critic_loss(pc, state: DDPGState, b: Transition):
        x, x2 = common.inputs(state.norm, b.obs, b.goal), common.inputs(state.norm, b.next_obs, b.goal)
        q_next = critic.apply(state.target_critic, x2, actor.apply(state.target_actor, x2)).min(-1)
        y = common.clipped_target(b.reward, b.discount, q_next, config.gamma, config.value_clip)
        q = critic.apply(pc, x, b.action)
        return common.twin_critic_loss(q, y), jnp.mean(q)

    def actor_loss(pa, pc, state: DDPGState, b: Transition):
        x = common.inputs(state.norm, b.obs, b.goal)
        return -jnp.mean(critic.apply(pc, x, actor.apply(pa, x)).min(-1))

    def update(state: DDPGState, b: Transition, key=None):
        (lc, q), gc = jax.value_and_grad(critic_loss, has_aux=True)(state.critic, state, b)
        uc, oc = opt.update(gc, state.critic_opt, state.critic)
        pc = optax.apply_updates(state.critic, uc)
        la, ga = jax.value_and_grad(actor_loss)(state.actor, pc, state, b)
        ua, oa = opt.update(ga, state.actor_opt, state.actor)
        pa = optax.apply_updates(state.actor, ua)
        state = state.replace(
            actor=pa, critic=pc, actor_opt=oa, critic_opt=oc,
            target_actor=optax.incremental_update(pa, state.target_actor, config.tau),
            target_critic=optax.incremental_update(pc, state.target_critic, config.tau))
        return state, {"loss": lc, "actor_loss": la, "q": q}

    def exploration(success, env_steps, adaptive):
        """Per-subgoal (ε, σ): Eq. 4.10 where ``adaptive``, else the constant baseline."""
        eps, sigma = explore.adaptive_gaussian(success, config.epsilon, config.sigma)
        full = lambda v: jnp.full(success.shape, v, jnp.float32)
        return (jnp.where(adaptive, eps, full(config.epsilon)),
                jnp.where(adaptive, sigma, full(config.sigma)))

    return Agent(config, init, act, update, common.observe, exploration, critic_loss, actor_loss)

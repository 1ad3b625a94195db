"""Goal-conditioned SAC (thesis Eq. 4.5–4.6) with the authors' settings.

Twin critics: ``y = clip(r + γ d (min_j Q⁻_j(s', a', g) − α log π(a'|s', g)), −50, 0)`` with
``a' ~ π(·|s', g)``. Actor: minimise ``α log π(a|s, g) − min_j Q_j(s, a, g)``. Temperature α
auto-tuned towards entropy −|A| from α = 1, Adam on α itself as the authors'
``sac_her_ta2.py`` (``alpha_param``). Actor, α and the target critics are updated every
second step (``delay``), the critics every step. tanh-Gaussian policy with log-std clamped to
[−6, 1]. Exploration samples the policy; adaptive exploration scales its std by (1 − S)
(Eq. 4.11). The test policy is ``tanh(mean)``.
"""

from __future__ import annotations

import dataclasses
import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjxa2.core import explore, normalizer
from mjxa2.agents import common
from mjxa2.core.nets import GaussianActor, TwinCritic
from mjxa2.core.replay import Transition


ALPHA_PARAMS = ("alpha", "log_alpha")


@dataclasses.dataclass(frozen=True)
class SACConfig(common.ActorCriticConfig):
    """SAC hyper-parameters: the shared actor-critic settings plus these."""

    init_alpha: float = 1.0
    """initial temperature α"""
    delay: int = 2
    """actor, α and target updates every ``delay`` critic steps"""
    alpha_param: str = "alpha"
    """what Adam tunes: ``alpha`` — α itself, loss ``α·(−log π − H̄)`` (the authors'
    ``sac_her_ta2.py``: ``alpha_train``; α is not kept positive); ``log_alpha`` — log α, the
    usual SAC parameterisation (α > 0)"""


@struct.dataclass
class SACState:
    actor: dict
    critic: dict
    target_critic: dict
    log_alpha: jax.Array   # the tuned temperature parameter: α or log α (``alpha_param``)
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    norm: normalizer.running_statistics.RunningStatisticsState
    steps: jax.Array


Agent = common.ActorCritic


def tanh_gaussian_sample(key, mean, log_std, std_scale=1.0):
    """``a = tanh(mean + std·scale·ξ)`` and ``log π(a)`` of the unscaled policy."""
    std = jnp.exp(log_std)
    u = mean + std_scale * std * jax.random.normal(key, mean.shape)
    logp = jnp.sum(-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
    logp = logp - jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), -1)
    return jnp.tanh(u), logp


def make_sac(obs_size: int, goal_size: int, action_size: int,
             config: SACConfig = SACConfig()) -> Agent:
    actor = GaussianActor(config.hidden, action_size, gain=config.init_gain)
    critic = TwinCritic(config.hidden, gain=config.init_gain)
    opt = optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate)
    target_entropy = -float(action_size)
    if config.alpha_param not in ALPHA_PARAMS:
        raise ValueError(f"unknown alpha_param {config.alpha_param!r}; "
                         f"valid: {', '.join(ALPHA_PARAMS)}")
    direct = config.alpha_param == "alpha"
    alpha_of = (lambda p: p) if direct else jnp.exp

    def init(key, learning_rate=None) -> SACState:
        k_a, k_c = jax.random.split(key)
        x = jnp.zeros((1, obs_size + goal_size))
        pa, pc = actor.init(k_a, x), critic.init(k_c, x, jnp.zeros((1, action_size)))
        log_alpha = jnp.float32(config.init_alpha) if direct else jnp.log(jnp.float32(config.init_alpha))
        oa, oc, ol = opt.init(pa), opt.init(pc), opt.init(log_alpha)
        if learning_rate is not None:
            for o in (oa, oc, ol):
                o.hyperparams["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
        return SACState(pa, pc, pc, log_alpha, oa, oc, ol,
                        normalizer.init(obs_size + goal_size), jnp.int32(0))

    def act(state: SACState, obs, goal, key, std_scale=None):
        """A policy sample (std scaled by ``std_scale``); ``None``: the mean action."""
        mean, log_std = actor.apply(state.actor, common.inputs(state.norm, obs, goal))
        if std_scale is None:
            return jnp.tanh(mean)
        return tanh_gaussian_sample(key, mean, log_std, jnp.asarray(std_scale)[..., None])[0]

    def critic_loss(pc, state: SACState, b: Transition, key):
        x, x2 = common.inputs(state.norm, b.obs, b.goal), common.inputs(state.norm, b.next_obs, b.goal)
        a2, logp2 = tanh_gaussian_sample(key, *actor.apply(state.actor, x2))
        q_next = critic.apply(state.target_critic, x2, a2).min(-1) - alpha_of(state.log_alpha) * logp2
        y = common.clipped_target(b.reward, b.discount, q_next, config.gamma, config.value_clip)
        q = critic.apply(pc, x, b.action)
        return common.twin_critic_loss(q, y), jnp.mean(q)

    def actor_loss(pa, pc, log_alpha, state: SACState, b: Transition, key):
        x = common.inputs(state.norm, b.obs, b.goal)
        a, logp = tanh_gaussian_sample(key, *actor.apply(pa, x))
        loss = jnp.mean(alpha_of(log_alpha) * logp - critic.apply(pc, x, a).min(-1))
        return loss, logp

    def update(state: SACState, b: Transition, key: jax.Array, delayed: bool | None = None):
        """One critic step, plus the actor/α/target step when ``delayed``: a Python bool
        decides at trace time (the loop passes ``i == 0`` for step i of each block of
        ``delay`` steps, so odd steps cost no actor pass); ``None`` decides from
        ``state.steps % delay`` inside the program (both branches computed)."""
        k_c, k_a = jax.random.split(key)
        (lc, q), gc = jax.value_and_grad(critic_loss, has_aux=True)(state.critic, state, b, k_c)
        uc, oc = opt.update(gc, state.critic_opt, state.critic)
        pc = optax.apply_updates(state.critic, uc)
        metrics = {"loss": lc, "q": q}
        if delayed is False:
            new = state.replace(critic=pc, critic_opt=oc, steps=state.steps + 1)
            return new, dict(metrics, alpha=alpha_of(new.log_alpha))

        (la, logp), ga = jax.value_and_grad(actor_loss, has_aux=True)(
            state.actor, pc, state.log_alpha, state, b, k_a)
        ua, oa = opt.update(ga, state.actor_opt, state.actor)
        alpha_grad = -jnp.mean(jax.lax.stop_gradient(logp) + target_entropy)
        ul, ol = opt.update(alpha_grad, state.alpha_opt, state.log_alpha)
        take = (state.steps % config.delay) == 0 if delayed is None else True
        pick = lambda new, old: jax.tree.map(lambda n, o: jnp.where(take, n, o), new, old)
        new = state.replace(
            critic=pc, critic_opt=oc, steps=state.steps + 1,
            actor=pick(optax.apply_updates(state.actor, ua), state.actor),
            actor_opt=pick(oa, state.actor_opt),
            log_alpha=pick(state.log_alpha + ul, state.log_alpha),
            alpha_opt=pick(ol, state.alpha_opt),
            target_critic=pick(optax.incremental_update(pc, state.target_critic, config.tau),
                               state.target_critic))
        return new, dict(metrics, actor_loss=la, alpha=alpha_of(new.log_alpha))

    def exploration(success, env_steps, adaptive):
        """Per-subgoal std scale: ``1 − S`` where ``adaptive`` (Eq. 4.11), else 1."""
        return jnp.where(adaptive, explore.adaptive_std(jnp.ones_like(success), success),
                         jnp.ones_like(success))

    return Agent(config, init, act, update, common.observe, exploration, critic_loss, actor_loss)

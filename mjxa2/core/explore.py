"""Exploration schedules and adaptive exploration (thesis 4.2.4, Eq. 4.7–4.11).

Every function is pure and works element-wise, so a vector ``S`` of per-subgoal success
estimates gives a vector of per-subgoal exploration parameters.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

AVERAGES = ("polyak", "mean")


def update_success(S: jax.Array, s: jax.Array, tau_s: jax.Array, average: str = "polyak"):
    """Eq. 4.7: ``S ← (1 − τ_S) S + τ_S s``; ``average="mean"`` uses the latest arithmetic
    average ``s`` alone (the "without Polyak averaging" ablation of Fig. 4.7)."""
    if average not in AVERAGES:
        raise ValueError(f"unknown success average {average!r}; valid: {', '.join(AVERAGES)}")
    return (1.0 - tau_s) * S + tau_s * s if average == "polyak" else s


def exp_decay_epsilon(env_steps, start=1.0, end=0.05, beta=5e5):
    """Baseline DQN ε: ``ε_end + (ε_start − ε_end) exp(−k / β)`` (thesis 4.2.4)."""
    return end + (start - end) * jnp.exp(-jnp.asarray(env_steps, jnp.float32) / beta)


def adaptive_epsilon(S, start=1.0, end=0.05):
    """Eq. 4.8: ``ε_dqn = ε_end + (ε_start − ε_end)(1 − S)``."""
    return end + (start - end) * (1.0 - S)


def adaptive_gaussian(S, epsilon_upper=0.2, sigma_upper=0.05):
    """Eq. 4.10: ``ε_ddpg = ε_upper (1 − S)``, ``σ_ddpg = σ_upper (1 − S)``."""
    return epsilon_upper * (1.0 - S), sigma_upper * (1.0 - S)


def adaptive_std(std, S):
    """Eq. 4.11: ``σ_sac = σ̃_sac ⊙ (1 − S)``."""
    return std * (1.0 - S)


def epsilon_greedy(key: jax.Array, q_values: jax.Array, epsilon: jax.Array) -> jax.Array:
    """Greedy action of ``q_values[..., A]``, replaced by a uniform one with probability ε."""
    k_explore, k_action = jax.random.split(key)
    shape = q_values.shape[:-1]
    random_action = jax.random.randint(k_action, shape, 0, q_values.shape[-1])
    explore = jax.random.uniform(k_explore, shape) < epsilon
    return jnp.where(explore, random_action, jnp.argmax(q_values, axis=-1)).astype(jnp.int32)


def epsilon_gaussian(key: jax.Array, action: jax.Array, epsilon, sigma) -> jax.Array:
    """Eq. 4.9: a uniform action in [−1, 1]^A with probability ε, else
    ``clip(π(s, g) + N(0, σ²), −1, 1)``. ``epsilon``/``sigma`` broadcast over the batch."""
    k_explore, k_uniform, k_noise = jax.random.split(key, 3)
    batch = action.shape[:-1]
    eps = jnp.broadcast_to(epsilon, batch)
    sig = jnp.broadcast_to(sigma, batch)[..., None]
    uniform = jax.random.uniform(k_uniform, action.shape, minval=-1.0, maxval=1.0)
    noisy = jnp.clip(action + sig * jax.random.normal(k_noise, action.shape), -1.0, 1.0)
    return jnp.where((jax.random.uniform(k_explore, batch) < eps)[..., None], uniform, noisy)

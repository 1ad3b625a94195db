"""Training the GAM manipulation DQN on recorded grasps (thesis 6.3.3, 6.4.1).

Every iteration, each of ``num_envs`` parallel environments takes a recorded grasp (uniformly at
random from the data set; the thesis loops over all of them) and runs one 3-step episode of
:class:`envs_mjx.hooks.hook_manip.HookManip` (actions ε-greedy, the lift at the end); its valid
transitions enter a transition replay buffer, then one DQN update per env step taken (none
during the warm-up), so ``num_envs · T`` updates per iteration. One epoch is a ``lax.scan`` over
``iterations`` such iterations; everything is pure and jittable, and ``jax.vmap`` of the epoch
over a leading axis of the train state runs several seeds as one program.

An episode whose physics ran out of room (MuJoCo Warp's contact pool:
``Outcome.overflow``) is dropped — none of its transitions enters the buffer or the normaliser,
its steps are not counted as env steps, its outcome is left out of the iteration's rates — and
counted in the metric ``physics_overflows`` (always 0 under MJX-JAX).

Deviation: within an iteration the episodes run before that iteration's updates, so actions
use networks at most ``num_envs · T`` updates old (episodes are 3 steps; the thesis updates after
every step of its single environment). The ε schedule counts env steps as the thesis does.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs_mjx.hooks.hook_manip import Episode, Grasp, GraspLabels, HookManip
from mjxa2.agents.gam_dqn import GamAgent, GamDQNState
from mjxa2.core.replay import Transition


@dataclasses.dataclass(frozen=True)
class GamTrainConfig:
    """Loop settings (the agent's are in :class:`mjxa2.agents.gam_dqn.GamDQNConfig`)."""

    num_envs: int = 16
    """episodes run in parallel per iteration"""
    iterations: int = 100
    """iterations per epoch (``num_envs · T · iterations`` env steps)"""


@struct.dataclass
class TransitionBuffer:
    """A ring buffer of single transitions, all state in the pytree."""

    obs: jax.Array          # (N, obs_size)
    action: jax.Array       # (N,) int32
    reward: jax.Array       # (N,)
    next_obs: jax.Array     # (N, obs_size)
    discount: jax.Array     # (N,)
    ptr: jax.Array          # () int32 next slot
    size: jax.Array         # () int32 filled slots


def buffer_init(capacity: int, obs_size: int) -> TransitionBuffer:
    z = jnp.zeros((capacity,))
    return TransitionBuffer(obs=jnp.zeros((capacity, obs_size)), action=z.astype(jnp.int32),
                            reward=z, next_obs=jnp.zeros((capacity, obs_size)), discount=z,
                            ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def buffer_add(buf: TransitionBuffer, ep: Episode) -> TransitionBuffer:
    """Append the valid transitions of ``ep`` (any leading shape), in order."""
    cap = buf.obs.shape[0]
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[ep.valid.ndim:]), ep)
    v = flat.valid
    n = jnp.sum(v).astype(jnp.int32)
    idx = jnp.where(v, (buf.ptr + jnp.cumsum(v) - 1) % cap, cap)   # invalid rows: dropped
    put = lambda a, x: a.at[idx].set(x.astype(a.dtype), mode="drop")
    return buf.replace(obs=put(buf.obs, flat.obs), action=put(buf.action, flat.action),
                       reward=put(buf.reward, flat.reward), next_obs=put(buf.next_obs,
                                                                         flat.next_obs),
                       discount=put(buf.discount, flat.discount), ptr=(buf.ptr + n) % cap,
                       size=jnp.minimum(buf.size + n, cap))


def buffer_sample(buf: TransitionBuffer, key: jax.Array, batch_size: int) -> Transition:
    i = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return Transition(obs=buf.obs[i], action=buf.action[i], reward=buf.reward[i],
                      next_obs=buf.next_obs[i], goal=jnp.zeros((batch_size, 0)),
                      discount=buf.discount[i])


@struct.dataclass
class TrainState:
    agent: GamDQNState
    buffer: TransitionBuffer
    key: jax.Array
    env_steps: jax.Array    # () int32
    episodes: jax.Array     # () int32


def greedy_policy(agent: GamAgent, state: GamDQNState):
    """``obs → action`` of the greedy policy (for :meth:`HookManip.label_grasps`)."""
    return lambda obs: agent.act(state, obs, None)


def make_train(task: HookManip, agent: GamAgent, cfg: GamTrainConfig = GamTrainConfig()):
    """``(init(key) → TrainState, epoch(state, grasps) → (state, metrics))``; ``grasps`` is a
    batched :class:`Grasp` (the recorded data set), ``metrics`` one row per iteration.

    Grasps from ``mjx.put_data`` are committed to a device, which makes the epoch's outputs
    committed too; ``jax.device_put`` the initial state likewise, or a jitted epoch compiles twice
    (once for the fresh, uncommitted state). The metrics' rates are over the iteration's
    episodes whose physics did not overflow; ``physics_overflows`` counts the others."""
    acfg = agent.config
    n_slots = cfg.num_envs * task.episode_steps

    def init(key: jax.Array) -> TrainState:
        k_agent, key = jax.random.split(key)
        z = jnp.zeros((), jnp.int32)
        return TrainState(agent=agent.init(k_agent),
                          buffer=buffer_init(acfg.buffer_size, task.obs_size), key=key,
                          env_steps=z, episodes=z)

    def iteration(ts: TrainState, grasps: Grasp):
        key, k_pick, k_env, k_upd = jax.random.split(ts.key, 4)
        n_grasps = grasps.hook.shape[0]
        pick = jax.random.randint(k_pick, (cfg.num_envs,), 0, n_grasps)
        starts = jax.tree.map(lambda x: x[pick], grasps)
        eps = agent.epsilon(ts.env_steps)
        policy = lambda obs, k: agent.act(ts.agent, obs, k, eps)
        ep, out = jax.vmap(lambda g, k: task.rollout(g, policy, k))(
            starts, jax.random.split(k_env, cfg.num_envs))
        # an episode whose physics overflowed (MuJoCo Warp) is dropped: no transition, no env
        # step, left out of the rates; counted in ``physics_overflows``
        sound = ~jnp.broadcast_to(jnp.asarray(out.overflow, bool), (cfg.num_envs,))
        ep = ep._replace(valid=ep.valid & sound[:, None])
        buf = buffer_add(ts.buffer, ep)
        ag = agent.observe(ts.agent, ep.obs.reshape(-1, task.obs_size), ep.valid.reshape(-1))
        n_new = jnp.sum(ep.valid).astype(jnp.int32)

        def upd(a, xs):
            j, k = xs
            do = (j < n_new) & (ts.env_steps + j >= acfg.warmup_steps)
            a2, info = agent.update(a, buffer_sample(buf, k, acfg.batch_size))
            a = jax.tree.map(lambda new, old: jnp.where(do, new, old), a2, a)
            return a, (info["loss"], do)

        ag, (loss, did) = jax.lax.scan(
            upd, ag, (jnp.arange(n_slots), jax.random.split(k_upd, n_slots)))
        n_upd = jnp.sum(did)
        n_sound = jnp.sum(sound)
        rate = lambda v: jnp.sum(jnp.where(sound, v, 0.0)) / jnp.maximum(n_sound, 1)
        metrics = {"separated": rate(out.separated), "dropped": rate(out.dropped),
                   "movement": rate(out.movement), "out": rate(out.out),
                   "return": rate(out.ret), "epsilon": eps,
                   "loss": jnp.sum(jnp.where(did, loss, 0.0)) / jnp.maximum(n_upd, 1),
                   "physics_overflows": (cfg.num_envs - n_sound).astype(jnp.int32)}
        ts = ts.replace(agent=ag, buffer=buf, key=key, env_steps=ts.env_steps + n_new,
                        episodes=ts.episodes + cfg.num_envs)
        return ts, metrics

    def epoch(ts: TrainState, grasps: Grasp):
        return jax.lax.scan(lambda s, _: iteration(s, grasps), ts, None, length=cfg.iterations)

    return init, epoch


def evaluate(task: HookManip, agent: GamAgent, state: GamDQNState, grasps: Grasp,
             batch_size: int | None = None) -> GraspLabels:
    """The greedy policy run once from each grasp (the GAP labels, thesis 6.4.1)."""
    return task.label_grasps(greedy_policy(agent, state), grasps, batch_size)

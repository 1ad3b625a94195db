"""The A2 training loop (thesis Algorithm 1) as pure, jittable, vmappable functions.

One epoch = ``lax.scan`` over cycles, then the evaluation. One cycle = the cycle's M2 episodes
rolled out as M2 parallel envs (``lax.scan`` over T steps), their trajectory rows inserted in
the replay buffer, then the gradient steps (``lax.scan``). Everything a run needs to continue
(networks, optimiser, normaliser, buffer, success estimates, RNG) is in :class:`TrainState`, and
the plain-number hyper-parameters of :class:`HParams` are leaves of it, so ``jax.vmap`` over a
leading axis runs seeds × grid values as one program.

Physics faults: a step whose new state ``env.physics_fault`` flags (non-finite, or out of the
workspace) is discarded — the env stays frozen at its last good state, inactive for the rest
of the rollout, so no NaN reaches the outputs — and the whole episode is marked ``faulted``.
Training drops faulted episodes: their slot gets length 0 and no trajectory row (its good
prefix stays there, but only the reset state is ever read, as a ``random`` HER goal), the
normaliser does not see them, ``env_steps`` does not count them, ``train_success`` counts them
as failures, and the epoch metric ``physics_faults`` sums them over the epoch's cycles.
Evaluation counts faulted test episodes as failures for every goal and reports their number as
``eval_physics_faults``. A step whose physics ran out of room (MuJoCo Warp's contact pool:
``env.physics_overflow``) is such a fault too, and is also counted on its own, in
``physics_overflows`` / ``eval_physics_overflows``: contacts were dropped, so the physics of the
run is wrong wherever they are not zero. Every cycle (and every evaluation) starts from fresh ``reset``
states, which is the faulted env's reset, and training carries on (no gradient step is taken
while the buffer holds no row at all).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from envs_mjx.core import GoalEnv, where_batch
from mjxa2.a2 import demos as a2
from mjxa2.core import explore, replay


SUBGOAL_EVALS = ("chain", "direct")
BUFFER_COUNTS = ("stored", "slots")
TERMINALS = ("authors",) + replay.TERMINALS


def check_config(cfg: "RunConfig"):
    """Raise ``ValueError`` naming the valid choices for a bad choice field of ``cfg``."""
    for name, value, valid in (("subgoal_eval", cfg.subgoal_eval, SUBGOAL_EVALS),
                               ("buffer_count", cfg.buffer_count, BUFFER_COUNTS),
                               ("sampling", cfg.sampling, replay.SAMPLINGS),
                               ("terminal", cfg.terminal, TERMINALS),
                               ("her_strategy", cfg.her_strategy, replay.STRATEGIES)):
        if value not in valid:
            raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
    if cfg.her_future_from < 1:
        raise ValueError(f"her_future_from must be >= 1, got {cfg.her_future_from}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Schedule and replay settings (thesis 4.3.1; original-code-notes.md)."""

    cycles: int = 50
    """cycles per epoch M1"""
    episodes: int = 16
    """episodes per cycle M2, rolled out as parallel envs"""
    updates_per_cycle: int = 640
    """gradient steps after each cycle (the authors' code: 40 per episode = 640)"""
    batch_size: int = 128
    """mini-batch size"""
    buffer_capacity: int = 1_000_000
    """replay capacity in transitions (see ``buffer_count``)"""
    buffer_count: str = "stored"
    """what the capacity counts: ``stored`` — the transitions the authors' buffer stores, each
    trajectory row's L plus its k·(L − k) HER copies (DRL_Implementation ``HindsightReplayBuffer``:
    1e6 holds ≈ 4–5 epochs of vanilla ChestPickAndPlace, fewer with extrapolated rows), the
    newest episodes within it are kept (``replay.insert``); ``slots`` — ``capacity // T`` whole
    episodes (≈ 25 epochs at T = 50)"""
    sampling: str = "authors"
    """mini-batch draw (``replay.sample`` ``by``): ``authors`` — uniform over the transitions the
    authors' buffer stores (a transition of a row weighs 1 + k if it is one of the row's first
    L − k, else 1; a drawn copy is relabelled, an original never: ``random.sample`` over their
    flat memory); ``rows`` — uniform over rows, then over t, relabelled with probability
    k/(1+k); ``transitions`` — uniform over the rows' transitions, relabelled likewise"""
    terminal: str = "authors"
    """the stored discount (``replay.sample`` ``terminal``): ``authors`` — ``dqn`` for a
    discrete-action task, else ``achieved``, as the authors' agents with
    ``terminate_on_achieve`` store it (``ddpg_her_ta2.py``/``sac_her_ta2.py``: ``1 −
    goal_achieved``; ``dqn_her_ta2.py``: ``1 − done`` with the time limit as done; HER copies
    ``d = 0 if r == 0``); ``achieved``, ``dqn``, or ``env`` — real terminations only"""
    her_future_from: int = 2
    """``future`` goals are achieved goals at ``t' ∈ [t + her_future_from, end]``: 2 in the
    authors' buffer (a copy of transition t takes the achieved goal stored with a later
    transition, the state after it), 1 in the HER paper"""
    her_strategy: str = "future"
    """future | final | episode | random"""
    her_k: int = 4
    """relabelled goals per transition: relabel probability 1 − 1/(1+k)"""
    test_episodes: int = 30
    """evaluation episodes per subgoal (the last subgoal is the final goal)"""
    success_average: str = "polyak"
    """polyak (Eq. 4.7) | mean (the latest evaluation alone)"""
    extrapolate: bool = True
    """trajectory extrapolation (thesis 4.2.3)"""
    subgoal_eval: str = "chain"
    """how the per-subgoal success behind AE is measured: ``chain`` — demonstration-mode test
    episodes, the subgoals given in order as in training, success_i = subgoal i reached (the
    notes' "demonstration-mode tests"); ``direct`` — each subgoal given alone from the start
    (a literal reading of thesis 4.3.1; see README for what it does to AE)"""
    presample: bool = True
    """draw the cycle's ``updates_per_cycle`` mini-batches in one batched call before the
    updates instead of one per update: the same distribution (the buffer does not change during
    the update phase), fewer small kernels per gradient step on a GPU"""


@struct.dataclass
class HParams:
    """Plain-number hyper-parameters: one value per seed/grid member. The A2 variant is two of
    them (vanilla: η = 0, no AE; ad: η, no AE; adae: η and AE), so variants share a program."""
    eta: jax.Array       # demonstration proportion η (0: no demonstrated episode)
    tau_s: jax.Array     # success-rate Polyak rate τ_S (Eq. 4.7)
    lr: jax.Array        # learning rate
    adaptive: jax.Array  # 1.0: adaptive exploration (Eq. 4.8–4.11), 0.0: the baseline schedule


@struct.dataclass
class TrainState:
    agent: Any
    buffer: replay.Buffer
    success: jax.Array     # (I,) Polyak-averaged per-subgoal success S (Eq. 4.7)
    hp: HParams
    key: jax.Array
    env_steps: jax.Array   # () int32 training env steps so far
    epoch: jax.Array       # () int32 finished epochs


class Rollout(NamedTuple):
    obs: jax.Array            # (E, T+1, obs)
    achieved_goal: jax.Array  # (E, T+1, g)
    action: jax.Array         # (E, T[, A])
    goal: jax.Array           # (E, T, g) desired goal given at each step
    goal_idx: jax.Array       # (E, T) subgoal index at each step
    length: jax.Array         # (E,) valid steps
    terminal: jax.Array       # (E,) ended by a real termination
    reached: jax.Array        # (E,) the goal in force was achieved at some (good) step
    reached_final: jax.Array  # (E,) the final goal was achieved at some (good) step
    last_idx: jax.Array       # (E,) subgoal index in force after the last step
    first_state: Any          # env states after reset
    faulted: jax.Array        # (E,) a step hit a physics fault (the episode ended before it)
    overflowed: jax.Array     # (E,) of which: the simulator ran out of contact room (Warp)


_where_tree = where_batch


def make_rollout(env: GoalEnv, agent):
    """``rollout(agent_state, key, demo[E], first_idx[E], eps_fn)``: E parallel episodes of T
    steps; ``eps_fn(t)`` gives the agent's exploration parameters per subgoal at step t (a pytree
    of ``(I, …)`` arrays; ``None``: the deterministic test policy). Envs that terminate are
    frozen; envs whose step faults (``env.physics_fault``) are frozen at the state before that
    step, which is not a valid step (see the module docstring)."""
    T, I = env.episode_length, env.num_subgoals
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    physics_fault = jax.vmap(env.physics_fault)
    physics_overflow = jax.vmap(env.physics_overflow)
    subgoals = jax.vmap(env.subgoals)

    def rollout(agent_state, key, demo, first_idx, eps_fn=None):
        E = demo.shape[0]
        k_reset, k_act = jax.random.split(key)
        state0 = reset(jax.random.split(k_reset, E))
        rows = jnp.arange(E)

        def body(carry, xs):
            state, idx, active, faulted, overflowed, reached, reached_final = carry
            t, k = xs
            sg = subgoals(state)
            goal = sg[rows, idx]
            explore = None if eps_fn is None else jax.tree.map(lambda x: x[idx], eps_fn(t))
            action = agent.act(agent_state, state.obs["observation"], goal, k, explore)
            nxt = step(state, action)
            fault = physics_fault(nxt) & active
            overflow = physics_overflow(nxt) & active
            ok = active & ~fault  # a valid step: the env was running and the new state is sane
            ag = nxt.obs["achieved_goal"]
            hit = env.goal_achieved(ag, goal) & ok
            hit_final = env.goal_achieved(ag, sg[:, I - 1]) & ok
            out = (state.obs["observation"], state.obs["achieved_goal"], action, goal, idx, ok)
            new_idx = a2.advance_subgoal(idx, hit, demo, I)
            nxt = _where_tree(ok, nxt, state)
            active_next = ok & ~(nxt.done > 0)
            return (nxt, new_idx, active_next, faulted | fault, overflowed | overflow,
                    reached | hit, reached_final | hit_final), out

        no = jnp.zeros(E, bool)
        init = (state0, first_idx, jnp.ones(E, bool), no, no, no, no)
        (last, last_idx, active, faulted, overflowed, reached, reached_final), out = jax.lax.scan(
            body, init, (jnp.arange(T), jax.random.split(k_act, T)))
        obs, ag, action, goal, idx, act_mask = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), out)
        obs = jnp.concatenate([obs, last.obs["observation"][:, None]], axis=1)
        ag = jnp.concatenate([ag, last.obs["achieved_goal"][:, None]], axis=1)
        length = jnp.sum(act_mask, axis=1).astype(jnp.int32)
        return Rollout(obs, ag, action, goal, idx, length, ~active & ~faulted, reached,
                       reached_final, last_idx, state0, faulted, overflowed)

    return rollout


AUTHORS_HELD_STEPS = 3
"""a test episode succeeds in the authors' code when its goal is achieved on more than 2 of its
steps (``ep_return + T > 2``, A-2-paper-code ``agents/ddpg_her_ta2.py``); ours: on any step"""


def make_evaluate(env: GoalEnv, agent, cfg: RunConfig, rollout=None):
    """The per-epoch greedy tests of one member, ``evaluate(agent_state, key) -> metrics``
    (what :func:`make_train` runs after every epoch)."""
    T, I = env.episode_length, env.num_subgoals
    rollout = rollout or make_rollout(env, agent)
    if cfg.subgoal_eval not in SUBGOAL_EVALS:
        raise ValueError(f"unknown subgoal_eval {cfg.subgoal_eval!r}; "
                         f"valid: {', '.join(SUBGOAL_EVALS)}")

    def evaluate(agent_state, key):
        """Greedy tests: ``test_episodes`` final-goal episodes without demonstrations (the
        reported success), the per-subgoal success behind AE (see ``subgoal_eval``) and each
        subgoal given alone from the start (``direct_subgoal_success``; its mean over subgoals,
        ``direct_mean_success``, is what the authors' code logs as its per-epoch test success,
        there with success = the goal achieved on ≥ 3 steps: ``authors_subgoal_success`` and
        ``authors_mean_success`` are the same tests by that rule, ``ep_return + T > 2`` in their
        ``_interact``, or an episode ended by a real termination at its goal); a faulted test
        episode is a failure for every goal. In ``chain`` mode the direct tests
        of subgoals 1..I−1 follow the chain tests in one batch (the final-goal tests are the
        last subgoal's), so the episodes before them are those of a batch without them."""
        n = cfg.test_episodes
        if cfg.subgoal_eval == "chain":
            demo = jnp.arange((I + 1) * n) // n == 1   # final | chain | direct 1..I−1
            first = jnp.concatenate([jnp.full(n, I - 1), jnp.zeros(n),
                                     jnp.repeat(jnp.arange(I - 1), n)])
            first = first.astype(jnp.int32)
        else:
            demo = jnp.zeros(n * (I + 1), bool)
            first = jnp.concatenate([jnp.full(n, I - 1), jnp.repeat(jnp.arange(I), n)])
            first = first.astype(jnp.int32)
        ro = rollout(agent_state, key, demo, first)
        good = ~ro.faulted
        reached_final = ro.reached_final & good
        final = reached_final[:n].astype(jnp.float32)
        hits = env.goal_achieved(ro.achieved_goal[:, 1:], ro.goal)       # (E, T) the authors' rule
        hits = hits & (jnp.arange(T)[None, :] < ro.length[:, None])
        at_end = hits[jnp.arange(hits.shape[0]), jnp.maximum(ro.length - 1, 0)] & ro.terminal
        held = (((jnp.sum(hits, axis=1) >= AUTHORS_HELD_STEPS) | at_end) & good).astype(jnp.float32)
        if cfg.subgoal_eval == "chain":
            rest = slice(n, 2 * n)
            hit = (ro.last_idx[rest, None] > jnp.arange(I)[None, :]) & good[rest, None]
            hit = hit.at[:, I - 1].set(reached_final[rest])
            sub = jnp.mean(hit.astype(jnp.float32), axis=0)
            reached = (ro.reached & good)[2 * n:].reshape(I - 1, n).astype(jnp.float32)
            direct = jnp.append(jnp.mean(reached, axis=1), jnp.mean(final))
            authors = jnp.append(jnp.mean(held[2 * n:].reshape(I - 1, n), axis=1),
                                 jnp.mean(held[:n]))
        else:
            reached = ro.reached & good
            sub = direct = jnp.mean(reached[n:].reshape(I, n).astype(jnp.float32), axis=1)
            authors = jnp.mean(held[n:].reshape(I, n), axis=1)
        out = {"success": jnp.mean(final), "subgoal_success": sub,
               "direct_subgoal_success": direct, "direct_mean_success": jnp.mean(direct),
               "authors_subgoal_success": authors, "authors_mean_success": jnp.mean(authors),
               "eval_physics_faults": jnp.sum(ro.faulted).astype(jnp.int32),
               "eval_physics_overflows": jnp.sum(ro.overflowed).astype(jnp.int32)}
        solvable = jax.vmap(env.oracle_solvable)(jax.tree.map(lambda x: x[:n], ro.first_state))
        if solvable is not None:
            out["cap"] = jnp.mean(solvable.astype(jnp.float32))
        return out

    return evaluate


def make_train(env: GoalEnv, agent, cfg: RunConfig):
    """Pure ``init(key, hp) -> TrainState`` and ``train_epoch(ts) -> (ts, metrics)`` for one
    member; vmap both over seeds/grid (see :func:`vmapped`)."""
    T, I, E = env.episode_length, env.num_subgoals, cfg.episodes
    check_config(cfg)
    rollout = make_rollout(env, agent)
    discrete = env.discrete
    terminal = cfg.terminal if cfg.terminal != "authors" else ("dqn" if discrete else "achieved")
    stored_capacity = cfg.buffer_capacity if cfg.buffer_count == "stored" else None
    rows_fn = jax.vmap(lambda i, g, n: a2.episode_rows(i, g, n, I, cfg.extrapolate))
    delay = getattr(agent.config, "delay", 1)
    if cfg.updates_per_cycle % delay:
        delay = 1   # the delayed branch is then chosen inside the program

    def init(key: jax.Array, hp: HParams) -> TrainState:
        k_agent, key = jax.random.split(key)
        buffer = replay.init(cfg.buffer_capacity, T, env.obs_size, env.goal_size, I,
                             () if discrete else (env.action_size,),
                             jnp.int32 if discrete else jnp.float32)
        return TrainState(agent=agent.init(k_agent, hp.lr), buffer=buffer,
                          success=jnp.zeros(I, jnp.float32), hp=hp, key=key,
                          env_steps=jnp.int32(0), epoch=jnp.int32(0))

    def cycle(ts: TrainState, _):
        key, k_roll, k_upd = jax.random.split(ts.key, 3)
        demo = a2.demo_mask(E, ts.hp.eta)
        adaptive = ts.hp.adaptive > 0.5
        eps_fn = lambda t: agent.exploration(ts.success, ts.env_steps + t * E, adaptive)
        ro = rollout(ts.agent, k_roll, demo, a2.initial_subgoal(demo, I), eps_fn)
        length = jnp.where(ro.faulted, 0, ro.length)  # faulted episodes: no row, no step
        start, end, goal, n_rows = rows_fn(ro.goal_idx, ro.goal, length)
        buffer = replay.insert(ts.buffer, replay.Episodes(
            ro.obs, ro.achieved_goal, ro.action, length, ro.terminal,
            start, end, goal, n_rows), stored_capacity, cfg.her_k)
        seen = (jnp.arange(T + 1)[None, :] <= length[:, None]) & ~ro.faulted[:, None]
        agent_state = agent.observe(ts.agent, ro.obs, ro.achieved_goal, seen)

        sample = lambda k: replay.sample(buffer, k, cfg.batch_size, env.compute_reward,
                                         cfg.her_strategy, cfg.her_k, cfg.sampling, terminal,
                                         cfg.her_future_from)
        k_sample, k_update = jnp.swapaxes(
            jax.vmap(jax.random.split)(jax.random.split(k_upd, cfg.updates_per_cycle)), 0, 1)
        # presample: every mini-batch drawn at once; else each update draws its own from its key
        drawn = jax.vmap(sample)(k_sample) if cfg.presample else k_sample
        blocks = lambda x: x.reshape(-1, delay, *x.shape[1:])

        def update_block(st, xs):
            """``delay`` consecutive gradient steps; with a delayed actor (SAC) only the
            first of them updates it, decided at trace time (no wasted actor pass)."""
            keys, batches = xs
            out = []
            for i in range(delay):
                batch = (jax.tree.map(lambda x: x[i], batches) if cfg.presample
                         else sample(batches[i]))
                extra = {"delayed": i == 0} if delay > 1 else {}
                st, m = agent.update(st, batch, keys[i], **extra)
                out.append((m["loss"], m["q"]))
            return st, jax.tree.map(lambda *x: jnp.stack(x), *out)

        updated, (loss, q) = jax.lax.scan(
            update_block, agent_state, (blocks(k_update), jax.tree.map(blocks, drawn)))
        m = {"loss": loss, "q": q}
        # no gradient step while the buffer has no row yet (every episode so far faulted)
        agent_state = _where_tree(buffer.cum_rows[-1] > 0, updated, agent_state)
        ts = ts.replace(agent=agent_state, buffer=buffer, key=key,
                        env_steps=ts.env_steps + jnp.sum(length))
        metrics = {"loss": jnp.mean(m["loss"]), "q": jnp.mean(m["q"]),
                   "train_success": jnp.mean(ro.reached_final & ~ro.faulted),
                   "physics_faults": jnp.sum(ro.faulted).astype(jnp.int32),
                   "physics_overflows": jnp.sum(ro.overflowed).astype(jnp.int32)}
        return ts, metrics

    evaluate = make_evaluate(env, agent, cfg, rollout)

    def train_epoch(ts: TrainState):
        ts, m = jax.lax.scan(cycle, ts, None, length=cfg.cycles)
        key, k_eval = jax.random.split(ts.key)
        ev = evaluate(ts.agent, k_eval)
        success = explore.update_success(ts.success, ev["subgoal_success"], ts.hp.tau_s,
                                         cfg.success_average)
        ts = ts.replace(key=key, success=success, epoch=ts.epoch + 1)
        metrics = {k: jnp.sum(v) if k.startswith("physics_") else jnp.mean(v)
                   for k, v in m.items()}
        metrics.update(ev)
        metrics.update(S=success, env_steps=ts.env_steps,
                       exploration=agent.exploration(success, ts.env_steps, ts.hp.adaptive > 0.5))
        return ts, metrics

    return init, train_epoch


def vmapped(env: GoalEnv, agent, cfg: RunConfig):
    """``init(keys[M], hp[M])`` and ``train_epoch(ts[M])``, jitted over a leading member axis;
    ``train_epoch`` donates its input so the buffers are updated in place.

    ``init`` maps over members one at a time (``lax.map``) rather than vmapping: on the CPU,
    several batched QR decompositions in one program (the orthogonal initialisers of twin
    critics) were seen to deadlock (jax 0.10.2); initialisation runs once, so nothing is lost.
    """
    init, train_epoch = make_train(env, agent, cfg)
    return (jax.jit(lambda keys, hp: jax.lax.map(lambda a: init(*a), (keys, hp))),
            jax.jit(jax.vmap(train_epoch), donate_argnums=0))

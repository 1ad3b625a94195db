"""The HAC baseline's high-level transitions (Levy et al., 2019; thesis 5.4.3, Fig. 5.8).

HAC's high level proposes a *continuous* subgoal — a point of the low-level goal space — and the
low level has H steps to reach it. Three kinds of high-level transitions make the level learn
while the level below is still changing:

* **hindsight action**: the action stored is the low-level goal actually *achieved* after the
  H steps, not the one proposed, so the transition is as if the low level were optimal;
* **hindsight goal**: HER on the high level's own goal (done by the replay buffer's rows);
* **subgoal testing**: with probability λ the low level runs without noise; if it then misses
  the proposed subgoal, a transition with the *proposed* action, reward −H and no bootstrap is
  added, so that unreachable subgoals look bad.

H is the number of actions a level gets: the low level has H steps per subgoal, the high level
⌈T / H⌉ subgoals per episode, so its penalty is −⌈T / H⌉ and its values are clipped to
[−⌈T / H⌉, 0] (Levy et al.). As in the thesis, demonstrated episodes propose
the correct next subgoal (abstract demonstrations), for a fair comparison with UOF. Both levels
are DDPG (twin critics, ε-Gaussian, constant ε = 0.2, σ = 0.05: HAC has no adaptive
exploration); the low level learns as UOF's (:func:`mjxa2.uof.framework.train_low`: hindsight goals
within each subgoal segment, the authors' truncated copies by default) and acts with its target
actor, as the authors' HAC (``agent/hierarchical_actor_critic.py``), whose high level acts with
its online network.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

SUBGOAL_TEST_PROB = 0.3   # λ of Levy et al.


def choose_testing(key: jax.Array, shape=()) -> jax.Array:
    """Whether each high-level step tests its subgoal (probability λ)."""
    return jax.random.uniform(key, shape) < SUBGOAL_TEST_PROB


# --------------------------------------------------------------------------------------------
# The two-level HAC loop on an option task (the thesis's comparison, Fig. 5.8)
# --------------------------------------------------------------------------------------------

import dataclasses  # noqa: E402
from typing import Any  # noqa: E402

from flax import struct  # noqa: E402

from envs_mjx.core import where_batch  # noqa: E402
from mjxa2.core import replay  # noqa: E402
from mjxa2.uof import framework as uof  # noqa: E402
from mjxa2.core.replay import Transition  # noqa: E402


def goal_bounds(env) -> tuple[jax.Array, jax.Array]:
    """Box of the low-level goal space, where the high level's continuous subgoals live:
    the workspace for every xyz component, [0, 2·finger_max] for the finger width (stacking
    tasks: g_L = (tip xyz, width, block xyz...)); ``env.goal_bounds`` overrides."""
    if hasattr(env, "goal_bounds"):
        return env.goal_bounds
    from envs_mjx.gripper import scene
    lo, hi = jnp.array(scene.WORKSPACE_LO), jnp.array(scene.WORKSPACE_HI)
    m = (env.goal_size - 4) // 3
    w = 2.0 * env.scene.finger_max
    return (jnp.concatenate([lo, jnp.zeros(1), jnp.tile(lo, m)]),
            jnp.concatenate([hi, jnp.full(1, w), jnp.tile(hi, m)]))


@dataclasses.dataclass(frozen=True)
class HACConfig(uof.UOFConfig):
    """HAC on the UOF epoch shape (the same schedule, replay settings and low-level rules;
    ``high_time_limit_terminal`` is UOF's only), plus its horizon."""

    horizon: int = 10
    """H: low-level steps a subgoal gets"""


@struct.dataclass
class HACState:
    low: Any
    high: Any
    low_buffer: replay.Buffer
    high_buffer: Any        # flat Transition ring (uof.HighBuffer layout)
    success: jax.Array
    hp: uof.UOFParams
    key: jax.Array
    env_steps: jax.Array
    epoch: jax.Array


def segment_transitions(out: dict, key: jax.Array, env, horizon: int, to_action):
    """High-level rows of a rollout, per subgoal segment k (start s_k, end e_k): the
    hindsight action (action = the subgoal achieved at e_k, goal = the final goal), one
    hindsight goal (the same with a later segment's achieved subgoal as the goal) and, where a
    tested subgoal was missed, the penalty (proposed action, reward −H, no bootstrap).
    Returns ``(Transition with 3·E·T rows, valid mask)``."""
    E, T = out["new"].shape
    start, end, _, n = jax.vmap(lambda a, g: uof.segment_rows(a, g, jnp.int32(T), T))(
        out["new"], out["goal"])
    seg = jnp.arange(T)
    valid = seg[None] < n[:, None]
    take = lambda x, i: jnp.take_along_axis(x, i.reshape(*i.shape, *(1,) * (x.ndim - 2)), 1)
    s, s2 = take(out["obs_all"], start), take(out["obs_all"], end)
    ach = take(out["ag_all"], end)
    prop = take(out["prop"], start)
    test = take(out["testing"], start) & valid
    hit = take(out["reached"], jnp.maximum(end - 1, 0))
    j = jnp.minimum(seg[None] + jax.random.randint(key, (E, T), 0, T), n[:, None] - 1)
    her_goal = take(ach, jnp.maximum(j, 0))
    final = jnp.broadcast_to(out["final"][:, None], ach.shape)
    r_f, r_h = env.compute_reward(ach, final), env.compute_reward(ach, her_goal)
    rows = [Transition(s, to_action(ach), r_f, s2, final, 1.0 - (r_f == 0)),
            Transition(s, to_action(ach), r_h, s2, her_goal, 1.0 - (r_h == 0)),
            Transition(s, prop, jnp.full_like(r_f, -float(horizon)), s2, final,
                       jnp.zeros_like(r_f))]
    ok = [valid, valid, test & ~hit]
    cat = lambda *x: jnp.concatenate([a.reshape(E * T, *a.shape[2:]) for a in x])
    return jax.tree.map(cat, *rows), cat(*ok)


def action_maps(env):
    """``(to_goal, to_action)``: the high level's actions in [−1, 1] ↔ points of the goal box
    (:func:`goal_bounds`)."""
    lo, hi = goal_bounds(env)
    return (lambda a: lo + (jnp.clip(a, -1, 1) + 1.0) * 0.5 * (hi - lo),
            lambda g: jnp.clip(2.0 * (g - lo) / (hi - lo) - 1.0, -1, 1))


def make_rollout(task: uof.OptionTask, low, high, horizon: int, targets: bool = False):
    """``rollout(low_state, high_state, key, demo[E], steps, low_ex, high_ex, goal_at)``: E
    episodes of both HAC levels. The high level (conditioned on the final goal) proposes a
    subgoal at step 0, every H steps and when the last one is reached; demonstrated episodes
    propose the chain's next subgoal instead; a proposal is tested (no low-level noise) with
    probability λ. ``goal_at`` (E,) int or None: the chain position whose subtask's low-level
    goal each episode asks for (the chain cut there; −1: the end goal), re-read from the state
    at every step as the authors' HAC tests do (its components track the current state).
    ``targets``: the low level acts with its target actor (the authors' HAC ``actor_target``;
    their high level acts with its online ``optor``)."""
    env, H, G = task.env, horizon, task.env.goal_size
    to_goal, to_action = action_maps(env)
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    option_goals, chain = jax.vmap(task.option_goals), jax.vmap(task.chain)

    def rollout(st_low, st_high, key, demo, T_, low_ex=None, high_ex=None, goal_at=None):
        st_low = uof.acting(st_low) if targets else st_low
        k_reset, k_steps = jax.random.split(key)
        s0 = reset(jax.random.split(k_reset, demo.shape[0]))
        chains = chain(s0)
        final = s0.obs["desired_goal"]
        K, rows = chains.shape[1], jnp.arange(demo.shape[0])
        desired = lambda goals: final   # goals: every subtask's goal in a state (E, I, G)
        if goal_at is not None:   # (E,) chain position of the desired goal, −1: the end goal
            cut = goal_at >= 0
            last = jnp.where(cut, goal_at, K - 1)
            chains = uof.cut_chains(chains, last)

            def desired(goals):   # the end goal, or subtask ``last``'s goal in that state
                return jnp.where(cut[:, None], goals[rows, chains[rows, last]], final)

        def body(carry, xs):
            state, sg, prop, ptr, age, choose, testing, done = carry
            t, k = xs
            k_h, k_l, k_t = jax.random.split(k, 3)
            obs, goals = state.obs["observation"], option_goals(state)
            a_h = high.act(st_high, obs, desired(goals), k_h, high_ex)
            demo_goal = goals[rows, chains[rows, jnp.minimum(ptr, K - 1)]]
            new_prop = jnp.where(demo[:, None], to_action(demo_goal), a_h)
            prop = jnp.where(choose[:, None], new_prop, prop)
            sg = jnp.where(choose[:, None], to_goal(prop), sg)
            testing = jnp.where(choose, choose_testing(k_t, choose.shape) & ~demo, testing)
            ex = None if low_ex is None else jax.tree.map(
                lambda x: jnp.where(testing, 0.0, x), low_ex)
            action = low.act(st_low, obs, sg, k_l, ex)
            nxt = step(state, action)
            ag2 = nxt.obs["achieved_goal"]
            reached = env.goal_achieved(ag2, sg)
            age = jnp.where(choose, 1, age + 1)
            ptr = jnp.where(demo & env.goal_achieved(ag2, demo_goal), ptr + 1, ptr)
            ends = reached | (age >= H)
            win = env.goal_achieved(ag2, desired(option_goals(nxt)))
            out = dict(obs=obs, ag=state.obs["achieved_goal"], action=action, goal=sg,
                       new=choose, prop=prop, testing=testing, reached=reached, ends=ends,
                       fault=jax.vmap(env.physics_fault)(nxt))
            return (nxt, sg, prop, ptr, age, ends, testing, done | win), out

        n = demo.shape[0]
        init = (s0, jnp.zeros((n, G)), jnp.zeros((n, G)), jnp.zeros(n, jnp.int32),
                jnp.zeros(n, jnp.int32), jnp.ones(n, bool), jnp.zeros(n, bool), jnp.zeros(n, bool))
        (last, *_, done), out = jax.lax.scan(body, init, (jnp.arange(T_), jax.random.split(k_steps, T_)))
        out = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), out)
        out["obs_all"] = jnp.concatenate([out["obs"], last.obs["observation"][:, None]], 1)
        out["ag_all"] = jnp.concatenate([out["ag"], last.obs["achieved_goal"][:, None]], 1)
        out["final"], out["success"] = final, done
        return out

    return rollout


def make_evaluate(task: uof.OptionTask, low, high, cfg: HACConfig):
    """Pure ``evaluate(low_state, high_state, key) -> metrics``, greedy, one batched rollout:
    ``success`` (both levels) and ``low_success`` (the demonstrated chain) for the end goal,
    ``test_episodes`` each, and the authors' code's every-goal tests (its HAC asks for each
    subtask's low-level goal in turn, success if achieved at any step, as UOF's
    :func:`mjxa2.uof.framework.make_evaluate`): ⌈``test_episodes`` / K⌉ episodes per chain position k,
    the desired goal that of subtask k at reset (the chain cut there) — ``success_by_goal``
    (K,), ``success_all_goals``, ``low_success_by_goal``, ``low_success_all_goals``. A faulted
    test episode fails."""
    rollout = make_rollout(task, low, high, cfg.horizon, cfg.act_with_targets)
    n, K = cfg.test_episodes, uof.chain_length(task)

    def evaluate(low_state, high_state, key):
        goal_at, demo, m = uof.eval_layout(n, K)
        out = rollout(low_state, high_state, key, demo, cfg.test_steps, goal_at=goal_at)
        return uof.eval_scores(out["success"] & ~jnp.any(out["fault"], 1), n, K, m)

    return evaluate


def make_train(task: uof.OptionTask, low, high, cfg: HACConfig):
    """``init(key, hp)`` / ``train_epoch(state)`` of two-level HAC (:func:`make_rollout`),
    demonstrated episodes in a proportion η. High-level rows per subgoal: hindsight action
    (achieved subgoal), one hindsight goal (a later segment's achieved subgoal as the goal)
    and, for a failed test, the −H penalty (module docstring); tests by :func:`make_evaluate`."""
    env, I = task.env, task.num_options
    T, E, H, G = env.episode_length, cfg.episodes, cfg.horizon, env.goal_size
    to_action = action_maps(env)[1]
    rollout = make_rollout(task, low, high, H, cfg.act_with_targets)
    evaluate = make_evaluate(task, low, high, cfg)

    def init(key, hp):
        k1, k2, key = jax.random.split(key, 3)
        lb = replay.init(cfg.buffer_capacity, T, env.obs_size, G, T, (env.action_size,), jnp.float32)
        z = lambda *shape: jnp.zeros((cfg.buffer_capacity, *shape))
        hb = uof.HighBuffer(Transition(z(env.obs_size), z(G), z(), z(env.obs_size), z(G), z()),
                            jnp.int32(0), jnp.int32(0))
        return HACState(low.init(k1), high.init(k2), lb, hb, jnp.zeros(I), hp, key,
                        jnp.int32(0), jnp.int32(0))

    def cycle(st, _):
        key, k_roll, k_her, k_low, k_high = jax.random.split(st.key, 5)
        demo = jnp.arange(E) >= E - jnp.round(st.hp.eta * E)
        low_ex = low.exploration(jnp.zeros(()), st.env_steps, False)
        high_ex = low.exploration(jnp.zeros(()), st.env_steps, False)
        out = rollout(st.low, st.high, k_roll, demo, T, low_ex, high_ex)
        low_state, lb, faulted, length = uof.store_low(low, st.low, st.low_buffer, out)
        seen = jnp.broadcast_to(~faulted[:, None], out["ag_all"].shape[:2])
        high_state = high.observe(st.high, out["obs_all"], out["ag_all"], seen)
        tr, ok = segment_transitions(out, k_her, env, -(-T // H), to_action)
        hb = uof.insert_flat(st.high_buffer, tr, ok & jnp.tile(jnp.repeat(~faulted, T), 3),
                             cfg.buffer_capacity)

        def high_step(s, k):
            k1, k2 = jax.random.split(k)
            idx = jax.random.randint(k1, (cfg.batch_size,), 0, jnp.maximum(hb.n, 1))
            s, m = high.update(s, jax.tree.map(lambda d: d[idx], hb.data), k2)
            return s, m["loss"]

        low_state, l_loss = uof.train_low(low, low_state, lb, k_low, cfg, env.compute_reward)
        h_new, h_loss = jax.lax.scan(high_step, high_state, jax.random.split(k_high, cfg.high_updates))
        high_state = where_batch(hb.n > 0, h_new, high_state)
        st = st.replace(low=low_state, high=high_state, low_buffer=lb, high_buffer=hb, key=key,
                        env_steps=st.env_steps + jnp.sum(length))
        return st, {"low_loss": jnp.mean(l_loss), "high_loss": jnp.mean(h_loss),
                    "train_success": jnp.mean(out["success"] & ~faulted),
                    "physics_faults": jnp.sum(faulted).astype(jnp.int32)}

    def train_epoch(st):
        st, m = jax.lax.scan(cycle, st, None, length=cfg.cycles)
        key, k1, _ = jax.random.split(st.key, 3)   # a 3-way split, as the training stream had
        metrics = {k: jnp.sum(v) if k == "physics_faults" else jnp.mean(v) for k, v in m.items()}
        metrics.update(evaluate(st.low, st.high, k1), env_steps=st.env_steps)
        return st.replace(key=key, epoch=st.epoch + 1), metrics

    return init, train_epoch


def vmapped(task, low, high, cfg: HACConfig):
    init, train_epoch = make_train(task, low, high, cfg)
    return (jax.jit(lambda keys, hp: jax.lax.map(lambda a: init(*a), (keys, hp))),
            jax.jit(jax.vmap(train_epoch), donate_argnums=0))

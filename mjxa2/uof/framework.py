"""Universal option framework (thesis ch. 5, Algorithm 2): the pieces shared by its levels.

The low level is one goal-conditioned policy (the universal option) whose goal is the subgoal of
the subtask chosen by the high level. Its episodes are stored whole in the replay buffer with one
trajectory row per *option segment* — the steps during which one high-level action was in force
— so that HER (``future``) relabels a step only with goals achieved later in the same segment
and never across an option boundary (the authors sample their 4 hindsight goals within each
segment; original-code-notes.md, UOF).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def segment_rows(new_segment: jax.Array, goal: jax.Array, length: jax.Array, max_rows: int,
                 keep: jax.Array | None = None):
    """Trajectory rows ``(start_k, end_k, subgoal_k)`` of one episode's option segments.

    ``new_segment[t]`` (T,) is True where a high-level action is chosen at step t (step 0
    always starts one), ``goal[t]`` (T, G) is the low-level goal in force at step t, ``length``
    the valid steps. Segment k covers transitions ``[start_k, end_k)``, ``end_k`` being the
    next start (or ``length``), and is stored with the goal of its *first* step (storing the
    last step's instead, as A2's rows do, learned the grasp subtask of UOF task 1 slower in a
    2-seed CPU comparison: bench/results/uof_task1_cpu/). ``keep[t]`` (T,): False drops the
    segment starting at t from the rows (its steps stay in the trajectory; step 0's segment is
    always kept). Returns ``row_start (R,), row_end (R,), row_goal (R, G), n_rows``; segments
    beyond ``max_rows`` are dropped, so ``max_rows`` should bound the options per episode.
    """
    t = jnp.arange(new_segment.shape[0])
    starts = (new_segment | (t == 0)) & (t < length)
    # the next start after each step (or the length): where a segment beginning there ends
    nxt = jax.lax.cummin(jnp.where(starts, t, length)[::-1])[::-1]
    nxt = jnp.concatenate([nxt[1:], jnp.reshape(length, (1,))]).astype(jnp.int32)
    kept = starts if keep is None else starts & (keep | (t == 0))
    at = jnp.where(kept, jnp.cumsum(kept) - 1, max_rows)     # out of range: dropped
    row_start = jnp.full(max_rows, length, jnp.int32).at[at].set(t, mode="drop")
    row_end = jnp.full(max_rows, length, jnp.int32).at[at].set(nxt, mode="drop")
    row_goal = jnp.zeros((max_rows, goal.shape[-1]), goal.dtype).at[at].set(goal, mode="drop")
    return row_start, row_end, row_goal, jnp.minimum(jnp.sum(kept), max_rows).astype(jnp.int32)


# --------------------------------------------------------------------------------------------
# Option tasks and the parallel training loop (Algorithm 2)
# --------------------------------------------------------------------------------------------

import dataclasses  # noqa: E402
from typing import Any, Callable, NamedTuple  # noqa: E402

from flax import struct  # noqa: E402

from mjxa2.core import explore, replay  # noqa: E402
from mjxa2.agents import giol  # noqa: E402

MODES = ("parallel", "separate")
LOW_HERS = ("truncated", "future")


class OptionTask(NamedTuple):
    """What UOF needs from a task besides the GoalEnv API (thesis 5.3.2).

    ``option_goals(state) -> (I, G)``: the desired low-level goal of every subtask in the current
    state (its components track the state every step); ``chain(state) -> (K,)``: the subtasks
    of this episode's desired outcome in order (the abstract demonstration); ``high_goal(state)
    -> (I,)``: the desired high-level goal g_H+ (binary); ``outcome(state)``: which of the
    ``num_outcomes`` outcomes the episode asks for (the separated high-level baseline keeps one
    policy per outcome); ``subtask_high_goal(state, i) -> (I,)``: the desired high-level goal
    of subtask i (thesis 5.3.2's g_H+ list; None where the task has no such list);
    ``chain_length``: K where it is known without tracing the task (None: read off ``chain``).
    m_H(s) is derived: subtask i is achieved where ``goal_achieved(m_L(s), option_goals(s)[i])``.
    """
    env: Any
    num_options: int
    option_goals: Callable
    chain: Callable
    high_goal: Callable
    num_outcomes: int = 1
    outcome: Callable = lambda s: jnp.int32(0)
    subtask_high_goal: Callable | None = None
    chain_length: int | None = None


def chain_task(env) -> OptionTask:
    """Any A2 task as an option task: its subgoals are the options, the chain is their order and
    the desired high-level goal is "the final subgoal achieved" (one-hot of the last)."""
    I = env.num_subgoals
    return OptionTask(env, I, env.subgoals, lambda s: jnp.arange(I, dtype=jnp.int32),
                      lambda s: jax.nn.one_hot(I - 1, I), chain_length=I)


def stacking_task(env) -> OptionTask:
    """A UOF stacking task (:mod:`envs_mjx.gripper.stacking`): its subtasks are the options, the chain
    is that of the episode's drawn outcome."""
    chains = jnp.asarray(env.chains, jnp.int32)
    return OptionTask(env, env.num_subtasks, env.subtask_goals,
                      lambda s: chains[s.info["outcome"]], env.high_desired_goal,
                      env.num_outcomes, lambda s: s.info["outcome"], env.high_goal_of_subtask,
                      env.num_subgoals)


def option_task(env) -> OptionTask:
    """The option view of any task: native for the stacking suite, else :func:`chain_task`."""
    return stacking_task(env) if hasattr(env, "subtask_goals") else chain_task(env)


def high_achieved(task: OptionTask, achieved_goal: jax.Array, goals: jax.Array) -> jax.Array:
    """m_H(s) (I,): which subtasks' low-level goals are achieved in the state."""
    return task.env.goal_achieved(achieved_goal[None], goals).astype(jnp.float32)


def high_reward(m_h: jax.Array, g_h: jax.Array) -> jax.Array:
    """r_H = 1[m_H(s') = g_H+] − 1 (element-wise equality, thesis 5.3.2)."""
    return jnp.all(m_h == g_h, axis=-1).astype(jnp.float32) - 1.0


@dataclasses.dataclass(frozen=True)
class UOFConfig:
    """Schedule of parallel UOF training (original-code-notes.md, UOF)."""

    cycles: int = 50
    """cycles per epoch"""
    episodes: int = 16
    """episodes per cycle, rolled out as parallel envs"""
    low_updates: int = 40
    """DDPG steps per cycle"""
    high_updates: int = 40
    """GIOL steps per cycle"""
    batch_size: int = 128
    """mini-batch size of both levels"""
    buffer_capacity: int = 1_000_000
    """transitions per level"""
    her_k: int = 4
    """low-level hindsight goals per transition (future, within the option segment)"""
    sample_by: str = "rows"
    """low-level mini-batches uniform over option segments, then within one (one-step
    segments weigh as much as long ones); "transitions": uniform over the stored transitions,
    as the authors' flat memory (on task 1 it learnt place slower: README, UOF task 1)"""
    test_episodes: int = 30
    """test episodes per evaluation (each of the two kinds)"""
    test_steps: int = 50
    """steps of a test episode"""
    separated: bool = False
    """the separated high-level baseline (thesis Fig. 5.9): one non-goal-conditioned Q per
    outcome (build ``high`` with goal size 0), each with its own buffer of ``buffer_capacity``
    transitions (memory grows with the outcomes: thesis Table 5.3) and its own 40 steps per
    cycle"""
    low_her: str = "truncated"
    """low-level hindsight relabelling (:func:`sample_low`): "truncated", the authors'
    (``LowLevelHindsightReplayBuffer.modify_experiences``: a copy of the option segment cut at
    a drawn step j, conditioned on the goal achieved there, its step j rewarded 0 and final);
    "future": HER ``future`` within the segment, every relabelled step bootstrapped"""
    low_goal_terminal: bool = True
    """the low-level target stops at a transition that achieves its goal (the authors store
    ``1 − sub_goal_done`` as the bootstrap mask); False: it bootstraps there too"""
    high_time_limit_terminal: bool = True
    """the high-level target does not bootstrap from the training episode's last step (the
    authors store ``1 − time_done`` as the bootstrap mask); False: discount 1 at every step,
    whose values settle at −1/(1 − γ) = −50 and so on any clip above it"""
    act_with_targets: bool = True
    """both levels act (training and tests) with their target networks, as the authors'
    ``_select_action`` / ``_select_option`` (``actor_target`` / ``optor_target``); False: with
    the online networks"""


@struct.dataclass
class UOFParams:
    """Per-member plain numbers: η, τ_S, AE on/off, which levels learn (``separate`` mode
    runs the low level alone with η = 1, then the high level on the frozen option), and the
    two rules of the training episodes' goals and option rows, so that runs differing in them
    share one program:

    * ``sample_goals`` (1/0): each training episode's desired high-level goal is drawn
      uniformly among the subtasks of its outcome's chain (thesis 5.3.2 lists a g_H+ per
      subtask, "the high-level policy may be asked to achieve" any; Algorithm 2: "Sample a
      high-level goal"), its demonstration ending at that subtask; 0: always the outcome's
      end subtask. The test ``success`` asks for the end
      subtask, ``success_all_goals`` for each subtask's in turn (:func:`make_evaluate`); the
      separated baseline (no goal input) and tasks without per-subtask goals always train on it.
    * ``trivial_rows`` (1/0): an option segment chosen where its goal already holds gets a
      low-level replay row for its one step (the authors' code, whose option loop runs at least
      one step); 0: no row, as Algorithm
      2 runs no low-level step "while" the goal is achieved (see :func:`store_low`).
    """
    eta: jax.Array
    tau_s: jax.Array
    adaptive: jax.Array
    train_low: jax.Array
    train_high: jax.Array
    sample_goals: jax.Array
    trivial_rows: jax.Array


@struct.dataclass
class HighBuffer:
    """Flat ring of high-level transitions."""
    data: giol.HighTransition
    ptr: jax.Array
    n: jax.Array


@struct.dataclass
class UOFState:
    low: Any
    high: Any
    low_buffer: replay.Buffer
    high_buffer: HighBuffer
    success: jax.Array      # (I,) Polyak-averaged per-subtask success (A2 for the option)
    hp: UOFParams
    key: jax.Array
    env_steps: jax.Array
    episodes: jax.Array     # training episodes so far (high-level ε decay)
    epoch: jax.Array


def high_policy(high, separated: bool):
    """``act(high_state, obs, g_h, outcome, key, eps)`` of the universal Q, or of the
    per-outcome Qs (state stacked over outcomes, no goal input) of the separated baseline."""
    if not separated:
        return lambda hs, obs, g_h, outcome, key, eps: high.act(hs, obs, g_h, key, eps)

    def act(hs, obs, g_h, outcome, key, eps):
        n = jax.tree.leaves(hs)[0].shape[0]
        none = obs[:, :0]
        every = jax.vmap(lambda h, k: high.act(h, obs, none, k, eps))(hs, jax.random.split(key, n))
        return every[outcome, jnp.arange(obs.shape[0])]
    return act


def cut_chains(chains: jax.Array, last: jax.Array) -> jax.Array:
    """(E, K) chains ending at position ``last`` (E,): later positions repeat that subtask, so a
    demonstration stops there."""
    rows = jnp.arange(chains.shape[0])
    return jnp.where(jnp.arange(chains.shape[1]) <= last[:, None], chains,
                     chains[rows, last][:, None])


def make_rollout(task: OptionTask, low, high, steps: int, separated: bool = False,
                 targets: bool = False):
    """``rollout(low_state, high_state, key, demo[E], low_explore, high_eps, sample_goals,
    goal_at)``: E episodes of ``steps`` steps with both levels (Algorithm 2's inner loops);
    ``targets``: both levels act with their target networks (:func:`acting`). A
    new subtask is chosen at step 0 and whenever the current one's low-level goal is achieved:
    by the demonstration (the next subtask of the chain) where ``demo``, else ε-greedy by the
    high-level Q (``high_eps=None``: greedy). ``low_explore``: per-subtask exploration pytree
    or None. ``sample_goals`` (bool, traced or not): each episode's high-level goal is that of a
    uniformly drawn subtask of its chain (the chain cut there; else the end subtask's).
    ``goal_at`` (E,) int or None: the chain position whose subtask's goal each episode asks
    for (the chain cut there; −1: the end subtask's), as the tests of every goal."""
    env, I = task.env, task.num_options
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    option_goals, chain, high_goal = (jax.vmap(f) for f in (task.option_goals, task.chain,
                                                           task.high_goal))
    m_high = jax.vmap(lambda ag, g: high_achieved(task, ag, g))
    high_act = high_policy(high, separated)
    outcome_of = jax.vmap(task.outcome)

    def rollout(low_state, high_state, key, demo, low_explore=None, high_eps=None,
                sample_goals=False, goal_at=None):
        E = demo.shape[0]
        if targets:
            low_state, high_state = acting(low_state), acting(high_state)
        k_reset, k_steps = jax.random.split(key)
        s0 = reset(jax.random.split(k_reset, E))
        chains, g_h, outcome = chain(s0), high_goal(s0), outcome_of(s0)
        K, rows = chains.shape[1], jnp.arange(E)
        if sample_goals is not False or goal_at is not None:   # that subtask ends the chain
            if goal_at is None:                                # (demos stop there)
                drawn = jax.random.randint(jax.random.fold_in(key, 1), (E,), 0, K)
                cut = jnp.broadcast_to(sample_goals, (E,))
            else:
                drawn, cut = goal_at, goal_at >= 0
            last = jnp.where(cut, drawn, K - 1)
            chains = cut_chains(chains, last)
            g_h = jnp.where(cut[:, None],
                            jax.vmap(task.subtask_high_goal)(s0, chains[rows, last]), g_h)

        def body(carry, xs):
            state, option, ptr, choose, done_h = carry
            t, k = xs
            k_h, k_l = jax.random.split(k)
            obs, ag = state.obs["observation"], state.obs["achieved_goal"]
            goals = option_goals(state)
            picked = high_act(high_state, obs, g_h, outcome, k_h, high_eps)
            demo_opt = chains[rows, jnp.minimum(ptr, K - 1)]
            option = jnp.where(choose, jnp.where(demo, demo_opt, picked), option)
            g_l = goals[rows, option]
            pre = env.goal_achieved(ag, g_l)   # the chosen option's goal already holds
            ex = None if low_explore is None else jax.tree.map(lambda x: x[option], low_explore)
            action = low.act(low_state, obs, g_l, k_l, ex)
            nxt = step(state, action)
            ag2 = nxt.obs["achieved_goal"]
            b = env.goal_achieved(ag2, g_l)
            m_h2 = m_high(ag2, option_goals(nxt))
            r_h = high_reward(m_h2, g_h)
            ptr = jnp.where(b & (demo_opt == option), ptr + 1, ptr)
            out = dict(obs=obs, ag=ag, action=action, goal=g_l, new=choose, option=option,
                       pre_achieved=pre, achieved=b, r_h=r_h, next_obs=nxt.obs["observation"],
                       fault=jax.vmap(env.physics_fault)(nxt), before_success=~done_h)
            return (nxt, option, ptr, b, done_h | (r_h == 0)), out

        init = (s0, jnp.zeros(E, jnp.int32), jnp.zeros(E, jnp.int32), jnp.ones(E, bool),
                jnp.zeros(E, bool))
        (last, _, _, _, done_h), out = jax.lax.scan(
            body, init, (jnp.arange(steps), jax.random.split(k_steps, steps)))
        out = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), out)      # (E, T, ...)
        out["obs_all"] = jnp.concatenate([out["obs"], last.obs["observation"][:, None]], 1)
        out["ag_all"] = jnp.concatenate([out["ag"], last.obs["achieved_goal"][:, None]], 1)
        out["high_goal"], out["high_success"], out["outcome"] = g_h, done_h, outcome
        return out

    return rollout


def option_success(out, num_options: int) -> jax.Array:
    """Per-subtask success of a rollout: of the option segments that pursued subtask i, the
    share that achieved it (0 where it was never pursued)."""
    hit = jax.nn.one_hot(out["option"], num_options) * out["achieved"][..., None]
    tried = jax.nn.one_hot(out["option"], num_options) * out["new"][..., None]
    tried, hit = jnp.sum(tried, (0, 1)), jnp.sum(hit, (0, 1))
    return jnp.where(tried > 0, hit / jnp.maximum(tried, 1), 0.0)


def actions_per_subtask(out, valid) -> jax.Array:
    """Low-level actions per achieved subtask until the high-level goal is first achieved
    (thesis Fig. 5.6b), over the ``valid`` episodes."""
    live = out["before_success"] & valid[:, None]
    n = jnp.sum(out["achieved"] & live)
    return jnp.where(n > 0, jnp.sum(live) / jnp.maximum(n, 1), jnp.nan)


def insert_flat(buf: HighBuffer, tr, valid: jax.Array, capacity: int) -> HighBuffer:
    """Write the rows of ``tr`` (N, ...) where ``valid`` after ``buf.ptr`` in a flat ring of
    ``capacity`` transitions; invalid rows are dropped."""
    idx = jnp.where(valid, (buf.ptr + jnp.cumsum(valid) - 1) % capacity, capacity)
    data = jax.tree.map(lambda d, x: d.at[idx].set(x.astype(d.dtype), mode="drop"), buf.data, tr)
    k = jnp.sum(valid).astype(jnp.int32)
    return HighBuffer(data, (buf.ptr + k) % capacity, jnp.minimum(buf.n + k, capacity))


def store_low(low, low_state, buffer: replay.Buffer, out: dict, trivial_rows=False):
    """A rollout's low-level episodes into the buffer, one trajectory row per option (or
    subgoal) segment, faulted episodes dropped; the normaliser sees the good ones. A segment
    whose option's goal already holds where it is chosen (``out["pre_achieved"]``) gets no
    row unless ``trivial_rows`` (bool, traced or not): Algorithm 2's "while not low level goal
    achieved" runs no low-level step for it. Returns ``(low_state, buffer, faulted, length)``."""
    E, T = out["new"].shape
    faulted = jnp.any(out["fault"], axis=1)
    length = jnp.where(faulted, 0, T).astype(jnp.int32)
    keep = (~out["pre_achieved"] | trivial_rows if "pre_achieved" in out
            else jnp.ones((E, T), bool))
    start, end, goal, n_rows = jax.vmap(lambda n, g, l, k: segment_rows(n, g, l, T, k))(
        out["new"], out["goal"], length, keep)
    buffer = replay.insert(buffer, replay.Episodes(
        out["obs_all"], out["ag_all"], out["action"], length, jnp.zeros(E, bool),
        start, end, goal, n_rows))
    seen = jnp.broadcast_to(~faulted[:, None], out["ag_all"].shape[:2])
    return low.observe(low_state, out["obs_all"], out["ag_all"], seen), buffer, faulted, length


def _uniform_int(key, shape, low, high):
    """Uniform integers in ``[low, high)`` with array-valued bounds (high > low)."""
    u = jax.random.uniform(key, shape)
    return jnp.minimum(low + jnp.floor(u * (high - low)).astype(jnp.int32), high - 1)


def sample_low(buffer: replay.Buffer, key, cfg, compute_reward) -> replay.Transition:
    """A low-level mini-batch of ``cfg.batch_size`` from the option-segment rows.

    ``cfg.low_her == "truncated"`` (the authors' ``LowLevelHindsightReplayBuffer``): a
    relabelled sample (probability 1 − 1/(1 + k), as :func:`mjxa2.core.replay.sample`) is a step t
    of a copy of its segment cut at step j ≥ t, conditioned on the goal achieved by step j;
    (t, j) is uniform over the pairs of the segment, as the flat memory holds one transition
    per t ≤ j of each copy. Step j gets reward 0 and no bootstrap, an earlier step the reward
    and bootstrap mask of its original goal (``modify_experiences``). The authors keep up to
    k distinct goals per segment, so that their share of relabelled transitions is about
    k(L+1)/2 against L originals; here it is the fixed 1 − 1/(1 + k). "future":
    :func:`mjxa2.core.replay.sample` with ``future`` (goals from steps after t within the segment,
    rewards recomputed). ``cfg.low_goal_terminal``: a transition whose reward under its goal
    is 0 does not bootstrap (the authors' ``1 − sub_goal_done``).
    """
    if cfg.low_her not in LOW_HERS:
        raise ValueError(f"unknown low_her {cfg.low_her!r}; valid: {', '.join(LOW_HERS)}")
    n = cfg.batch_size
    if cfg.low_her == "future":
        b = replay.sample(buffer, key, n, compute_reward, "future", cfg.her_k, cfg.sample_by)
        if cfg.low_goal_terminal:
            b = b.replace(discount=b.discount * (b.reward != 0).astype(jnp.float32))
        return b
    k_row, k_t, k_her, k_pair = jax.random.split(key, 4)
    if cfg.sample_by == "rows":
        slot, start, end, goal = replay.sample_rows(buffer, k_row, n)
        t = _uniform_int(k_t, (n,), start, end)
    else:
        slot, start, end, goal, t = replay.sample_transitions(buffer, k_row, n)
    L = jnp.maximum(end - start, 1)
    m = _uniform_int(k_pair, (n,), 0, L * (L + 1) // 2)      # pair index: j(j+1)/2 + t
    j = jnp.floor((jnp.sqrt(8.0 * m + 1.0) - 1.0) / 2.0).astype(jnp.int32)
    j = jnp.where((j + 1) * (j + 2) // 2 <= m, j + 1, j)    # float rounding
    j = jnp.where(j * (j + 1) // 2 > m, j - 1, j)
    relabel = jax.random.uniform(k_her, (n,)) < 1.0 - 1.0 / (1.0 + cfg.her_k)
    t = jnp.where(relabel, start + m - j * (j + 1) // 2, t)
    j = start + j
    r = compute_reward(buffer.achieved_goal[slot, t + 1], goal)   # under the original goal
    done = (r == 0) if cfg.low_goal_terminal else jnp.zeros(n, bool)
    done = done | (buffer.terminal[slot] & (t == buffer.length[slot] - 1))
    cut = relabel & (t == j)
    return replay.Transition(
        obs=buffer.obs[slot, t], action=buffer.action[slot, t],
        reward=jnp.where(cut, 0.0, r).astype(jnp.float32), next_obs=buffer.obs[slot, t + 1],
        goal=jnp.where(relabel[:, None], buffer.achieved_goal[slot, j + 1], goal),
        discount=1.0 - (cut | done).astype(jnp.float32))


def acting(state):
    """The agent state whose online networks are replaced by its targets (DDPG's actor,
    GIOL's heads), for acting as the authors' code does; other states unchanged."""
    if hasattr(state, "target_actor"):
        return state.replace(actor=state.target_actor)
    if hasattr(state, "target_params"):
        return state.replace(params=state.target_params)
    return state


def train_low(low, low_state, buffer: replay.Buffer, key, cfg, compute_reward, enabled=True):
    """``cfg.low_updates`` gradient steps on :func:`sample_low` mini-batches; the state is kept
    where ``enabled`` is off or the buffer has no row yet. Returns ``(low_state, losses)``."""
    def one(s, k):
        k1, k2 = jax.random.split(k)
        batch = sample_low(buffer, k1, cfg, compute_reward)
        s, m = low.update(s, batch, k2)
        return s, m["loss"]
    new, loss = jax.lax.scan(one, low_state, jax.random.split(key, cfg.low_updates))
    return _where_tree(enabled & (buffer.cum_rows[-1] > 0), new, low_state), loss


def _where_tree(mask, new, old):
    return jax.tree.map(lambda n, o: jnp.where(mask, n, o), new, old)


def chain_length(task: OptionTask) -> int:
    """K: the number of subtasks in an episode's chain."""
    if task.chain_length is not None:
        return task.chain_length
    return jax.eval_shape(lambda k: task.chain(task.env.reset(k)), jax.random.PRNGKey(0)).shape[0]


def eval_layout(n: int, K: int):
    """The test episodes of one batched rollout: n on the demonstrated chain and n greedy, both
    for the end goal, then K·m greedy and K·m on the chain for the goal at chain position
    e mod K, m = ⌈n / K⌉ (K = 0: none). Returns ``(goal_at, demo, m)``."""
    m = -(-n // K) if K else 0
    at = jnp.arange(K * m) % max(K, 1)
    goal_at = jnp.concatenate([jnp.full(2 * n, -1), at, at])
    demo = jnp.concatenate([jnp.arange(2 * n) < n, jnp.zeros(K * m, bool), jnp.ones(K * m, bool)])
    return goal_at, demo, m


def eval_scores(won: jax.Array, n: int, K: int, m: int) -> dict:
    """``low_success`` / ``success`` (end goal, on the chain / greedy) and, for K > 0, the
    every-goal scores ``success_by_goal`` (K,), ``success_all_goals``, ``low_success_by_goal``,
    ``low_success_all_goals`` from the wins of a :func:`eval_layout` batch."""
    scores = {"low_success": jnp.mean(won[:n]), "success": jnp.mean(won[n:2 * n])}
    if K:
        by_goal = lambda w: jnp.mean(w.reshape(m, K), 0)
        high_k, low_k = by_goal(won[2 * n:2 * n + K * m]), by_goal(won[2 * n + K * m:])
        scores.update(success_by_goal=high_k, success_all_goals=jnp.mean(high_k),
                      low_success_by_goal=low_k, low_success_all_goals=jnp.mean(low_k))
    return scores


def make_evaluate(task: OptionTask, low, high, cfg: UOFConfig):
    """Pure ``evaluate(low_state, high_state, key) -> metrics`` of one member: greedy tests of
    the low level on the demonstrated chains (per-subtask success, the S of A2's adaptive
    exploration, and the whole chain), then of both levels together — one batched rollout of
    2 × ``test_episodes`` episodes of ``test_steps`` steps, the first half on the chains;
    ``first_choice`` (I,): the share of the greedy tests whose first option is each subtask (a
    wrong first option that is never achieved ends the episode's choices). On another task of
    the same shapes it is the zero-shot test of thesis 5.5.4 (RBS 1/2).

    Where the task has a goal per subtask and the high level takes goals, the same rollout
    also runs the authors' code's tests of both levels (``test_optor`` / ``test_actor``: every
    subtask's g_H+ as the desired goal in turn, success if achieved at any step, averaged over
    the goals): ⌈``test_episodes`` / K⌉ episodes per position k of the K-subtask chain (the
    authors run ``test_episodes`` per goal), greedy for ``success_by_goal`` (K,) and its mean
    ``success_all_goals``, on the chain cut at k for ``low_success_by_goal`` and
    ``low_success_all_goals``. ``success`` / ``low_success`` ask for the end subtask only, the
    stricter tests. ``q_s0_end`` (I,): the acting high-level Q(s0, g_H, ·) at the reset states
    of the greedy end-goal tests, averaged over them (universal high level only)."""
    n, I = cfg.test_episodes, task.num_options
    test_rollout = make_rollout(task, low, high, cfg.test_steps, cfg.separated,
                                cfg.act_with_targets)
    every_goal = task.subtask_high_goal is not None and not cfg.separated
    K = chain_length(task) if every_goal else 0

    def evaluate(low_state, high_state, key):
        goal_at, demo, m = eval_layout(n, K)
        out = test_rollout(low_state, high_state, key, demo, goal_at=goal_at if K else None)
        ok = ~jnp.any(out["fault"], 1)                  # a faulted test episode fails
        chain_out, high_out = (jax.tree.map(lambda x: x[part], out)
                               for part in (slice(0, n), slice(n, 2 * n)))
        q = {}
        if not cfg.separated and hasattr(high, "q_values"):
            hs = acting(high_state) if cfg.act_with_targets else high_state
            q["q_s0_end"] = jnp.mean(high.q_values(hs, high_out["obs"][:, 0],
                                                   high_out["high_goal"]), 0)
        return {"subtask_success": option_success(chain_out, I),
                "actions_per_subtask": actions_per_subtask(high_out, ok[n:2 * n]),
                "first_choice": jnp.mean(jax.nn.one_hot(high_out["option"][:, 0], I), 0),
                **q, **eval_scores(out["high_success"] & ok, n, K, m)}

    return evaluate


def make_train(task: OptionTask, low, high, cfg: UOFConfig):
    """Pure ``init(key, hp)`` and ``train_epoch(state) -> (state, metrics)`` of one member
    (Algorithm 2); :func:`vmapped` runs members as one program."""
    env, I = task.env, task.num_options
    T, E = env.episode_length, cfg.episodes
    sep, O = cfg.separated, (task.num_outcomes if cfg.separated else 1)
    can_sample = task.subtask_high_goal is not None and not sep
    train_rollout = make_rollout(task, low, high, T, sep, cfg.act_with_targets)
    evaluate = make_evaluate(task, low, high, cfg)
    cap = cfg.buffer_capacity                 # transitions per high-level buffer
    G_H = 0 if sep else I                     # high-level goal input
    per_outcome = (lambda f: jax.vmap(f)) if sep else (lambda f: f)

    def init(key, hp: UOFParams) -> UOFState:
        k_low, k_high, key = jax.random.split(key, 3)
        low_buffer = replay.init(cfg.buffer_capacity, T, env.obs_size, env.goal_size, T,
                                 (env.action_size,), jnp.float32)
        lead = (O, cap) if sep else (cap,)
        z = lambda *shape, dtype=jnp.float32: jnp.zeros((*lead, *shape), dtype)
        data = giol.HighTransition(z(env.obs_size), z(G_H), z(dtype=jnp.int32), z(), z(),
                                   z(env.obs_size), z())
        zero = jnp.zeros(lead[:-1], jnp.int32)
        high_state = (jax.vmap(high.init)(jax.random.split(k_high, O)) if sep
                      else high.init(k_high))
        return UOFState(low=low.init(k_low), high=high_state, low_buffer=low_buffer,
                        high_buffer=HighBuffer(data, zero, zero),
                        success=jnp.zeros(I), hp=hp, key=key, env_steps=jnp.int32(0),
                        episodes=jnp.int32(0), epoch=jnp.int32(0))

    insert_high = lambda buf, tr, valid: insert_flat(buf, tr, valid, cap)

    def cycle(st: UOFState, _):
        key, k_roll, k_low, k_high = jax.random.split(st.key, 4)
        demo = jax.numpy.arange(E) >= E - jnp.round(st.hp.eta * E)
        explore_low = low.exploration(st.success, st.env_steps, st.hp.adaptive > 0.5)
        out = train_rollout(st.low, st.high, k_roll, demo, explore_low,
                            high.epsilon(st.episodes.astype(jnp.float32)),
                            can_sample and st.hp.sample_goals > 0.5)
        low_state, low_buffer, faulted, length = store_low(low, st.low, st.low_buffer, out,
                                                           st.hp.trivial_rows > 0.5)
        g_h = jnp.broadcast_to(out["high_goal"][:, None], (E, T, I))[..., :G_H]
        flat = lambda x: x.reshape(E * T, *x.shape[2:])
        # the time limit ends the bootstrap (the authors' ``1 − time_done``) or not
        last = jnp.arange(T) == T - 1
        discount = jnp.broadcast_to(1.0 - (last & cfg.high_time_limit_terminal), (E, T))
        tr = giol.HighTransition(flat(out["obs"]), flat(g_h), flat(out["option"]),
                                 flat(out["r_h"]), flat(out["achieved"].astype(jnp.float32)),
                                 flat(out["next_obs"]), flat(discount.astype(jnp.float32)))
        ok = jnp.broadcast_to(~faulted[:, None], (E, T))
        if sep:   # each outcome's transitions go to its own buffer and normaliser
            mine = ok[None] & (out["outcome"][None, :, None] == jnp.arange(O)[:, None, None])
            high_buffer = jax.vmap(insert_high, (0, None, 0))(
                st.high_buffer, tr, mine.reshape(O, E * T))
            high_state = jax.vmap(high.observe, (0, None, None, 0))(
                st.high, out["obs_all"][:, :T], g_h, mine)
        else:
            high_buffer = insert_high(st.high_buffer, tr, ok.reshape(-1))
            high_state = high.observe(st.high, out["obs_all"][:, :T], g_h, ok)

        def high_steps(s, buf, key):
            def one(s, k):
                idx = jax.random.randint(k, (cfg.batch_size,), 0, jnp.maximum(buf.n, 1))
                s, m = high.update(s, jax.tree.map(lambda d: d[idx], buf.data))
                return s, m["loss"]
            s_new, loss = jax.lax.scan(one, s, jax.random.split(key, cfg.high_updates))
            return _where_tree((st.hp.train_high > 0.5) & (buf.n > 0), s_new, s), loss

        low_state, low_loss = train_low(low, low_state, low_buffer, k_low, cfg,
                                        env.compute_reward, st.hp.train_low > 0.5)
        k_high = jax.random.split(k_high, O) if sep else k_high
        high_state, high_loss = per_outcome(high_steps)(high_state, high_buffer, k_high)
        st = st.replace(low=low_state, high=high_state, low_buffer=low_buffer,
                        high_buffer=high_buffer, key=key,
                        env_steps=st.env_steps + jnp.sum(length),
                        episodes=st.episodes + E)
        return st, {"low_loss": jnp.mean(low_loss), "high_loss": jnp.mean(high_loss),
                    "train_high_success": jnp.mean(out["high_success"] & ~faulted),
                    "physics_faults": jnp.sum(faulted).astype(jnp.int32)}

    def train_epoch(st: UOFState):
        st, m = jax.lax.scan(cycle, st, None, length=cfg.cycles)
        key, k_eval = jax.random.split(st.key)
        ev = evaluate(st.low, st.high, k_eval)
        success = explore.update_success(st.success, ev["subtask_success"], st.hp.tau_s)
        st = st.replace(key=key, success=success, epoch=st.epoch + 1)
        metrics = {k: jnp.sum(v) if k == "physics_faults" else jnp.mean(v) for k, v in m.items()}
        metrics.update(ev, S=success, env_steps=st.env_steps,
                       high_epsilon=high.epsilon(st.episodes.astype(jnp.float32)))
        return st, metrics

    return init, train_epoch


def vmapped(task: OptionTask, low, high, cfg: UOFConfig):
    """``init(keys[M], hp[M])`` and ``train_epoch(state[M])`` jitted over a member axis (the
    epoch donates its input)."""
    init, train_epoch = make_train(task, low, high, cfg)
    return (jax.jit(lambda keys, hp: jax.lax.map(lambda a: init(*a), (keys, hp))),
            jax.jit(jax.vmap(train_epoch), donate_argnums=0))


def params(eta=0.75, tau_s=0.3, adaptive=True, mode="parallel", phase=0, sample_goals=True,
           trivial_rows=True) -> UOFParams:
    """Member parameters; ``separate`` mode: phase 0 trains the option alone on demonstrations
    (η = 1), phase 1 the high level alone on the frozen option."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    f = lambda v: jnp.float32(v)
    rules = f(sample_goals), f(trivial_rows)
    if mode == "separate":
        return UOFParams(f(1.0 if phase == 0 else 0.0), f(tau_s), f(adaptive),
                         f(phase == 0), f(phase == 1), *rules)
    return UOFParams(f(eta), f(tau_s), f(adaptive), f(1.0), f(1.0), *rules)

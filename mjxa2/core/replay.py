"""Episode ring buffer with trajectory rows and hindsight relabelling (DESIGN.md; thesis 4.2.1).

Episodes are stored whole: ``obs[S, T+1]``, ``achieved_goal[S, T+1]``, ``action[S, T]``, with
their valid length ``L ≤ T`` and whether the last valid transition is a real termination.
A *trajectory row* ``(start, end, goal)`` of a slot says "transitions ``[start, end)`` of this
episode, conditioned on ``goal``". A plain episode has one row ``(0, L, final goal)``; an
abstractly demonstrated episode has one row per subgoal it pursued, and trajectory
extrapolation (thesis 4.2.3) is just ``start = 0`` for every row — no episode is copied.

Sampling is uniform over valid rows, then uniform over ``t ∈ [start, end)`` (``by="rows"``),
or uniform over the transitions the rows cover, a row weighing its length (``by="transitions"``:
the UOF authors' flat transition memory, whose option segments partition each episode); with
probability ``1 − 1/(1 + k)`` (0.8 for k = 4) the goal is relabelled by one of the HER strategies
below. ``by="authors"`` is the A2 authors' buffer (DRL_Implementation ``HindsightReplayBuffer``:
``modify_episodes`` + ``store_episodes``, ``sample`` = ``random.sample`` over the flat memory):
each row is stored as its ``L = end − start`` transitions plus k relabelled copies of each of
its first ``L − k``, and a mini-batch is uniform over those stored transitions — transition t
weighs ``1 + k·[t < end − k]``, a copy is relabelled, an original never is
(:func:`stored_count` is that number per row).

* ``future``:  achieved goal at ``t' ∈ [t + f, end]`` (same row; ``f = future_from``: 1 as in
  the HER paper, 2 in the authors' buffer, whose copies take the achieved goal stored with a
  later transition ``ind ∈ [t+1, L−1]``, i.e. the state after it),
* ``final``:   achieved goal at ``end`` (same row),
* ``episode``: achieved goal at ``t' ∈ [start, end]`` (same row),
* ``random``:  achieved goal at any stored state of any episode,

and the reward is recomputed with the task's ``compute_reward``. The discount (``terminal``):
``"env"`` — 0 only at a real termination (time limits bootstrap); ``"achieved"`` — also 0 where
the sampled transition's reward is 0 (the goal it is conditioned on is achieved), the authors'
``terminate_on_achieve`` (stored done ``1 − goal_achieved``, and ``d = 0 if r == 0`` for every
HER copy); ``"dqn"`` — the authors' DQN: an original transition ends at the episode's last stored
step (their stored ``1 − done`` with gym's time limit as ``done``), a relabelled one where its
reward is 0. All memory is allocated once (capacity in transitions), all state is in the pytree,
every function is jittable.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

STRATEGIES = ("future", "final", "episode", "random")
SAMPLINGS = ("rows", "transitions", "authors")
TERMINALS = ("env", "achieved", "dqn")


@struct.dataclass
class Buffer:
    obs: jax.Array            # (S, T+1, obs_size)
    achieved_goal: jax.Array  # (S, T+1, goal_size)
    action: jax.Array         # (S, T) int32 or (S, T, action_size) float32
    length: jax.Array         # (S,) int32 valid transitions L
    terminal: jax.Array       # (S,) bool: transition L−1 ends the episode for real
    row_start: jax.Array      # (S, R) int32
    row_end: jax.Array        # (S, R) int32
    row_goal: jax.Array       # (S, R, goal_size)
    n_rows: jax.Array         # (S,) int32 valid rows of each slot (0 = empty slot)
    cum_rows: jax.Array       # (S,) int32 inclusive cumulative sum of n_rows
    ptr: jax.Array            # () int32 next slot to write
    n_filled: jax.Array       # () int32 filled slots

    @property
    def num_slots(self) -> int:
        return self.obs.shape[0]

    @property
    def num_transitions(self) -> jax.Array:
        return jnp.sum(self.length)


@struct.dataclass
class Episodes:
    """A batch of E finished episodes, laid out as the buffer stores them."""
    obs: jax.Array            # (E, T+1, obs_size)
    achieved_goal: jax.Array  # (E, T+1, goal_size)
    action: jax.Array         # (E, T[, A])
    length: jax.Array         # (E,)
    terminal: jax.Array       # (E,)
    row_start: jax.Array      # (E, R)
    row_end: jax.Array        # (E, R)
    row_goal: jax.Array       # (E, R, goal_size)
    n_rows: jax.Array         # (E,)


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    goal: jax.Array
    discount: jax.Array  # 0 at a real termination, 1 otherwise (time limits bootstrap)


def init(capacity: int, episode_length: int, obs_size: int, goal_size: int, max_rows: int,
         action_shape: tuple[int, ...] = (), action_dtype=jnp.int32) -> Buffer:
    """An empty buffer holding ``capacity // episode_length`` episodes."""
    slots = max(1, int(capacity) // episode_length)
    t = episode_length
    z = lambda *shape, dtype=jnp.float32: jnp.zeros(shape, dtype)
    return Buffer(
        obs=z(slots, t + 1, obs_size), achieved_goal=z(slots, t + 1, goal_size),
        action=z(slots, t, *action_shape, dtype=action_dtype),
        length=z(slots, dtype=jnp.int32), terminal=z(slots, dtype=bool),
        row_start=z(slots, max_rows, dtype=jnp.int32), row_end=z(slots, max_rows, dtype=jnp.int32),
        row_goal=z(slots, max_rows, goal_size), n_rows=z(slots, dtype=jnp.int32),
        cum_rows=z(slots, dtype=jnp.int32), ptr=jnp.int32(0), n_filled=jnp.int32(0))


def stored_count(row_start, row_end, n_rows, k: int):
    """Transitions the authors' HER buffer stores for each slot's rows, ``L + k·max(L − k, 0)``
    per row of length L (``modify_episodes``, ``future``: k copies of each of the first L − k
    transitions), summed over the slot's valid rows: ``(S,)``."""
    valid = jnp.arange(row_start.shape[-1]) < n_rows[..., None]
    L = jnp.where(valid, row_end - row_start, 0)
    return jnp.sum(L + k * jnp.maximum(L - k, 0), axis=-1)


def insert(buf: Buffer, ep: Episodes, stored_capacity: int | None = None, k: int = 4) -> Buffer:
    """Write E episodes into the next E slots of the ring (overwriting the oldest).

    ``stored_capacity``: also drop (``n_rows = 0``) the oldest slots beyond the newest ones whose
    :func:`stored_count` sums to at most this many transitions — the authors' 1e6 counts stored
    transitions, HER copies and extrapolated rows included, so it keeps far fewer episodes than
    ``capacity // T`` slots (at least the newest slot is kept); ``None``: slots only."""
    e = ep.length.shape[0]
    idx = (buf.ptr + jnp.arange(e)) % buf.num_slots
    put = lambda dst, src: dst.at[idx].set(src.astype(dst.dtype))
    n_rows = put(buf.n_rows, ep.n_rows)
    ptr = (buf.ptr + e) % buf.num_slots
    n_filled = jnp.minimum(buf.n_filled + e, buf.num_slots)
    if stored_capacity is not None:
        row_start, row_end = put(buf.row_start, ep.row_start), put(buf.row_end, ep.row_end)
        newest_first = (ptr - 1 - jnp.arange(buf.num_slots)) % buf.num_slots
        count = stored_count(row_start, row_end, n_rows, k)[newest_first]
        keep = (jnp.cumsum(count) <= stored_capacity) | (jnp.arange(buf.num_slots) == 0)
        n_filled = jnp.minimum(n_filled, jnp.sum(keep & (count > 0)).astype(jnp.int32))
        n_rows = n_rows.at[newest_first].set(jnp.where(keep, n_rows[newest_first], 0))
    return buf.replace(
        obs=put(buf.obs, ep.obs), achieved_goal=put(buf.achieved_goal, ep.achieved_goal),
        action=put(buf.action, ep.action), length=put(buf.length, ep.length),
        terminal=put(buf.terminal, ep.terminal), row_start=put(buf.row_start, ep.row_start),
        row_end=put(buf.row_end, ep.row_end), row_goal=put(buf.row_goal, ep.row_goal),
        n_rows=n_rows, cum_rows=jnp.cumsum(n_rows).astype(jnp.int32),
        ptr=ptr, n_filled=n_filled)


def _randint(key, shape, low, high):
    """Uniform integers in ``[low, high)`` with array-valued bounds (high > low)."""
    u = jax.random.uniform(key, shape)
    return jnp.minimum(low + jnp.floor(u * (high - low)).astype(jnp.int32), high - 1)


def sample_rows(buf: Buffer, key: jax.Array, n: int):
    """``n`` rows uniformly over all valid rows: (slot, start, end, goal)."""
    total = buf.cum_rows[-1]
    u = _randint(key, (n,), 0, jnp.maximum(total, 1))
    # unrolled: no loop of ~log2(slots) tiny kernels per sample on the GPU (JAX's advice there)
    slot = jnp.searchsorted(buf.cum_rows, u, side="right", method="scan_unrolled")
    slot = slot.astype(jnp.int32)
    r = u - (buf.cum_rows[slot] - buf.n_rows[slot])
    return slot, buf.row_start[slot, r], buf.row_end[slot, r], buf.row_goal[slot, r]


def sample_transitions(buf: Buffer, key: jax.Array, n: int, copies: int | None = None):
    """``n`` transitions uniformly over those the valid rows cover (a row weighs its length):
    (slot, start, end, goal, t) of each one's row. ``copies = k``: uniformly over what the
    authors' buffer stores instead (a row weighs :func:`stored_count`); then also a sixth
    output, whether the drawn transition is a relabelled copy."""
    R = buf.row_start.shape[1]
    valid = jnp.arange(R)[None] < buf.n_rows[:, None]
    length = jnp.where(valid, buf.row_end - buf.row_start, 0)           # (S, R)
    k = 0 if copies is None else copies
    row_len = length + k * jnp.maximum(length - k, 0)                   # stored per row
    slot_len = jnp.sum(row_len, 1)
    cum = jnp.cumsum(slot_len)
    u = _randint(key, (n,), 0, jnp.maximum(cum[-1], 1))
    slot = jnp.searchsorted(cum, u, side="right", method="scan_unrolled").astype(jnp.int32)
    slot = jnp.minimum(slot, buf.num_slots - 1)
    off = u - (cum[slot] - slot_len[slot])                               # within the slot's rows
    cum_row = jnp.cumsum(row_len[slot], 1)                               # (n, R)
    r = jnp.minimum(jnp.sum(cum_row <= off[:, None], 1), R - 1)
    rows = jnp.arange(n)
    u_row = off - (cum_row[rows, r] - row_len[slot, r])                  # within the row
    start = buf.row_start[slot, r]
    out = (slot, start, buf.row_end[slot, r], buf.row_goal[slot, r])
    if copies is None:
        return (*out, start + u_row)
    L = length[slot, r]
    copy = u_row >= L                       # originals first, then k copies per early step
    t = start + jnp.where(copy, (u_row - L) // max(k, 1), u_row)
    return (*out, t, copy)


def sample(buf: Buffer, key: jax.Array, batch_size: int,
           compute_reward: Callable[[jax.Array, jax.Array], jax.Array],
           strategy: str = "future", k: int = 4, by: str = "rows", terminal: str = "env",
           future_from: int = 1) -> Transition:
    """A HER mini-batch (see the module docstring); ``by``: "rows" (uniform over rows, then
    over their transitions), "transitions" or "authors"; ``terminal``: "env", "achieved" or
    "dqn"; ``future_from``: the first future offset. The buffer must hold at least one row."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown HER strategy {strategy!r}; valid: {', '.join(STRATEGIES)}")
    if by not in SAMPLINGS:
        raise ValueError(f"unknown sampling {by!r}; valid: {', '.join(SAMPLINGS)}")
    if terminal not in TERMINALS:
        raise ValueError(f"unknown terminal rule {terminal!r}; valid: {', '.join(TERMINALS)}")
    k_row, k_t, k_her, k_goal, k_slot = jax.random.split(key, 5)
    if by == "rows":
        slot, start, end, goal = sample_rows(buf, k_row, batch_size)
        t = _randint(k_t, (batch_size,), start, end)
    elif by == "transitions":
        slot, start, end, goal, t = sample_transitions(buf, k_row, batch_size)
    else:
        slot, start, end, goal, t, copy = sample_transitions(buf, k_row, batch_size, copies=k)

    if strategy == "future":
        low = jnp.minimum(t + future_from, end)
        g_slot, g_t = slot, _randint(k_goal, (batch_size,), low, end + 1)
    elif strategy == "final":
        g_slot, g_t = slot, end
    elif strategy == "episode":
        g_slot, g_t = slot, _randint(k_goal, (batch_size,), start, end + 1)
    else:  # random
        g_slot = _randint(k_slot, (batch_size,), 0, jnp.maximum(buf.n_filled, 1))
        g_slot = (buf.ptr - 1 - g_slot) % buf.num_slots  # count back from the newest slot
        g_t = _randint(k_goal, (batch_size,), 0, buf.length[g_slot] + 1)
    if by == "authors":
        relabel = copy
    else:
        relabel = jax.random.uniform(k_her, (batch_size,)) < 1.0 - 1.0 / (1.0 + k)
    goal = jnp.where(relabel[:, None], buf.achieved_goal[g_slot, g_t], goal)

    next_ag = buf.achieved_goal[slot, t + 1]
    reward = compute_reward(next_ag, goal)
    last = t == buf.length[slot] - 1
    done = buf.terminal[slot] & last
    if terminal == "achieved":
        done = done | (reward == 0)
    elif terminal == "dqn":
        done = jnp.where(relabel, reward == 0, last)
    return Transition(obs=buf.obs[slot, t], action=buf.action[slot, t],
                      reward=reward, next_obs=buf.obs[slot, t + 1],
                      goal=goal, discount=1.0 - done.astype(jnp.float32))

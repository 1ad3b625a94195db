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

* ``future``:  achieved goal at ``t' ∈ [t+1, end]`` (same row),
* ``final``:   achieved goal at ``end`` (same row),
* ``episode``: achieved goal at ``t' ∈ [start, end]`` (same row),
* ``random``:  achieved goal at any stored state of any episode,

and the reward is recomputed with the task's ``compute_reward``. All memory is allocated once
(capacity in transitions), all state is in the pytree, every function is jittable.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

STRATEGIES = ("future", "final", "episode", "random")
SAMPLINGS = ("rows", "transitions")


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


def insert(buf: Buffer, ep: Episodes) -> Buffer:
    """Write E episodes into the next E slots of the ring (overwriting the oldest)."""
    e = ep.length.shape[0]
    idx = (buf.ptr + jnp.arange(e)) % buf.num_slots
    put = lambda dst, src: dst.at[idx].set(src.astype(dst.dtype))
    n_rows = put(buf.n_rows, ep.n_rows)
    return buf.replace(
        obs=put(buf.obs, ep.obs), achieved_goal=put(buf.achieved_goal, ep.achieved_goal),
        action=put(buf.action, ep.action), length=put(buf.length, ep.length),
        terminal=put(buf.terminal, ep.terminal), row_start=put(buf.row_start, ep.row_start),
        row_end=put(buf.row_end, ep.row_end), row_goal=put(buf.row_goal, ep.row_goal),
        n_rows=n_rows, cum_rows=jnp.cumsum(n_rows).astype(jnp.int32),
        ptr=(buf.ptr + e) % buf.num_slots,
        n_filled=jnp.minimum(buf.n_filled + e, buf.num_slots))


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


def sample_transitions(buf: Buffer, key: jax.Array, n: int):
    """``n`` transitions uniformly over those the valid rows cover (a row weighs its length):
    (slot, start, end, goal, t) of each one's row."""
    R = buf.row_start.shape[1]
    valid = jnp.arange(R)[None] < buf.n_rows[:, None]
    row_len = jnp.where(valid, buf.row_end - buf.row_start, 0)          # (S, R)
    slot_len = jnp.sum(row_len, 1)
    cum = jnp.cumsum(slot_len)
    u = _randint(key, (n,), 0, jnp.maximum(cum[-1], 1))
    slot = jnp.searchsorted(cum, u, side="right", method="scan_unrolled").astype(jnp.int32)
    slot = jnp.minimum(slot, buf.num_slots - 1)
    off = u - (cum[slot] - slot_len[slot])                               # within the slot's rows
    cum_row = jnp.cumsum(row_len[slot], 1)                               # (n, R)
    r = jnp.minimum(jnp.sum(cum_row <= off[:, None], 1), R - 1)
    rows = jnp.arange(n)
    t = buf.row_start[slot, r] + off - (cum_row[rows, r] - row_len[slot, r])
    return slot, buf.row_start[slot, r], buf.row_end[slot, r], buf.row_goal[slot, r], t


def sample(buf: Buffer, key: jax.Array, batch_size: int,
           compute_reward: Callable[[jax.Array, jax.Array], jax.Array],
           strategy: str = "future", k: int = 4, by: str = "rows") -> Transition:
    """A HER mini-batch (see the module docstring); ``by``: "rows" (uniform over rows, then
    over their transitions) or "transitions". The buffer must hold at least one row."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown HER strategy {strategy!r}; valid: {', '.join(STRATEGIES)}")
    if by not in SAMPLINGS:
        raise ValueError(f"unknown sampling {by!r}; valid: {', '.join(SAMPLINGS)}")
    k_row, k_t, k_her, k_goal, k_slot = jax.random.split(key, 5)
    if by == "rows":
        slot, start, end, goal = sample_rows(buf, k_row, batch_size)
        t = _randint(k_t, (batch_size,), start, end)
    else:
        slot, start, end, goal, t = sample_transitions(buf, k_row, batch_size)

    if strategy == "future":
        g_slot, g_t = slot, _randint(k_goal, (batch_size,), t + 1, end + 1)
    elif strategy == "final":
        g_slot, g_t = slot, end
    elif strategy == "episode":
        g_slot, g_t = slot, _randint(k_goal, (batch_size,), start, end + 1)
    else:  # random
        g_slot = _randint(k_slot, (batch_size,), 0, jnp.maximum(buf.n_filled, 1))
        g_slot = (buf.ptr - 1 - g_slot) % buf.num_slots  # count back from the newest slot
        g_t = _randint(k_goal, (batch_size,), 0, buf.length[g_slot] + 1)
    relabel = jax.random.uniform(k_her, (batch_size,)) < 1.0 - 1.0 / (1.0 + k)
    goal = jnp.where(relabel[:, None], buf.achieved_goal[g_slot, g_t], goal)

    next_ag = buf.achieved_goal[slot, t + 1]
    terminal = buf.terminal[slot] & (t == buf.length[slot] - 1)
    return Transition(obs=buf.obs[slot, t], action=buf.action[slot, t],
                      reward=compute_reward(next_ag, goal), next_obs=buf.obs[slot, t + 1],
                      goal=goal, discount=1.0 - terminal.astype(jnp.float32))

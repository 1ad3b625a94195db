"""The goal-env protocol and the task registry.

A task is a :class:`GoalEnv`, i.e. a ``brax.envs.base.Env`` whose ``State.obs`` is the dict
``{"observation", "achieved_goal", "desired_goal"}`` (Gymnasium's GoalEnv convention) and
``State.done`` marks a real termination (never a time limit: episodes are cut at
``episode_length`` by the training loop, and such cuts are bootstrapped).

Besides ``reset(key)`` / ``step(state, action)`` every task provides pure, vmappable functions:

* ``compute_reward(achieved_goal, desired_goal)``: the sparse reward 0 / −1 of thesis 4.2.2;
* ``goal_achieved(achieved_goal, desired_goal)``: the threshold test δ_d behind that reward;
* ``subgoals(state)``: the abstract demonstration, the chain of I subgoals (thesis 4.2.3),
  shape ``(I, goal_size)``; the last one is the final goal;
* ``final_goal(state)``: the desired goal of the task;
* ``physics_fault(state)``: whether a (stepped) state is broken — by default any leaf of
  ``state.obs`` non-finite or beyond ±``fault_limit``; simulator tasks also check their
  ``qpos``/``qvel``. The training loop freezes a faulted env at its last good state, drops the
  episode from the replay buffer and counts it (``mjxa2.a2.loop``).

HER only needs the first two on stored data, so relabelling never touches the simulator.

The registry holds every task under one name space, each entry of one *kind*:

* ``"goal"`` — a :class:`GoalEnv` (GridDoorKey, the A2 gripper tasks, the UOF stacking suite);
* ``"hooks"`` — a GAM hook task (thesis 6.3.3, 6.4.1): an :class:`envs_mjx.hooks.hook_manip.HookManip`
  on its hook scene, which is not a GoalEnv — its episodes start from a recorded grasp and end
  with a lift test, with no goal and no subgoals (``envs_mjx.hooks.tasks``).

``make(name)`` builds any of them and ``names()`` lists them all; ``names(kind)`` lists one kind
(the A2 / UOF command lines take ``names("goal")``).
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

__all__ = ["GoalEnv", "State", "KINDS", "make", "names", "default_config", "register",
           "where_batch"]


class GoalEnv(Env, abc.ABC):
    """Goal-conditioned task. Subclasses set the class attributes below from their config."""

    #: size of ``obs["observation"]``
    obs_size: int
    #: size of ``obs["achieved_goal"]`` and ``obs["desired_goal"]``
    goal_size: int
    #: number I of subgoals in the abstract demonstration (the last is the final goal)
    num_subgoals: int
    #: control steps per episode T
    episode_length: int
    #: number of discrete actions, or 0 for a continuous action space of ``action_size`` dims
    num_actions: int
    #: Euclidean distance under which a goal counts as achieved
    distance_threshold: float
    #: |value| of an observation beyond which the state counts as a physics fault
    fault_limit: float = 1e4

    def __init__(self, config: Any):
        self.config = config

    # --- brax Env API -------------------------------------------------------------------------
    @property
    def observation_size(self) -> dict[str, int]:
        return {"observation": self.obs_size, "achieved_goal": self.goal_size,
                "desired_goal": self.goal_size}

    @property
    def discrete(self) -> bool:
        return self.num_actions > 0

    # --- goal functions ----------------------------------------------------------------------
    def goal_achieved(self, achieved_goal: jax.Array, desired_goal: jax.Array) -> jax.Array:
        d = jnp.linalg.norm(achieved_goal - desired_goal, axis=-1)
        return d <= self.distance_threshold

    def compute_reward(self, achieved_goal: jax.Array, desired_goal: jax.Array) -> jax.Array:
        """Sparse reward of thesis 4.2.2: 0 when the goal is achieved, −1 otherwise."""
        return self.goal_achieved(achieved_goal, desired_goal).astype(jnp.float32) - 1.0

    @abc.abstractmethod
    def subgoals(self, state: State) -> jax.Array:
        """The abstract demonstration for this state, shape ``(num_subgoals, goal_size)``."""

    def final_goal(self, state: State) -> jax.Array:
        return state.obs["desired_goal"]

    def physics_fault(self, state: State) -> jax.Array:
        """Bool scalar: the state left the finite, sane range (NaN, ±inf or an observation
        beyond ±``fault_limit``). Override to also check the simulator state, calling super."""
        # |NaN| <= limit is False, so this also catches NaN and ±inf
        ok = [jnp.all(jnp.abs(jnp.asarray(x, jnp.float32)) <= self.fault_limit)
              for x in jax.tree.leaves(state.obs)]
        return ~jnp.all(jnp.stack(ok))

    def physics_overflow(self, state: State) -> jax.Array:
        """Bool scalar: the simulator dropped contacts or constraints for lack of room (MuJoCo
        Warp; :meth:`physics_fault` counts it too). False for tasks without such limits."""
        return jnp.bool_(False)

    def oracle_solvable(self, state: State) -> jax.Array | None:
        """Whether an optimal controller reaches the final goal within ``episode_length`` steps
        from this (reset) state; ``None`` when the task has no such oracle."""
        return None


def where_batch(mask: jax.Array, new: Any, old: Any) -> Any:
    """Per batch element, ``new`` where ``mask`` else ``old``, leaf by leaf (``mask`` of shape
    ``(E,)`` against leaves ``(E, ...)``). A leaf that does not start with the batch axes is
    shared by the whole batch — MuJoCo Warp's contact pool, sized for all worlds of a call —
    and is taken from ``new``: the simulator rebuilds it at every step."""
    def pick(n, o):
        n, o = jnp.asarray(n), jnp.asarray(o)
        if n.shape[:mask.ndim] != mask.shape:
            return n
        m = mask.reshape(mask.shape + (1,) * (n.ndim - mask.ndim))
        return jnp.where(m, n, o)
    return jax.tree.map(pick, new, old)


# --- registry ---------------------------------------------------------------------------------
#: the kinds of registered task: GoalEnvs, and the GAM hook tasks (see the module docstring)
KINDS = ("goal", "hooks")


@dataclasses.dataclass(frozen=True)
class _Entry:
    env_cls: Callable[[Any], Any]
    default_config: Callable[[], Any]
    kind: str


_REGISTRY: dict[str, _Entry] = {}


def register(name: str, env_cls: Callable[[Any], Any], default_config: Callable[[], Any],
             kind: str = "goal"):
    """Register a task; ``default_config()`` must return a fresh frozen dataclass and
    ``env_cls(config)`` build the task: a :class:`GoalEnv` for kind ``"goal"``."""
    if kind not in KINDS:
        raise ValueError(f"unknown task kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    if name in _REGISTRY:
        raise ValueError(f"task {name!r} is already registered")
    _REGISTRY[name] = _Entry(env_cls, default_config, kind)


def names(kind: str | None = None) -> list[str]:
    """The registered task names of ``kind`` (all kinds: ``None``), sorted."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown task kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    return sorted(n for n, e in _REGISTRY.items() if kind is None or e.kind == kind)


def _entry(name: str) -> _Entry:
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(names())}")
    return _REGISTRY[name]


def default_config(name: str) -> Any:
    """A fresh copy of the task's default config."""
    return _entry(name).default_config()


def make(name: str, **overrides: Any) -> Any:
    """Build task ``name`` (a :class:`GoalEnv` where its kind is ``"goal"``); ``overrides``
    replace fields of its default config.

    Raises ``ValueError`` naming the valid choices for an unknown task or field.
    """
    entry = _entry(name)
    cfg = entry.default_config()
    fields = [f.name for f in dataclasses.fields(cfg)]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"unknown override(s) {', '.join(unknown)} for task {name!r}; "
                         f"valid fields: {', '.join(fields)}")
    return entry.env_cls(dataclasses.replace(cfg, **overrides))

"""The tasks. ``envs_mjx.make(name, **overrides)`` builds one; ``envs_mjx.names()`` lists them."""

from envs_mjx import grid_door_key  # noqa: F401  (registers grid_door_key_*)
from envs_mjx.core import GoalEnv, State, default_config, make, names

__all__ = ["GoalEnv", "State", "default_config", "make", "names"]

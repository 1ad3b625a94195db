"""The tasks. ``envs_mjx.make(name, **overrides)`` builds one; ``envs_mjx.names()`` lists them."""

from envs_mjx import blocks, grid_door_key  # noqa: F401  (register the tasks)
from envs_mjx import chest  # noqa: F401
from envs_mjx import stacking  # noqa: F401
from envs_mjx.core import GoalEnv, State, default_config, make, names

__all__ = ["GoalEnv", "State", "default_config", "make", "names"]

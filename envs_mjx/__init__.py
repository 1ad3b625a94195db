"""The tasks. ``envs_mjx.make(name, **overrides)`` builds one; ``envs_mjx.names()`` lists them.

* :mod:`envs_mjx.core` — the goal-env protocol and the task registry;
* :mod:`envs_mjx.gridworld` — GridDoorKey (thesis 4.3.1);
* :mod:`envs_mjx.gripper` — the MJX gripper scene, the A2 manipulation tasks and the UOF
  stacking suite (thesis 4.3, 5.3.2);
* :mod:`envs_mjx.hooks` — the GAM hook scenes and manipulation task (thesis 6.3.3, 6.4.1).
"""

from envs_mjx.gridworld import grid_door_key  # noqa: F401  (register the tasks)
from envs_mjx.gripper import blocks, chest, stacking  # noqa: F401
from envs_mjx.hooks import tasks  # noqa: F401
from envs_mjx.core import GoalEnv, State, default_config, make, names

__all__ = ["GoalEnv", "State", "default_config", "make", "names"]

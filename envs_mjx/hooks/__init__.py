"""The GAM hook tasks (thesis 6.3.3, 6.4.1): piles of hooks to grasp and disentangle.

* ``hook_scene`` — the hook scenes (2C, 3C, 4C, 3C+, 3S), drop-and-settle, the lift test;
* ``hook_manip`` — the manipulation task (action sets CM / HM / SLM, Eq. 6.3);
* ``tasks`` — the hook tasks' entries in the :mod:`envs_mjx` registry.
"""

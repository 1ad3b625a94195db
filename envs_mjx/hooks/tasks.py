"""The GAM hook tasks in the :mod:`envs_mjx` registry, kind ``"hooks"`` (see
:mod:`envs_mjx.core`): ``hooks_2c``, ``hooks_3c``, ``hooks_4c``, ``hooks_3cplus`` and ``hooks_3s``,
one per hook scene of :data:`~envs_mjx.hooks.hook_scene.TASKS` (thesis 6.4.1, Fig. 6.4–6.5).

``envs_mjx.make("hooks_3c")`` builds the manipulation task
(:class:`~envs_mjx.hooks.hook_manip.HookManip`, CM actions) on its scene; the overrides are the
fields of :class:`HookTaskConfig`, e.g. ``manip=ManipConfig(action_set="HM")``.
"""

from __future__ import annotations

import dataclasses
import functools

from envs_mjx.core import register
from envs_mjx.hooks.hook_manip import HookManip, ManipConfig
from envs_mjx.hooks.hook_scene import TASKS, HookConfig, HookScene


@dataclasses.dataclass(frozen=True)
class HookTaskConfig:
    """A hook task: its scene's settings and its manipulation episode's."""

    hooks: HookConfig = HookConfig()
    """the hook scene (its ``task`` is the registered name's)"""
    manip: ManipConfig = ManipConfig()
    """the manipulation episode and action set"""


def task_name(task: str) -> str:
    """The registry name of hook scene ``task`` (``"3C+"`` → ``"hooks_3cplus"``)."""
    return "hooks_" + task.lower().replace("+", "plus")


def make_hook_task(task: str, cfg: HookTaskConfig) -> HookManip:
    """The manipulation task of ``cfg`` on hook scene ``task``."""
    if cfg.hooks.task != task:
        raise ValueError(f"{task_name(task)} is hook scene {task}; its hooks config has task "
                         f"{cfg.hooks.task!r}")
    return HookManip(HookScene(cfg.hooks), cfg.manip)


for _task in TASKS:
    register(task_name(_task), functools.partial(make_hook_task, _task),
             functools.partial(HookTaskConfig, HookConfig(task=_task)), kind="hooks")

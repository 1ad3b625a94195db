"""The task registry: every name ``envs_mjx.names()`` lists is built by ``envs_mjx.make``."""

import jax
import pytest

import envs_mjx
from envs_mjx.core import KINDS, GoalEnv
from envs_mjx.hooks import tasks as hook_tasks
from envs_mjx.hooks.hook_manip import HookManip, ManipConfig
from envs_mjx.hooks.hook_scene import TASKS, HookConfig

pytestmark = pytest.mark.slow   # MJX models of every task / MuJoCo Warp kernels


@pytest.mark.parametrize("name", envs_mjx.names())
def test_make_builds_every_registered_task(name):
    env = envs_mjx.make(name)
    if name in envs_mjx.names("goal"):
        assert isinstance(env, GoalEnv)
    else:
        assert isinstance(env, HookManip) and env.scene.cfg.task in TASKS


def test_names_are_the_kinds_together():
    assert sorted(sum((envs_mjx.names(k) for k in KINDS), [])) == envs_mjx.names()
    assert envs_mjx.names("hooks") == sorted(hook_tasks.task_name(t) for t in TASKS)
    assert hook_tasks.task_name("3C+") == "hooks_3cplus"
    with pytest.raises(ValueError, match="valid kinds: goal, hooks"):
        envs_mjx.names("bogus")


def test_small_tasks_reset():
    for n in (15, 25, 35):
        s = envs_mjx.make(f"grid_door_key_{n}").reset(jax.random.PRNGKey(0))
        assert s.obs["observation"].shape == (9,)


def test_hook_task_overrides_and_errors():
    hm = envs_mjx.make("hooks_2c", manip=ManipConfig(action_set="HM"))
    assert hm.cfg.action_set == "HM" and hm.scene.n_hooks == 2
    assert envs_mjx.make("hooks_3cplus").scene.kind == "C+"
    with pytest.raises(ValueError, match="hooks_2c is hook scene 2C"):
        envs_mjx.make("hooks_2c", hooks=HookConfig(task="3C"))
    with pytest.raises(ValueError, match="valid fields: hooks, manip"):
        envs_mjx.make("hooks_2c", bogus=1)
    with pytest.raises(ValueError, match="valid tasks: .*hooks_3s"):
        envs_mjx.make("hooks_5c")

"""A UOF or HAC run rebuilt from its saved config (``config.json``, written by ``train.py uof``
/ ``hac``): the stacking tasks it can name, its members' parameters, its option task, agents
and loop config, and the shapes its checkpoint restores into. ``train.py`` builds its program
from these and ``eval.py`` its tests, so that both read a config the same way, old configs
included (a key a config lacks gives the rule the run was made with)."""

from __future__ import annotations

#: the registered stacking tasks a UOF / HAC run trains or tests on
TASKS = ("uof_task1", "uof_task2", "uof_task3", "uof_task4", "uof_pyramid", "uof_rotation",
         "uof_rbs1", "uof_rbs2")


def task_arg(task: str) -> str:
    """``uof_task1`` → ``1``, ``uof_pyramid`` → ``pyramid``: a task's name on a command line."""
    return task.removeprefix("uof_").removeprefix("task")


#: the command-line names of :data:`TASKS`, for an error message
VALID_TASKS = ", ".join(task_arg(t) for t in TASKS)


def task_name(arg: str) -> str | None:
    """``1`` / ``pyramid`` / ``uof_task1`` → the registered task name; None if unknown."""
    name = arg if arg.startswith("uof_") else f"uof_task{arg}" if arg.isdigit() else f"uof_{arg}"
    return name if name in TASKS else None


def separated(config: dict) -> bool:
    """Does the run's high level hold one Q per outcome (``--high separated``, Fig. 5.9)."""
    return bool(config["run"].get("separated", False))


def member_params(config: dict, phase: int):
    """The members' :func:`mjxa2.uof.framework.params` stacked on a leading axis, for training
    phase ``phase`` (0; 1: the high level learns, ``separate`` mode after pre-training)."""
    import jax
    import jax.numpy as jnp

    from mjxa2.uof import framework as uof
    # configs without per-member rules: the goal rule in "run" (absent: the end goal only);
    # their trivial-row rule is not recorded (read as no rows)
    legacy = config["run"].get("sample_goals", False)
    hps = [uof.params(eta=m["demo"], tau_s=config["tau_s"], adaptive=m["ae"],
                      mode=config["mode"], phase=phase, sample_goals=m.get("sample", legacy),
                      trivial_rows=m.get("trivial", False))
           for m in config["members"]]
    return jax.tree.map(lambda *x: jnp.stack(x), *hps)


def from_config(config: dict, env):
    """The run's option task, low and high agents, loop config and ``vmapped`` constructor
    (:func:`mjxa2.uof.framework.vmapped` or :func:`mjxa2.uof.hac.vmapped`) on ``env``, from its
    config: ``(task, low, high, loop_config, vmapped)``."""
    from mjxa2.uof import framework as uof
    from mjxa2.agents import ddpg, giol

    task = uof.option_task(env)
    T = float(env.episode_length)
    clip = lambda v: (-(T if v == "T" else float(v)), 0.0)
    run = dict(config["run"])
    # configs without these keys ran the rules that preceded them
    for k, v in (("low_her", "future"), ("low_goal_terminal", False),
                 ("act_with_targets", False), ("high_time_limit_terminal", False)):
        run.setdefault(k, v)
    if config["experiment"] == "hac":
        run.pop("high_time_limit_terminal")
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(tau=0.1, value_clip=clip(config.get("low_clip", 25.0))))
    if config["experiment"] == "hac":
        from mjxa2.uof import hac
        H = config["horizon"]
        high = ddpg.make_ddpg(env.obs_size, env.goal_size, env.goal_size,
                              ddpg.DDPGConfig(tau=0.1, value_clip=(-float(-(-env.episode_length // H)), 0.0)))
        cfg = hac.HACConfig(horizon=H, **run, test_steps=env.config.test_episode_length)
        return task, low, high, cfg, hac.vmapped
    high = giol.make_giol(env.obs_size, 0 if separated(config) else task.num_options,
                          task.num_options,
                          giol.GIOLConfig(value_clip=clip(config.get("high_clip", "T"))))
    run.pop("sample_goals", None)                # a member parameter
    run.setdefault("sample_by", "rows")          # configs without it: rows
    cfg = uof.UOFConfig(**run, test_steps=env.config.test_episode_length)
    return task, low, high, cfg, uof.vmapped


def checkpoint_template(config: dict, env):
    """The shapes of the run's state (all members) on ``env``, without compiling: the template
    its checkpoint restores into."""
    import jax
    import jax.numpy as jnp

    task, low, high, cfg, vmapped = from_config(config, env)
    init, _ = vmapped(task, low, high, cfg)
    keys = jax.ShapeDtypeStruct((len(config["members"]), 2), jnp.uint32)
    return jax.eval_shape(lambda k: init(k, member_params(config, 0)), keys)

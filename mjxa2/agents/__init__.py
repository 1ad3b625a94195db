"""Agents: pure ``init`` / ``act`` / ``update`` / ``observe`` / ``exploration`` functions over
flax.struct pytrees. ``dqn`` needs a discrete-action task, ``ddpg`` and ``sac`` a continuous one."""

from mjxa2.agents import common, ddpg, dqn, sac

AGENTS = ("dqn", "ddpg", "sac")
DISCRETE = {"dqn": True, "ddpg": False, "sac": False}


def make(name: str, env):
    """Build agent ``name`` for ``env`` (a GoalEnv)."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(AGENTS)}")
    if DISCRETE[name] != env.discrete:
        kind = "discrete" if DISCRETE[name] else "continuous"
        raise ValueError(f"agent {name} needs a {kind}-action task")
    if name == "dqn":
        return dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions)
    if name == "ddpg":
        return ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                              ddpg.DDPGConfig(init_gain=common.A2_INIT_GAIN))
    return sac.make_sac(env.obs_size, env.goal_size, env.action_size,
                        sac.SACConfig(init_gain=common.A2_INIT_GAIN))

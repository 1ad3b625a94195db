"""Agents: pure ``init`` / ``act`` / ``update`` / ``observe`` / ``exploration`` functions over
flax.struct pytrees. ``dqn`` needs a discrete-action task, ``ddpg`` and ``sac`` a continuous one."""

from mjxa2.agents import ddpg, dqn, sac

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
    maker = ddpg.make_ddpg if name == "ddpg" else sac.make_sac
    return maker(env.obs_size, env.goal_size, env.action_size)

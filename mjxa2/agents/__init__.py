"""Agents: pure ``init`` / ``act`` / ``update`` functions over flax.struct pytrees."""

from mjxa2.agents import dqn

AGENTS = ("dqn",)


def make(name: str, **kwargs):
    """Build agent ``name`` (``dqn``)."""
    if name == "dqn":
        return dqn.make_dqn(**kwargs)
    raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(AGENTS)}")

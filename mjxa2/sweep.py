"""Seeds × hyper-parameter grids as one leading "member" axis, sharded over devices.

Member order is grid-major, seed-minor: every grid point runs all seeds, and seed ``s`` has the
same key ``PRNGKey(s)`` at every grid point (common random numbers across the grid).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjxa2.loop import HParams

#: sweepable plain-number hyper-parameters and their valid ranges (low, high, closed-low)
GRID_PARAMS = {"eta": (0.0, 1.0, True), "tau_s": (0.0, 1.0, False), "lr": (0.0, 1.0, False)}


def check_value(name: str, value: float) -> str | None:
    """An error message if ``value`` is out of range for ``name``, else None."""
    lo, hi, closed_lo = GRID_PARAMS[name]
    ok = (lo <= value if closed_lo else lo < value) and value <= hi
    return None if ok else f"{name}={value} is out of range {'[' if closed_lo else '('}{lo}, {hi}]"


def parse_grid(specs: list[str]) -> dict[str, list[float]]:
    """``["eta=0.25,0.5", "tau_s=0.3"]`` → ``{"eta": [0.25, 0.5], "tau_s": [0.3]}``;
    raises ValueError naming the valid parameters and ranges."""
    grid: dict[str, list[float]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        if not sep or name not in GRID_PARAMS:
            raise ValueError(f"bad --grid {spec!r}: use NAME=V1,V2,... with NAME in "
                             f"{', '.join(GRID_PARAMS)}")
        if name in grid:
            raise ValueError(f"--grid {name} given twice")
        try:
            vals = [float(v) for v in values.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"bad --grid {spec!r}: values must be numbers") from None
        if not vals:
            raise ValueError(f"bad --grid {spec!r}: no values")
        for v in vals:
            err = check_value(name, v)
            if err:
                raise ValueError(err)
        grid[name] = vals
    return grid


def members(seeds: list[int], grid: dict[str, list[float]], base: dict[str, float]) -> list[dict]:
    """One dict per member: its seed and every grid parameter's value."""
    names = list(grid)
    out = []
    for point in itertools.product(*(grid[n] for n in names)):
        values = {**base, **dict(zip(names, point))}
        out.extend({"seed": s, **values} for s in seeds)
    return out


def member_inputs(ms: list[dict]) -> tuple[jax.Array, HParams]:
    keys = jax.vmap(jax.random.PRNGKey)(jnp.array([m["seed"] for m in ms]))
    f = lambda k: jnp.array([m[k] for m in ms], jnp.float32)
    return keys, HParams(eta=f("eta"), tau_s=f("tau_s"), lr=f("lr"))


def shard(tree, n_members: int):
    """Split the member axis over all devices when it divides evenly; else leave it."""
    devices = jax.devices()
    if len(devices) == 1 or n_members % len(devices):
        return tree
    sharding = NamedSharding(Mesh(np.array(devices), ("members",)), PartitionSpec("members"))
    return jax.device_put(tree, sharding)

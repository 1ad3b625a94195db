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

from mjxa2.a2.loop import HParams

from mjxa2.a2 import demos as a2

#: sweepable hyper-parameters: numeric ones with their range (low, high, closed-low), and the
#: A2 variant, which maps onto the leaves η and ``adaptive`` (see HParams)
GRID_PARAMS = {"eta": (0.0, 1.0, True), "tau_s": (0.0, 1.0, False), "lr": (0.0, 1.0, False),
               "variant": a2.VARIANTS}


def check_value(name: str, value) -> str | None:
    """An error message if ``value`` is out of range for ``name``, else None."""
    if name == "variant":
        return None if value in a2.VARIANTS else (
            f"unknown variant {value!r}; valid variants: {', '.join(a2.VARIANTS)}")
    lo, hi, closed_lo = GRID_PARAMS[name]
    ok = (lo <= value if closed_lo else lo < value) and value <= hi
    return None if ok else f"{name}={value} is out of range {'[' if closed_lo else '('}{lo}, {hi}]"


def parse_grid(specs: list[str]) -> dict[str, list[float]]:
    """``["eta=0.25,0.5", "variant=ad,adae"]`` → ``{"eta": [0.25, 0.5], "variant": ["ad", "adae"]}``;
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
            vals = [v.strip() if name == "variant" else float(v)
                    for v in values.split(",") if v.strip()]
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


def members(seeds: list[int], grid: dict[str, list], base: dict,
            also: list[dict[str, list]] = ()) -> list[dict]:
    """One dict per member: its seed and every grid parameter's value. ``also``: more grids,
    each a Cartesian block of its own, whose points join ``grid``'s (a point already present
    is not repeated) — e.g. the η and τ_S ablations in the program of Fig. 4.9's variants."""
    points: list[dict] = []
    for block in (grid, *also):
        names = list(block)
        for point in itertools.product(*(block[n] for n in names)):
            values = {**base, **dict(zip(names, point))}
            if values not in points:
                points.append(values)
    return [{"seed": s, **values} for values in points for s in seeds]


def member_inputs(ms: list[dict]) -> tuple[jax.Array, HParams]:
    """Keys and leaves of the members; a member without ``variant`` is ``adae``."""
    keys = jax.vmap(jax.random.PRNGKey)(jnp.array([m["seed"] for m in ms]))
    f = lambda vals: jnp.array(vals, jnp.float32)
    variant = [m.get("variant", "adae") for m in ms]
    return keys, HParams(
        eta=f([m["eta"] if a2.uses_demos(v) else 0.0 for m, v in zip(ms, variant)]),
        tau_s=f([m["tau_s"] for m in ms]), lr=f([m["lr"] for m in ms]),
        adaptive=f([float(a2.uses_adaptive_exploration(v)) for v in variant]))


def shard(tree, n_members: int):
    """Split the member axis over all devices when it divides evenly; else leave it."""
    devices = jax.devices()
    if len(devices) == 1 or n_members % len(devices):
        return tree
    sharding = NamedSharding(Mesh(np.array(devices), ("members",)), PartitionSpec("members"))
    return jax.device_put(tree, sharding)

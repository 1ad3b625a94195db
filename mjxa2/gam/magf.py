"""Algorithm 3 of the thesis (6.3.2, general-affordance manipulation) as one jittable program:
recorded grasps → GAP's predicted consequences → the MAGF filters I / II / III → the
manipulation policy run from each kept grasp → the metrics of Fig. 6.7.

Static shapes: the episode from every grasp is run and the discarded ones are masked out of the
metrics. Episodes are independent and the policy is greedy, so this equals running only the
kept grasps (tested), at the price of simulating the discarded ones too."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from mjxa2.gam import gap

FILTERS = ("all",) + gap.STRATEGIES          # "all": no filter (CM alone)


def make_algorithm3(task, policy_fn: Callable, gap_config: gap.GAPConfig = gap.GAPConfig(),
                    batch_size: int | None = None):
    """``run(gap_params, grasps, x, y1_min, y3_max) → (metrics, outcomes)``.

    ``task``: has ``label_grasps(policy_fn, grasps, batch_size)`` (:class:`HookManip`,
    :class:`mjxa2.gam.data.FromRestart`); ``policy_fn(obs) → action``, greedy; ``x``: GAP's
    input per grasp (:func:`mjxa2.gam.gap.grasp_input`); the thresholds are traced, so other values
    reuse the compiled program. ``metrics[f]`` for each of :data:`FILTERS`: ``kept`` grasps,
    share ``discarded``, and separation / drop rate and mean movement of the other hooks (m)
    over the kept episodes whose physics did not overflow (NaN when there is none), and
    ``physics_overflows``, the kept episodes whose physics did (MuJoCo Warp; left out of the
    rates); ``outcomes``: every grasp's episode."""

    def run(gap_params, grasps, x, y1_min, y3_max):
        pred = gap.predict(gap_params, x, gap_config)
        out = task.label_grasps(policy_fn, grasps, batch_size)
        masks = {"all": jnp.ones(pred.separated.shape, bool)}
        masks.update({s: gap.keep(pred, s, y1_min, y3_max) for s in gap.STRATEGIES})
        return {f: _rates(out, m) for f, m in masks.items()}, out

    return run


def _rates(out, kept: jax.Array) -> dict:
    n = jnp.sum(kept)
    overflow = jnp.broadcast_to(jnp.asarray(out.overflow, bool), kept.shape)
    sound = kept & ~overflow
    n_sound = jnp.sum(sound)

    def mean(v):
        s = jnp.sum(jnp.where(sound, jnp.asarray(v, jnp.float32), 0.0))
        return jnp.where(n_sound > 0, s / jnp.maximum(n_sound, 1), jnp.nan)

    return {"kept": n, "discarded": 1.0 - n / kept.size, "separated": mean(out.separated),
            "dropped": mean(out.dropped), "movement": mean(out.movement),
            "physics_overflows": n - n_sound}

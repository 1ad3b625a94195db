"""Shared timing for the loop benchmarks."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from mjxa2.a2 import loop, sweep


def timed_epochs(env, agent, cfg: loop.RunConfig, seeds: int, epochs: int = 1) -> dict:
    """``seeds`` adae members in one program: the first (compiling) epoch, then ``epochs``
    timed ones. Returns the final state, metrics, times and the timed epochs' env steps."""
    init, train_epoch = loop.vmapped(env, agent, cfg)
    ms = sweep.members(list(range(seeds)), {},
                       {"variant": "adae", "eta": 0.75, "tau_s": 0.3, "lr": 1e-3})
    t = time.perf_counter()
    ts = init(*sweep.member_inputs(ms))
    ts, m = train_epoch(ts)
    jax.block_until_ready(m)
    first = time.perf_counter() - t
    steps0 = int(np.sum(ts.env_steps))
    t = time.perf_counter()
    for _ in range(epochs):
        ts, m = train_epoch(ts)
    jax.block_until_ready(m)
    return {"state": ts, "metrics": m, "first_s": first, "wall_s": time.perf_counter() - t,
            "env_steps": int(np.sum(ts.env_steps)) - steps0}


def choice_error(what: str, value: str, valid) -> str | None:
    """The one-line error of a bench's bad choice (``unknown task 'x'; valid: a, b``), else None."""
    return None if value in valid else f"unknown {what} {value!r}; valid: {', '.join(valid)}"


def best_of(fn, args, reps: int = 3) -> float:
    """Seconds of the fastest of ``reps`` calls of ``fn(*args)`` after a first (compiling) one."""
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def card_name() -> str:
    """The accelerator's name for result files (``cpu`` off the GPU)."""
    dev = jax.devices()[0]
    return dev.device_kind.replace(" ", "_") if dev.platform == "gpu" else "cpu"


def commit() -> str:
    """The commit the benchmark ran on: ``$MJXA2_COMMIT`` when set (a copy of the tree whose
    ``.git`` may not be its own), else ``git rev-parse --short HEAD`` (with ``+dirty`` for a
    changed tree), else ``unknown``."""
    if os.environ.get("MJXA2_COMMIT"):
        return os.environ["MJXA2_COMMIT"]
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, text=True, capture_output=True).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def with_impl(env_cfg_scene, impl: str, worlds: int, jacobian: str | None = None):
    """A task's scene config on physics ``impl`` (jax | warp | auto), sized for ``worlds``, with
    the Jacobian layout ``jacobian`` (``SceneConfig.jacobian``: auto | dense | sparse; None:
    the config's own)."""
    import dataclasses

    from envs_mjx.gripper import scene
    return dataclasses.replace(env_cfg_scene, impl=scene.resolve_impl(impl), worlds=worlds,
                               jacobian=jacobian or env_cfg_scene.jacobian)


def finish(path, overflowed: int) -> int:
    """A bench's last words: where its records are, and exit 1 when ``overflowed`` worlds ran
    out of MuJoCo Warp's contact room (those records measure physics that dropped contacts)."""
    print(f"wrote {path}")
    if overflowed:
        print(f"error: {overflowed} worlds ran out of contact room: those records measure "
              f"physics that dropped contacts", file=sys.stderr)
        return 1
    return 0

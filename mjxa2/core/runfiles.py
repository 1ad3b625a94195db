"""Run directories' files: atomic writes, JSON, ``config.json`` and the run's digest.

A run directory holds ``config.json`` (everything needed to rebuild the run), ``metrics.jsonl``
(:mod:`mjxa2.core.metrics`) and ``checkpoint.npys`` (:mod:`mjxa2.core.checkpoint`).

Every file is written atomically: a temporary file in the same directory, flushed to disk, then
renamed over the old one (``os.replace``), so a run killed at any moment leaves each file as it
was before the write or as it is after it, never half-written.

Every load validates what it reads and raises :class:`RunFileError` (a ``ValueError``) naming
the file and what is wrong with it; the command lines turn it into their one-line exit-2 error
before anything is compiled, and leave the files as they are.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np

CONFIG = "config.json"
#: config keys that may change between a run and its resumption, or that record where it ran
#: (not part of :func:`run_digest`)
VOLATILE = frozenset({"epochs", "checkpoint_every", "quiet", "resume", "out", "env",
                      "agent_config", "versions"})


class RunFileError(ValueError):
    """A run directory's file is missing, damaged or of another run; the message names it."""


def to_jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (np.ndarray, jax.Array)):
        return to_jsonable(np.asarray(x).tolist())
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write) -> None:
    """Call ``write(f)`` on a temporary file beside ``path`` (opened ``wb``), flush it to disk and
    rename it over ``path``: ``path`` is either its old self or complete, whenever the process
    dies. A failed write removes the temporary file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def write_text(path: Path, text: str) -> None:
    """``path.write_text(text)``, atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda f: f.write(text.encode()))


def read_json(path: Path) -> Any:
    """The JSON document in ``path``; RunFileError naming it where it is unreadable."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RunFileError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        what = ("empty" if not text.strip()
                else f"not valid JSON ({e.msg}: line {e.lineno} column {e.colno})")
        raise RunFileError(f"{path}: {what}") from None


def save_config(run_dir: Path, config: dict) -> None:
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text(run_dir / CONFIG, json.dumps(to_jsonable(config), indent=2) + "\n")


def load_config(run_dir: Path) -> dict:
    """``config.json`` of ``run_dir``: a JSON object (RunFileError otherwise)."""
    path = Path(run_dir) / CONFIG
    config = read_json(path)
    if not isinstance(config, dict):
        raise RunFileError(f"{path}: not a run config (a JSON {type(config).__name__}, "
                           "not an object)")
    return config


def run_digest(config: dict) -> str:
    """A digest of what defines a run (its config less :data:`VOLATILE`), kept in its
    checkpoint's header: a checkpoint copied from another run is told apart."""
    core = {k: v for k, v in config.items() if k not in VOLATILE}
    text = json.dumps(to_jsonable(core), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]

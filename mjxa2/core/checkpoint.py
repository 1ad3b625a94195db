"""Checkpoints: the whole vmapped :class:`~mjxa2.a2.loop.TrainState` of a run — parameters,
optimiser, normaliser, replay buffer, success estimates, RNG — in one file, so a resumed run
continues bit for bit.

A checkpoint is one file of consecutive ``.npy`` records: first a header (a ``uint8`` array
holding JSON: a format tag, each leaf's tree path — :func:`jax.tree_util.keystr` — dtype and
shape, and ``meta``: the epoch, the run's digest), then the leaves. It restores by path into a
template of the run's state (``jax.eval_shape`` of its init: nothing compiled), and refuses a
file whose paths, shapes or dtypes differ, naming the first difference. ``np.save`` writes each
array straight to the file (0.2–0.3 s per GB on the 2-core CPU, where ``flax.serialization``'s
msgpack took 5–18 s). One format for A2, UOF / HAC and the GAM policy stage. It is written
atomically and every load raises :class:`~mjxa2.core.runfiles.RunFileError` naming what is
wrong (:mod:`mjxa2.core.runfiles`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mjxa2.core.runfiles import RunFileError, atomic_write, to_jsonable

CHECKPOINT = "checkpoint.npys"
FORMAT = "mjxa2-checkpoint/2"   # the header's tag: tree paths, dtypes, shapes, meta


def _paths(tree) -> tuple[list[str], list[Any], Any]:
    with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    return ([jax.tree_util.keystr(p) for p, _ in with_path], [leaf for _, leaf in with_path],
            treedef)


def _spec(leaf) -> tuple[str, list[int]]:
    """dtype name and shape of a leaf (array, ShapeDtypeStruct or Python scalar)."""
    if isinstance(leaf, (bool, int, float)):
        leaf = np.asarray(leaf)
    return np.dtype(leaf.dtype).name, [int(n) for n in leaf.shape]


def save_checkpoint(run_dir: Path, state: Any, meta: dict | None = None,
                    name: str = CHECKPOINT) -> None:
    """``state`` (any pytree) into ``run_dir/name``, atomically: a header of its leaves' tree
    paths, dtypes and shapes and ``meta`` (JSON), then each leaf as an ``.npy`` record."""
    paths, leaves, _ = _paths(state)
    arrays = [np.asarray(x) for x in jax.device_get(leaves)]
    head = {"format": FORMAT, "meta": to_jsonable(meta or {}),
            "leaves": [[p, *_spec(a)] for p, a in zip(paths, arrays)]}
    raw = np.frombuffer(json.dumps(head).encode(), np.uint8)

    def write(f):
        np.save(f, raw, allow_pickle=False)
        for a in arrays:
            np.save(f, a, allow_pickle=False)

    atomic_write(Path(run_dir) / name, write)


def checkpoint_bytes(run_dir: Path, name: str = CHECKPOINT) -> int:
    """The size of ``run_dir``'s checkpoint file (0 where it has none)."""
    path = Path(run_dir) / name
    return path.stat().st_size if path.exists() else 0


def has_checkpoint(run_dir: Path, name: str = CHECKPOINT) -> bool:
    return (Path(run_dir) / name).is_file()


def _read_header(f, path: Path) -> dict:
    if os.fstat(f.fileno()).st_size == 0:
        raise RunFileError(f"{path}: empty")
    try:
        raw = np.load(f, allow_pickle=False)
        head = json.loads(raw.tobytes()) if raw.dtype == np.uint8 and raw.ndim == 1 else None
    except (EOFError, ValueError, UnicodeDecodeError, OSError):
        head = None
    if not isinstance(head, dict) or head.get("format") != FORMAT or not isinstance(
            head.get("leaves"), list):
        raise RunFileError(f"{path}: not an mjxa2 checkpoint ({FORMAT}: a header of tree paths "
                           "first): damaged, or written by an older version")
    return head


def read_checkpoint_meta(run_dir: Path, name: str = CHECKPOINT) -> dict:
    """The ``meta`` of a checkpoint's header (RunFileError where it has none)."""
    path = Path(run_dir) / name
    with open(path, "rb") as f:
        return _read_header(f, path).get("meta", {})


def _skip_record(f, path: Path, what: str, want: tuple[str, list[int]]):
    """Check the ``.npy`` header of the next record against ``want`` and seek past its data."""
    try:
        version = np.lib.format.read_magic(f)
        read = {(1, 0): np.lib.format.read_array_header_1_0,
                (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read is None:
            raise ValueError(f"npy format {version}")
        shape, _, dtype = read(f)
    except (EOFError, ValueError, OSError) as e:
        raise RunFileError(f"{path}: ends or is damaged at {what} ({e})") from None
    got = (np.dtype(dtype).name, [int(n) for n in shape])
    if got != (want[0], list(want[1])):
        raise RunFileError(f"{path}: {what} is {got[0]}{got[1]} in the file, "
                           f"{want[0]}{list(want[1])} in the header")
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    start = f.tell()
    f.seek(0, os.SEEK_END)
    if f.tell() - start < nbytes:
        raise RunFileError(f"{path}: truncated at {what} ({f.tell() - start} of {nbytes} bytes)")
    f.seek(start + nbytes)


def _match(path: Path, head: dict, template) -> tuple[list[str], list[Any], Any]:
    """Compare the header's leaves with the template's: paths (as a set), then dtypes and
    shapes; RunFileError naming the first difference."""
    paths, leaves, treedef = _paths(template)
    file = {p: (d, list(s)) for p, d, s in head["leaves"]}
    missing = [p for p in paths if p not in file]
    extra = [p for p in file if p not in set(paths)]
    if missing or extra:
        parts = ([f"the run's state has {missing[0]!r}, the file has not"] if missing else []) + (
            [f"the file has {extra[0]!r}, the run's state has not"] if extra else [])
        n = len(missing) + len(extra)
        raise RunFileError(f"{path}: another state's checkpoint: {'; '.join(parts)}"
                           + (f" ({n} paths differ)" if n > 2 else ""))
    for p, leaf in zip(paths, leaves):
        want = _spec(leaf)
        if tuple(file[p]) != (want[0], want[1]):
            raise RunFileError(f"{path}: leaf {p} is {file[p][0]}{file[p][1]} in the file, the "
                               f"run's state has {want[0]}{want[1]}")
    return paths, leaves, treedef


def check_checkpoint(run_dir: Path, template: Any, name: str = CHECKPOINT) -> dict:
    """Validate ``run_dir/name`` against ``template`` without reading its data (each record's
    ``.npy`` header and the file's length): paths, dtypes, shapes, no truncation, nothing
    after the last leaf. Returns the header's ``meta``; RunFileError naming the problem."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise RunFileError(f"{path}: no such file")
    with open(path, "rb") as f:
        head = _read_header(f, path)
        _match(path, head, template)
        for p, d, s in head["leaves"]:
            _skip_record(f, path, f"leaf {p}", (d, list(s)))
        if f.read(1):
            raise RunFileError(f"{path}: bytes after the last leaf")
    return head.get("meta", {})


def load_checkpoint(run_dir: Path, template: Any, name: str = CHECKPOINT) -> Any:
    """The checkpoint of ``run_dir`` in the structure of ``template``, each leaf restored by its
    tree path (RunFileError where paths, shapes or dtypes differ, or the file is damaged):
    numpy leaves, Python scalars where the template has them."""
    path = Path(run_dir) / name
    check_checkpoint(run_dir, template, name)
    with open(path, "rb") as f:
        head = _read_header(f, path)
        paths, leaves, treedef = _match(path, head, template)
        by_path = {}
        for p, _, _ in head["leaves"]:
            by_path[p] = np.load(f, allow_pickle=False)
    restored = [type(leaf)(by_path[p].item()) if isinstance(leaf, (bool, int, float))
                else by_path[p] for p, leaf in zip(paths, leaves)]
    return jax.tree.unflatten(treedef, restored)

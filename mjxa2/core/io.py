"""Run directories: config, metrics (JSONL), checkpoints, learning-curve figures.

A run directory holds ``config.json`` (everything needed to rebuild the run), ``metrics.jsonl``
(one line per epoch; per-member values are lists in member order) and ``checkpoint.npys``
(the whole vmapped :class:`~mjxa2.a2.loop.TrainState` — parameters, optimiser, normaliser, replay
buffer, success estimates, RNG — so a resumed run continues bit for bit).

Every file is written atomically: a temporary file in the same directory, flushed to disk, then
renamed over the old one (``os.replace``), so a run killed at any moment leaves each file as it
was before the write or as it is after it, never half-written.

A checkpoint is one file of consecutive ``.npy`` records: first a header (a ``uint8`` array
holding JSON: a format tag, each leaf's tree path — :func:`jax.tree_util.keystr` — dtype and
shape, and ``meta``: the epoch, the run's digest), then the leaves. It restores by path into a
template of the run's state (``jax.eval_shape`` of its init: nothing compiled), and refuses a
file whose paths, shapes or dtypes differ, naming the first difference. ``np.save`` writes each
array straight to the file (0.2–0.3 s per GB on the 2-core CPU, where ``flax.serialization``'s
msgpack took 5–18 s). One format for A2, UOF / HAC and the GAM policy stage.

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

CONFIG, METRICS, CHECKPOINT = "config.json", "metrics.jsonl", "checkpoint.npys"
FORMAT = "mjxa2-checkpoint/2"   # the header's tag: tree paths, dtypes, shapes, meta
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


def append_metrics(run_dir: Path, row: dict, name: str = METRICS) -> None:
    """Add one line to ``run_dir/name``, atomically (the file is rewritten whole: a process
    killed mid-write leaves the old lines, never a half line)."""
    path = Path(run_dir) / name
    old = path.read_bytes() if path.exists() else b""
    line = (json.dumps(to_jsonable(row)) + "\n").encode()
    atomic_write(path, lambda f: (f.write(old), f.write(line)))


def load_metrics(run_dir: Path, name: str = METRICS) -> list[dict]:
    """The rows of ``run_dir/name`` (none where it does not exist); RunFileError naming the
    line where one is not a JSON object with an integer ``epoch``."""
    path = Path(run_dir) / name
    if not path.exists():
        return []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise RunFileError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    rows = []
    lines = text.split("\n")
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            last = i == len(lines) or (i == len(lines) - 1 and not lines[-1])
            what = ("a half-written last line" if last and not text.endswith("\n")
                    else f"not valid JSON ({e.msg})")
            raise RunFileError(f"{path}: line {i} is {what}") from None
        if not isinstance(row, dict) or type(row.get("epoch")) is not int:
            raise RunFileError(f"{path}: line {i} is not a metrics row (a JSON object with an "
                               "integer \"epoch\")")
        rows.append(row)
    return rows


def check_epochs(run_dir: Path, rows: list[dict], done: int, name: str = METRICS) -> None:
    """RunFileError unless ``rows`` are epochs 1, 2, … and cover the ``done`` epochs of the
    checkpoint (rows past it, of epochs the checkpoint has not seen, are allowed)."""
    path = Path(run_dir) / name
    epochs = [r["epoch"] for r in rows]
    if epochs != list(range(1, len(epochs) + 1)):
        bad = next(i for i, e in enumerate(epochs) if e != i + 1)
        raise RunFileError(f"{path}: line {bad + 1} is epoch {epochs[bad]}, expected {bad + 1}")
    if len(epochs) < done:
        raise RunFileError(f"{path}: {len(epochs)} epoch(s), the checkpoint has {done}")


def truncate_metrics(run_dir: Path, epochs: int, name: str = METRICS) -> None:
    """Keep the first ``epochs`` lines (those the checkpoint has seen), atomically; the file is
    left untouched where it has no more."""
    path = Path(run_dir) / name
    rows = load_metrics(run_dir, name)
    if len(rows) <= epochs and all(r["epoch"] <= epochs for r in rows):
        return
    lines = path.read_text().splitlines()
    keep = [line for line in lines if line.strip() and json.loads(line)["epoch"] <= epochs]
    write_text(path, "".join(line + "\n" for line in keep))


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


def _draw(ax, curves: list[dict], title: str | None) -> None:
    for c in curves:
        s = np.asarray(c["success"], float)
        mean, std = s.mean(axis=1), s.std(axis=1)
        (line,) = ax.plot(c["epochs"], mean, label=c["label"])
        ax.fill_between(c["epochs"], mean - std, mean + std, alpha=0.2, color=line.get_color())
    caps = [c["cap"] for c in curves if c.get("cap") is not None]
    if caps:
        ax.axhline(float(np.mean(caps)), ls="--", color="grey", lw=1, label="step-limit cap")
    ax.set_xlabel("epoch")
    ax.set_ylabel("test success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="best")


def plot_curves(curves: list[dict], path: Path, title: str | None = None,
                panels: list[tuple[str, list[dict]]] | None = None) -> None:
    """Mean ± std over seeds of test success per epoch, one line per curve
    (thesis Fig. 4.9 style). Each curve: ``label``, ``epochs[N]``, ``success[N, seeds]``,
    optional ``cap`` (a dashed line at the step-limit cap). With ``panels`` — a list of
    ``(panel title, curves)`` — one subplot each, three to a row (the nine-panel Fig. 4.9);
    curves ``None``: an empty panel marked "not run"."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = panels or [(title, curves)]
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 if cols == 1 else 4.2 * cols, 3.8 * rows),
                             squeeze=False)
    for ax, (name, cs) in zip(axes.flat, panels):
        if cs is None:                      # a run not made: the panel keeps its place
            ax.text(0.5, 0.5, "not run", ha="center", va="center", color="grey",
                    transform=ax.transAxes)
            ax.set_title(name, fontsize=9)
            ax.set_xticks([]), ax.set_yticks([])
        else:
            _draw(ax, cs, name)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    if title and len(panels) > 1:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)

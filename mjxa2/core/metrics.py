"""A run's ``metrics.jsonl``: one line per epoch, a JSON object (per-member values are lists in
member order), appended atomically (:func:`mjxa2.core.runfiles.atomic_write`).
"""

from __future__ import annotations

import json
from pathlib import Path

from mjxa2.core.runfiles import RunFileError, atomic_write, to_jsonable, write_text

METRICS = "metrics.jsonl"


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

"""Run directories: config, metrics (JSONL), checkpoints, learning-curve figures.

A run directory holds ``config.json`` (everything needed to rebuild the run), ``metrics.jsonl``
(one line per epoch; per-member values are lists in member order) and ``checkpoint.npys``
(the whole vmapped :class:`~mjxa2.loop.TrainState`: its leaves in tree order as consecutive
``.npy`` records of one file, written atomically — parameters, optimiser, normaliser, replay
buffer, success estimates, RNG — so a resumed run continues bit for bit). Runs of earlier
versions hold a ``flax.serialization`` ``checkpoint.msgpack``, still read; msgpack was dropped
for writing because it copies every byte several times (5–18 s per GB on the 2-core CPU; a
55-member GPU program's 13 GB took more than 70 s), where ``np.save`` writes each array
straight to the file (0.2–0.3 s per GB on the same CPU, in the same script).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

CONFIG, METRICS, CHECKPOINT = "config.json", "metrics.jsonl", "checkpoint.npys"
LEGACY_CHECKPOINT = "checkpoint.msgpack"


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


def save_config(run_dir: Path, config: dict) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / CONFIG).write_text(json.dumps(to_jsonable(config), indent=2) + "\n")


def load_config(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / CONFIG).read_text())


def append_metrics(run_dir: Path, row: dict) -> None:
    with open(run_dir / METRICS, "a") as f:
        f.write(json.dumps(to_jsonable(row)) + "\n")


def load_metrics(run_dir: Path) -> list[dict]:
    path = Path(run_dir) / METRICS
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def truncate_metrics(run_dir: Path, epochs: int) -> None:
    """Keep the first ``epochs`` lines (those the checkpoint has seen)."""
    rows = [r for r in load_metrics(run_dir) if r["epoch"] <= epochs]
    (run_dir / METRICS).write_text("".join(json.dumps(r) + "\n" for r in rows))


def save_checkpoint(run_dir: Path, state: Any) -> None:
    tmp = Path(run_dir) / (CHECKPOINT + ".tmp")
    with open(tmp, "wb") as f:
        for leaf in jax.tree.leaves(state):
            np.save(f, np.asarray(jax.device_get(leaf)), allow_pickle=False)
    os.replace(tmp, Path(run_dir) / CHECKPOINT)
    (Path(run_dir) / LEGACY_CHECKPOINT).unlink(missing_ok=True)   # superseded by the new one


def checkpoint_bytes(run_dir: Path) -> int:
    """The size of ``run_dir``'s checkpoint file (0 where it has none)."""
    path = Path(run_dir) / CHECKPOINT
    return path.stat().st_size if path.exists() else 0


def has_checkpoint(run_dir: Path) -> bool:
    return any((Path(run_dir) / name).exists() for name in (CHECKPOINT, LEGACY_CHECKPOINT))


def load_checkpoint(run_dir: Path, template: Any) -> Any:
    """The checkpoint of ``run_dir`` in the structure, shapes and dtypes of ``template``
    (ValueError where they differ): numpy leaves, Python scalars where the template has them."""
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        return serialization.from_bytes(template, (Path(run_dir) / LEGACY_CHECKPOINT).read_bytes())
    leaves, treedef = jax.tree.flatten(template)
    restored = []
    with open(path, "rb") as f:
        for i, leaf in enumerate(leaves):
            want = np.asarray(leaf) if isinstance(leaf, (bool, int, float)) else leaf
            try:
                x = np.load(f, allow_pickle=False)
            except (EOFError, ValueError):
                raise ValueError(f"{path}: {i} arrays, the run's state has {len(leaves)}") from None
            if (x.shape, x.dtype) != (want.shape, want.dtype):
                raise ValueError(f"{path}: array {i} is {x.dtype}{list(x.shape)}, the run's state "
                                 f"has {want.dtype}{list(want.shape)}")
            restored.append(type(leaf)(x.item()) if want is not leaf else x)
        if f.read(1):
            raise ValueError(f"{path}: more arrays than the run's state has ({len(leaves)})")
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

"""Learning-curve figures: mean ± std over seeds of test success per epoch (thesis Fig. 4.9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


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

"""Evaluate runs: ``python eval.py RUN [RUN ...] [--figure curves.png]``.

Prints, for each run and grid point, the final test success (mean ± std over seeds), the
success early in training, and — where the task has a shortest-path oracle — the step-limit
cap measured on the very same test episodes; draws the learning curves of all runs into one
figure (mean ± std over seeds, thesis Fig. 4.9 style).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def curves_of(run_dir: Path) -> list[dict]:
    """One curve per grid point of a run: label, epochs, success[epochs, seeds], cap."""
    from mjxa2 import io

    cfg, rows = io.load_config(run_dir), io.load_metrics(run_dir)
    if not rows:
        return []
    members = cfg["members"]
    grid_names = list(cfg.get("grid", {}))
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(members):
        groups.setdefault(tuple(m[n] for n in grid_names), []).append(i)
    epochs = np.array([r["epoch"] for r in rows])
    success = np.array([r["success"] for r in rows], float)  # (epochs, members)
    cap = np.array([r["cap"] for r in rows], float) if "cap" in rows[0] else None
    out = []
    fmt = lambda v: f"{v:g}" if isinstance(v, (int, float)) else str(v)
    for point, idx in groups.items():
        values = dict(zip(grid_names, point))
        label = f"{run_dir.name}"
        if grid_names:
            label += " " + ", ".join(f"{n}={fmt(v)}" for n, v in values.items())
        out.append({"label": label, "run": str(run_dir), "task": cfg["task"],
                    "agent": cfg["agent"], "variant": values.get("variant", cfg["variant"]),
                    "epochs": epochs,
                    "success": success[:, idx],
                    "cap": None if cap is None else float(cap[:, idx].mean())})
    return out


def table(curves: list[dict], early: int) -> str:
    head = (f"{'run':40s} {'task':18s} {'agent':5s} {'variant':7s} {'seeds':>5s} {'epochs':>6s} "
            f"{'final success':>15s} {f'mean@1-{early}':>10s} {'cap':>5s}")
    lines = [head, "-" * len(head)]
    for c in curves:
        s = c["success"]
        final = s[-1]
        e = s[:early].mean()
        cap = "  -  " if c["cap"] is None else f"{c['cap']:.2f}"
        lines.append(f"{c['label'][:40]:40s} {c['task']:18s} {c['agent']:5s} {c['variant']:7s} "
                     f"{s.shape[1]:5d} {int(c['epochs'][-1]):6d} "
                     f"{final.mean():7.3f} ± {final.std():5.3f} {e:10.3f} {cap:>5s}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = _Parser(prog="eval.py", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run directories written by train.py")
    p.add_argument("--figure", default="curves.png", help="learning-curve figure to write")
    p.add_argument("--title", default=None, help="figure title")
    p.add_argument("--early", type=int, default=5, help="report mean success over epochs 1..N")
    args = p.parse_args(argv)

    from mjxa2 import io

    for r in args.runs:
        if not (Path(r) / io.CONFIG).exists():
            p.error(f"{r} is not a run directory (no {io.CONFIG})")
    curves = [c for r in args.runs for c in curves_of(Path(r))]
    if not curves:
        p.error("the runs have no finished epoch yet")
    print(table(curves, args.early))
    io.plot_curves(curves, Path(args.figure), args.title)
    print(f"figure: {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

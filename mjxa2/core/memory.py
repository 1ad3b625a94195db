"""Memory accounting from real pytrees (the analogue of thesis Table 5.3): bytes of network
parameters and of replay buffers, per level and per policy."""

from __future__ import annotations

import jax
import numpy as np


def tree_bytes(tree) -> int:
    """Total bytes of the array leaves of ``tree`` (arrays or ``ShapeDtypeStruct``s)."""
    return int(sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize
                   for x in jax.tree.leaves(tree) if hasattr(x, "shape")))


def table(entries: dict[str, dict[str, object]]) -> str:
    """A text table ``component × {params, replay}`` in MiB ("networks": parameters with their
    target copies, optimiser and normaliser state), one row per entry
    (e.g. ``{"high (universal)": {"params": p, "replay": buf}, ...}``), with a total."""
    mib = lambda b: f"{b / 2**20:14.2f}"
    rows, tot = [], {"params": 0, "replay": 0}
    for name, parts in entries.items():
        b = {k: tree_bytes(parts.get(k)) for k in tot}
        tot = {k: tot[k] + b[k] for k in tot}
        rows.append(f"{name:<30}{mib(b['params'])}{mib(b['replay'])}")
    head = f"{'component':<30}{'networks MiB':>14}{'replay MiB':>14}"
    return "\n".join([head, *rows, f"{'total':<30}{mib(tot['params'])}{mib(tot['replay'])}"])

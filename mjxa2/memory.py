"""Memory accounting from real pytrees (the analogue of thesis Table 5.3): bytes of network
parameters and of replay buffers, per level and per policy."""

from __future__ import annotations

import jax


def tree_bytes(tree) -> int:
    """Total bytes of the array leaves of ``tree``."""
    return int(sum(getattr(x, "nbytes", 0) for x in jax.tree.leaves(tree)))


def table(entries: dict[str, dict[str, object]]) -> str:
    """A text table ``component × {params, replay}`` in MiB, one row per entry
    (e.g. ``{"high (universal)": {"params": p, "replay": buf}, ...}``), with a total."""
    mib = lambda b: f"{b / 2**20:10.2f}"
    rows, tot = [], {"params": 0, "replay": 0}
    for name, parts in entries.items():
        b = {k: tree_bytes(parts.get(k)) for k in tot}
        tot = {k: tot[k] + b[k] for k in tot}
        rows.append(f"{name:<28}{mib(b['params'])}{mib(b['replay'])}")
    head = f"{'component':<28}{'params MiB':>10}{'replay MiB':>10}"
    return "\n".join([head, *rows, f"{'total':<28}{mib(tot['params'])}{mib(tot['replay'])}"])

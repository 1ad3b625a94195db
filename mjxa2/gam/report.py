"""Thesis Fig. 6.6 and 6.7 from ``train.py gam`` run directories (``eval.py --gam RUN ...``).

* Fig. 6.6 — per task variation (hooks) and action set (SLM / HM / CM): separation success
  rate, drop rate and mean movement of the non-grasped hooks over the recorded grasps, the
  greedy policy run once from each (``metrics.json`` → ``policy.recorded``, mean ± std over the
  DQN seeds; a run from before that record falls back on the GAP labels' rates, first seed).
* Fig. 6.7 — CM with MAGF strategies I, II, III on the held-out grasps (``metrics.json`` →
  ``filter``): the same three rates on the kept grasps and the share discarded.
* Training curves — the DQN's separation rate in its own (ε-greedy) training episodes over env
  steps (``policy_metrics.jsonl``), per variation and action set, SLM's greedy rate beside it.

Below the Fig. 6.6 table, a WARNING line names the runs whose physics ran out of contact room
in any stage (``physics_overflows`` in ``metrics.json``: MuJoCo Warp dropped contacts, those
episodes were left out) and the runs, if they differ, that ran on another physics
(``config.json`` ``physics.impl``; none recorded: MJX-JAX).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ORDER = {"slm": 0, "hm": 1, "cm": 2}
HOOKS_ORDER = {"2C": 0, "3C": 1, "4C": 2, "3C+": 3, "3S": 4}
STRATEGIES = ("all", "I", "II", "III")


def load(run: Path) -> dict:
    """``{hooks, actions, name, recorded | None, filter | None}`` of one GAM run directory."""
    config = json.loads((run / "config.json").read_text())
    path = run / "metrics.json"
    metrics = json.loads(path.read_text()) if path.exists() else {}
    policy = metrics.get("policy", {})
    actions = policy.get("actions") or config.get("policy", {}).get("actions", "cm")
    rec = policy.get("recorded")
    if rec is None and "gap" in metrics:                     # older runs: the first seed's labels
        lr = metrics["gap"]["label_rate"]
        rec = {k: [lr[k]] for k in ("separated", "dropped", "movement")}
        rec["grasps"] = metrics["gap"]["grasps"]
    curve = run / "policy_metrics.jsonl"
    epochs = ([json.loads(line) for line in curve.read_text().splitlines() if line.strip()]
              if curve.exists() else [])
    overflows = {stage: int(np.sum(section.get("physics_overflows", 0) or 0))
                 for stage, section in (("policy", policy), ("evaluation", rec or {}),
                                        ("gap", metrics.get("gap", {})),
                                        ("filter", metrics.get("filter") or {}))}
    return {"hooks": config["hooks"], "actions": actions, "name": run.name, "recorded": rec,
            "filter": metrics.get("filter"), "epochs": epochs,
            "impl": (config.get("physics") or {}).get("impl", "jax"), "overflows": overflows}


def physics_notes(runs: list[dict]) -> list[str]:
    """WARNING lines: runs whose physics overflowed (episodes per stage: the policy stage's
    training, its evaluation, the gap stage's labels — the evaluation's first seed, where it
    took them — and the filter), runs on different physics."""
    lines = []
    over = [f"{r['name']} (" + ", ".join(f"{k} {n}" for k, n in r["overflows"].items() if n)
            + ")" for r in runs if any(r.get("overflows", {}).values())]
    if over:
        lines.append("WARNING: the physics ran out of contact room (episodes left out) in "
                     + ", ".join(over))
    impls = sorted({r.get("impl", "jax") for r in runs})
    if len(impls) > 1:
        lines.append("WARNING: these runs ran on different physics: " + "; ".join(
            f"{i}: " + ", ".join(r["name"] for r in runs if r.get("impl", "jax") == i)
            for i in impls))
    return lines


def _ms(values) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.3f} ± {v.std():.3f}" if len(v) > 1 else f"{v.mean():.3f}"


def fig_6_6_table(runs: list[dict]) -> str:
    rows = sorted((r for r in runs if r["recorded"]),
                  key=lambda r: (HOOKS_ORDER.get(r["hooks"], 9), ORDER.get(r["actions"], 9)))
    head = f"{'run':28s} {'hooks':5s} {'actions':7s} {'grasps':>7s} {'seeds':>5s} " \
           f"{'success':>15s} {'dropped':>15s} {'movement (m)':>15s}"
    lines = ["Fig. 6.6 — greedy policy on the recorded grasps", head, "-" * len(head)]
    for r in rows:
        rec = r["recorded"]
        lines.append(f"{r['name'][:28]:28s} {r['hooks']:5s} {r['actions'].upper():7s} "
                     f"{rec['grasps']:7d} {len(rec['separated']):5d} {_ms(rec['separated']):>15s} "
                     f"{_ms(rec['dropped']):>15s} {_ms(rec['movement']):>15s}")
    return "\n".join(lines + physics_notes(runs))


def fig_6_7_table(runs: list[dict]) -> str:
    head = f"{'run':28s} {'hooks':5s} {'filter':6s} {'kept':>6s} {'discarded':>9s} " \
           f"{'success':>8s} {'dropped':>8s} {'movement':>9s}"
    lines = ["Fig. 6.7 — MAGF on the held-out grasps", head, "-" * len(head)]
    f = lambda x, w, p: f"{x:{w}.{p}f}" if x is not None else f"{'—':>{w}s}"
    for r in sorted((r for r in runs if r["filter"]), key=lambda r: HOOKS_ORDER.get(r["hooks"], 9)):
        flt = r["filter"]
        for s in STRATEGIES:
            e = flt[s]
            kept = e.get("kept", flt["grasps"])
            lines.append(f"{r['name'][:28]:28s} {r['hooks']:5s} {s:6s} {kept:6d} "
                         f"{f(e.get('discarded', 0.0), 9, 3)} {f(e['separated'], 8, 3)} "
                         f"{f(e['dropped'], 8, 3)} {f(e['movement'], 9, 4)}")
        lines.append(f"{'':28s} thresholds: separation ≥ {flt['y1_min']}, movement ≤ "
                     f"{flt['y3_max']} m")
    return "\n".join(lines)


def _bars(ax, hooks, groups, title):
    """Grouped bars: one group per hooks, one bar per ``groups`` entry ``(label, colour, fn)``,
    ``fn(hooks) → values`` (mean and std drawn; None or empty: no bar)."""
    x = np.arange(len(hooks))
    w = 0.8 / max(1, len(groups))
    for j, (label, colour, fn) in enumerate(groups):
        for i, h in enumerate(hooks):
            v = fn(h)
            if v is None:
                continue
            v = np.atleast_1d(np.asarray(v, float))
            ax.bar(x[i] + (j - (len(groups) - 1) / 2) * w, v.mean(), w,
                   yerr=v.std() if len(v) > 1 else None, color=colour, label=label)
            label = None                                    # one legend entry per group
    ax.set_xticks(x, hooks)
    ax.set_title(title, fontsize=9)


def plot(runs: list[dict], path: Path, title: str | None = None) -> None:
    """Row 1, Fig. 6.6: success, drop rate and movement per hooks × action set. Row 2 (where
    filter results exist), Fig. 6.7: CM on all held-out grasps and with MAGF I / II / III —
    success, drop rate, movement and the share discarded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = [r for r in runs if r["recorded"]]
    flt = [r for r in runs if r["filter"]]
    hooks = sorted({r["hooks"] for r in rec + flt}, key=lambda h: HOOKS_ORDER.get(h, 9))
    acts = sorted({r["actions"] for r in rec}, key=lambda a: ORDER.get(a, 9))
    rows = 2 if flt else 1
    fig, axes = plt.subplots(rows, 4, figsize=(13, 3.1 * rows), squeeze=False)

    def recorded(a, key):
        return lambda h: next((r["recorded"][key] for r in rec
                               if r["hooks"] == h and r["actions"] == a), None)

    groups = lambda key: [(a.upper(), f"C{ORDER.get(a, 0)}", recorded(a, key)) for a in acts]
    for ax, key, label in zip(axes[0], ("separated", "dropped", "movement"),
                              ("success rate", "drop rate", "movement of the others (m)")):
        _bars(ax, hooks, groups(key), label)
    axes[0][3].axis("off")
    axes[0][3].legend(*axes[0][0].get_legend_handles_labels(), loc="center left", fontsize=9,
                      title="Fig. 6.6: greedy policies\non the recorded grasps",
                      title_fontsize=9)
    if flt:
        def filtered(s, key):
            return lambda h: next((r["filter"][s].get(key, 0.0) for r in flt
                                   if r["hooks"] == h), None)
        for ax, key, label in zip(axes[1], ("separated", "dropped", "movement", "discarded"),
                                  ("CM + MAGF: success", "drop rate", "movement (m)",
                                   "share discarded")):
            _bars(ax, hooks, [("CM" if s == "all" else f"CM+{s}", f"C{j + 3}", filtered(s, key))
                              for j, s in enumerate(STRATEGIES)], label)
        axes[1][0].set_ylim(top=axes[1][0].get_ylim()[1] * 1.35)
        axes[1][0].legend(fontsize=8, ncol=2, loc="upper center")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_training(runs: list[dict], path: Path, title: str | None = None) -> bool:
    """One panel per variation: each trained action set's training-episode separation rate
    over env steps (mean over the DQN seeds, min–max shaded), SLM's greedy rate on the
    recorded grasps as a dashed line. False (nothing drawn) where no run has curves."""
    trained = [r for r in runs if r["epochs"]]
    if not trained:
        return False
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hooks = sorted({r["hooks"] for r in trained}, key=lambda h: HOOKS_ORDER.get(h, 9))
    fig, axes = plt.subplots(1, len(hooks), figsize=(4 * len(hooks), 3.2), squeeze=False)
    for ax, h in zip(axes[0], hooks):
        for r in sorted((r for r in trained if r["hooks"] == h),
                        key=lambda r: ORDER.get(r["actions"], 9)):
            steps = np.array([np.mean(e["env_steps"]) for e in r["epochs"]])
            sep = np.array([np.atleast_1d(e["separated"]) for e in r["epochs"]], float)
            colour = f"C{ORDER.get(r['actions'], 0)}"
            ax.plot(steps, sep.mean(1), color=colour, label=r["actions"].upper())
            ax.fill_between(steps, sep.min(1), sep.max(1), color=colour, alpha=0.25)
        for r in runs:
            if r["hooks"] == h and r["actions"] == "slm" and r["recorded"]:
                ax.axhline(np.mean(r["recorded"]["separated"]), color="C0", ls="--",
                           label="SLM (greedy)")
        ax.set_title(f"{h}: training episodes", fontsize=9)
        ax.set_xlabel("env steps per seed")
        ax.set_ylabel("separation rate")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True

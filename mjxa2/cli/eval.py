"""Evaluate runs: ``python eval.py RUN [RUN ...] [--figure curves.png]`` (``mjxa2-eval``).

Prints, for each run and grid point, the final test success (mean ± std over seeds), the
success early in training, and — where the task has a shortest-path oracle — the step-limit
cap measured on the very same test episodes; draws the learning curves of all runs into one
figure (mean ± std over seeds, thesis Fig. 4.9 style); ``--panels`` gives each run its own
panel, three to a row, and ``missing:TITLE`` holds an empty panel's place (the nine-panel Fig. 4.9
with the runs made so far).

``python eval.py RUN --video`` (MJX tasks only) renders a few greedy test episodes of the run's
trained policy (the first seed/member of its checkpoint) headless with MuJoCo and writes
``RUN/video.gif``, the desired block positions drawn as translucent boxes.

``python eval.py UOF_RUN [...] --test-on rbs1`` tests every member of a UOF (or HAC) run's checkpoint on
another stacking task of the same shapes without further training (thesis 5.5.4).

``python eval.py GAM_RUN [...] --gam`` prints and draws thesis Fig. 6.6 / 6.7 from
``train.py gam`` runs (:mod:`mjxa2.gam.report`), and the DQNs' training curves beside them
(``FIGURE_training.png``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mjxa2.cli import common as cli

MISSING = "missing:"   # a run argument "missing:TITLE": an empty panel holding its place (--panels)


def curves_of(run_dir: Path, metric: str = "success", epochs: int | None = None) -> list[dict]:
    """One curve per grid point of a run: label, epochs, success[epochs, seeds], cap.
    ``metric`` picks the per-member metric drawn as "success" (e.g. ``low_success`` of a UOF
    run: the option on the demonstrated chains); ``epochs``: its first epochs only."""
    from mjxa2.core import metrics, runfiles

    cfg, rows = runfiles.load_config(run_dir), metrics.load_metrics(run_dir)
    rows = [r for r in rows if epochs is None or r["epoch"] <= epochs]
    if not rows:
        return []
    if metric not in rows[0]:
        fail(f"{run_dir} has no metric {metric!r}; valid: "
             + ", ".join(k for k, v in rows[0].items() if isinstance(v, list)))
    members = cfg["members"]
    grid_names = list(cfg.get("grid", {}))
    names = list(dict.fromkeys(grid_names + [n for b in cfg.get("also", []) for n in b]))
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(members):
        groups.setdefault(tuple(m[n] for n in names), []).append(i)
    epochs = np.array([r["epoch"] for r in rows])
    success = np.array([r[metric] for r in rows], float)  # (epochs, members)
    cap = np.array([r["cap"] for r in rows], float) if "cap" in rows[0] else None
    sub_key = next((k for k in ("subgoal_success", "subtask_success") if k in rows[0]), None)
    sub = (np.array([r[sub_key] for r in rows], float)   # (epochs, members, I); UOF: subtasks
           if sub_key else None)
    out = []
    fmt = lambda v: f"{v:g}" if isinstance(v, (int, float)) else str(v)
    for point, idx in groups.items():
        values = dict(zip(names, point))
        label = " ".join([run_dir.name] + [", ".join(f"{n}={fmt(v)}" for n, v in values.items())]
                         * bool(names))
        out.append({"label": label, "run": str(run_dir), "task": cfg["task"], "metric": metric,
                    "agent": cfg.get("agent", cfg.get("experiment", "")),
                    "variant": values.get("variant", cfg.get("variant", cfg.get("mode", ""))),
                    "epochs": epochs, "hp": {k: members[idx[0]].get(k) for k in ("eta", "tau_s")},
                    "values": {k: v for k, v in members[idx[0]].items() if k != "seed"},
                    "success": success[:, idx],
                    "subgoal_success": None if sub is None else sub[:, idx],
                    "cap": None if cap is None else float(cap[:, idx].mean())})
    return out


def by_point(curves: list[dict]) -> list[dict]:
    """The curves of one run, each named by its grid point alone (its variant if none)."""
    return [dict(c, label=c["label"][len(Path(c["run"]).name):].strip() or c["variant"])
            for c in curves]


def select(curves: list[dict], specs: list[str]) -> list[dict]:
    """The curves whose members have the given values (``--select NAME=V1,V2``, repeatable;
    NAME any member setting: variant, eta, tau_s, lr; UOF: demo, ae, sample, trivial)."""
    names = sorted({n for c in curves for n in c["values"]})
    wanted = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        if not sep or name not in names or not values.strip():
            fail(f"bad --select {spec!r}: use NAME=V1,V2,... with NAME in {', '.join(names)}")
        wanted[name] = [v.strip() for v in values.split(",") if v.strip()]

    def matches(value, choices):
        for choice in choices:
            try:
                if float(value) == float(choice):
                    return True
            except (TypeError, ValueError):
                if str(value) == choice:
                    return True
        return False

    return [c for c in curves if all(matches(c["values"].get(n), vs) for n, vs in wanted.items())]


#: final test success of the authors' own final checkpoints (original-code-notes.md), A2 with
#: η 0.75 and τ_S 0.3: (task, agent) → one score per variant of AUTHORS_VARIANTS
AUTHORS_VARIANTS = ("vanilla", "ad", "adae")
AUTHORS_FINAL = {
    ("block_stack", "sac"): (0.00, 0.42, 0.44), ("block_stack", "ddpg"): (0.00, 0.57, 0.66),
    ("chest_push", "sac"): (0.55, 0.82, 0.80), ("chest_push", "ddpg"): (0.14, 0.26, 0.12),
    ("chest_pick_and_place", "sac"): (0.00, 0.89, 0.83),
    ("chest_pick_and_place", "ddpg"): (0.00, 0.94, 0.96),
    ("grid_door_key_15", "dqn"): (0.99, 0.99, 0.99), ("grid_door_key_25", "dqn"): (0.78, 0.82, 0.77),
    ("grid_door_key_35", "dqn"): (0.65, 0.67, 0.74),
}


def authors_final(curve: dict) -> float | None:
    """The authors' checkpoint score for a curve, if it has their settings and is the final-goal
    test success (else None)."""
    scores = AUTHORS_FINAL.get((curve["task"], curve["agent"]))
    if curve.get("metric", "success") != "success":
        return None
    hp = curve.get("hp") or {}
    if scores is None or curve["variant"] not in AUTHORS_VARIANTS:
        return None
    if curve["variant"] != "vanilla" and (hp.get("eta"), hp.get("tau_s")) != (0.75, 0.3):
        return None
    return scores[AUTHORS_VARIANTS.index(curve["variant"])]


def table(curves: list[dict], early: int) -> str:
    w = max([40] + [len(c["label"]) for c in curves])   # the grid point is part of the label
    head = (f"{'run':{w}s} {'task':18s} {'agent':5s} {'variant':7s} {'seeds':>5s} {'epochs':>6s} "
            f"{'final success':>15s} {f'mean@1-{early}':>10s} {'cap':>5s} {'authors':>7s}")
    lines = [head, "-" * len(head)]
    for c in curves:
        s = c["success"]
        final = s[-1]
        e = s[:early].mean()
        cap = "  -  " if c["cap"] is None else f"{c['cap']:.2f}"
        ref = authors_final(c)
        lines.append(f"{c['label']:{w}s} {c['task']:18s} {c['agent']:5s} {c['variant']:7s} "
                     f"{s.shape[1]:5d} {int(c['epochs'][-1]):6d} "
                     f"{final.mean():7.3f} ± {final.std():5.3f} {e:10.3f} {cap:>5s} "
                     + ("      -" if ref is None else f"{ref:7.2f}"))
    return "\n".join(lines)


def fail(message: str):
    cli.fail("eval.py", message)


def check_run(run: Path, gam: bool = False) -> None:
    """Read every text file of ``run`` that the command uses, before anything is compiled:
    ``config.json`` and ``metrics.jsonl`` (a GAM run: ``metrics.json`` and
    ``policy_metrics.jsonl``); exit 2 with one line naming the damaged file."""
    from mjxa2.core import metrics, runfiles

    try:
        runfiles.load_config(run)
        if gam:
            if (run / "metrics.json").exists() and not isinstance(
                    runfiles.read_json(run / "metrics.json"), dict):
                raise runfiles.RunFileError(f"{run / 'metrics.json'}: not a JSON object")
            metrics.load_metrics(run, "policy_metrics.jsonl")
        else:
            metrics.load_metrics(run)
    except runfiles.RunFileError as e:
        fail(str(e))


def check_checkpoint(run: Path, template) -> None:
    """Exit 2 with one line where ``run``'s checkpoint does not fit ``template`` or is damaged
    (:func:`mjxa2.core.checkpoint.check_checkpoint`: its headers only, nothing compiled)."""
    from mjxa2.core import checkpoint, runfiles

    try:
        checkpoint.check_checkpoint(run, template)
    except runfiles.RunFileError as e:
        fail(str(e))


def run_env(cfg: dict):
    """The task env a run was trained with (its saved config)."""
    return cli.make_env(cfg)


def load_uof_run(run: Path):
    """A UOF run's checkpoint for a probe: ``(cfg, env, state, task, low, high, loop_cfg)``,
    the persistent compilation cache on."""
    from mjxa2.core import checkpoint, runfiles
    from mjxa2.uof import runs

    cli.use_compilation_cache()
    cfg = runfiles.load_config(run)
    env = run_env(cfg)
    state = checkpoint.load_checkpoint(run, runs.checkpoint_template(cfg, env))
    task, low, high, ucfg, _ = runs.from_config(cfg, env)
    return cfg, env, state, task, low, high, ucfg


def _same_shapes(a, b) -> bool:
    """Can a UOF policy trained on stacking task ``a`` act on ``b``: the same observation,
    goal and action sizes, the same subtasks and the same outcomes (the chains of the tests)."""
    key = lambda e: (e.obs_size, e.goal_size, e.action_size, tuple(e.subtask_names),
                     tuple(e.config.outcomes))
    return key(a) == key(b)


def test_on(args) -> int:
    """``--test-on TASK``: the greedy tests of every member of each UOF (or HAC) run's
    checkpoint on another stacking task of the same shapes, without further training — thesis
    5.5.4's zero-shot test of the task 1 / 2 agents on RBS 1 / 2 (random block sizes). Prints
    success per member and writes ``RUN/test_on_<task>.json``."""
    from mjxa2.core import checkpoint, metrics, runfiles
    from mjxa2.uof import runs

    import envs_mjx
    target = runs.task_name(args.test_on)
    if target is None:
        fail(f"unknown --test-on task {args.test_on!r}; valid: {runs.VALID_TASKS}")
    if args.test_episodes is not None and args.test_episodes < 1:
        fail(f"--test-episodes must be >= 1, got {args.test_episodes}")
    test_env, jobs = envs_mjx.make(target), []
    for r in args.runs:
        run = Path(r)
        cfg = runfiles.load_config(run)
        if cfg.get("experiment") not in ("uof", "hac"):
            fail(f"--test-on needs a UOF or HAC run (train.py uof / hac); {run} is a run of "
                 f"{cfg.get('experiment', cfg.get('agent', '?'))} on {cfg.get('task')}")
        if not checkpoint.has_checkpoint(run):
            fail(f"--test-on: {run} has no checkpoint ({checkpoint.CHECKPOINT}) to load the policies from")
        env = run_env(cfg)
        check_checkpoint(run, runs.checkpoint_template(cfg, env))
        if not _same_shapes(env, test_env):
            valid = [runs.task_arg(t) for t in runs.TASKS if _same_shapes(env, envs_mjx.make(t))]
            fail(f"--test-on {args.test_on}: its shapes, subtasks or outcomes differ from {cfg['task']}'s "
                 f"(the task of {run}); valid: {', '.join(valid)}")
        jobs.append((run, cfg, env))

    cli.use_compilation_cache()
    import jax

    from mjxa2.uof import hac, framework as uof
    for run, cfg, env in jobs:
        state = checkpoint.load_checkpoint(run, runs.checkpoint_template(cfg, env))
        n = args.test_episodes or cfg["run"]["test_episodes"]
        task, low, high, ucfg, _ = runs.from_config(
            dict(cfg, run=dict(cfg["run"], test_episodes=n)), test_env)
        loop = hac if cfg["experiment"] == "hac" else uof
        evaluate = jax.jit(jax.vmap(loop.make_evaluate(task, low, high, ucfg)))
        members = cfg["members"]
        keys = jax.random.split(jax.random.PRNGKey(args.test_seed), len(members))
        m = jax.tree.map(lambda x: np.asarray(x).tolist(),
                         jax.device_get(evaluate(state.low, state.high, keys)))
        rows = metrics.load_metrics(run)
        epoch = int(np.asarray(state.epoch)[0])
        own = next((r["success"] for r in rows if r["epoch"] == epoch), None)
        print(f"{run}: trained on {cfg['task']} for {epoch} epoch(s), tested on {target} "
              f"without further training ({n} + {n} greedy test episodes per member, seed "
              f"{args.test_seed})")
        every = "success_all_goals" in m        # the authors' test: each subtask's goal in turn
        print(f"{'member':<32}{'success':>9}{'own task':>10}{'demo chain':>12}"
              + (f"{'every goal':>12}" if every else "")
              + ("  subtasks" if "subtask_success" in m else ""))
        for i, mem in enumerate(members):
            name = " ".join(f"{k}={v}" for k, v in mem.items())
            print(f"{name:<32}{m['success'][i]:9.3f}"
                  + (f"{own[i]:10.3f}" if own else f"{'':>10}")
                  + f"{m['low_success'][i]:12.3f}"
                  + (f"{m['success_all_goals'][i]:12.3f}" if every else "")
                  + ("  " + " ".join(f"{x:.2f}" for x in m["subtask_success"][i])
                     if "subtask_success" in m else ""))
        sr = np.array(m["success"])
        print(f"{'mean ± std':<32}{sr.mean():9.3f} ± {sr.std():.3f}")
        out = run / f"test_on_{target}.json"
        runfiles.write_text(out, json.dumps({"trained_on": cfg["task"], "test_on": target,
                                       "epoch": epoch, "test_episodes": n,
                                       "test_seed": args.test_seed, "members": members,
                                       "own_task_success": own, **m}, indent=1) + "\n")
        print(f"wrote {out}")
    return 0


def video(args) -> int:
    """``--video``: greedy test episodes of the run's first member, rendered into a GIF."""
    from mjxa2.core import render  # first: sets MUJOCO_GL / EGL_PLATFORM before mujoco is imported

    from mjxa2.core import checkpoint, runfiles

    if len(args.runs) != 1:
        fail(f"--video takes one run, got {len(args.runs)}")
    if args.video_episodes < 1:
        fail(f"--video-episodes must be >= 1, got {args.video_episodes}")
    if args.fps is not None and args.fps <= 0:
        fail(f"--fps must be > 0, got {args.fps:g}")
    run = Path(args.runs[0])
    cfg = runfiles.load_config(run)

    import envs_mjx
    mjx_tasks = [n for n in envs_mjx.names("goal") if hasattr(envs_mjx.make(n), "mj_model")]
    if cfg.get("task") not in mjx_tasks:
        fail(f"--video needs a run of an MJX task ({', '.join(mjx_tasks) or 'none registered'}); "
             f"{run} is a {cfg.get('task')} run")
    if not checkpoint.has_checkpoint(run):
        fail(f"--video: {run} has no checkpoint ({checkpoint.CHECKPOINT}) to load the policy from")
    env = run_env(cfg)
    m = env.mj_model
    cameras = [m.camera(i).name for i in range(m.ncam)]
    if args.camera not in cameras:
        fail(f"unknown --camera {args.camera!r}; valid: {', '.join(cameras)}")

    cli.use_compilation_cache()
    import jax
    import numpy as np

    try:
        agent, state = cli.load_a2_checkpoint(run, cfg, env)
    except runfiles.RunFileError as e:
        fail(str(e))
    agent_state = jax.tree.map(lambda x: x[0], state.agent)
    member = cfg["members"][0]
    epoch = int(np.asarray(state.epoch)[0])
    print(f"video: {run} ({cfg['task']} / {cfg['agent']}), member 0 {member}, epoch {epoch}, "
          f"{args.video_episodes} greedy test episode(s)")

    eps = render.rollout_states(env, agent, agent_state, jax.random.PRNGKey(args.video_seed),
                                args.video_episodes)
    frames = []
    for e in range(args.video_episodes):
        f = render.render_frames(m, eps.qpos[:, e], eps.mocap_pos[:, e], camera=args.camera,
                                 markers=render.goal_markers(env, eps.goal[e]))
        hit = np.maximum.accumulate(eps.success[:, e])
        labels = [f"episode {e + 1}/{args.video_episodes}  t={t:2d}" + ("  success" if hit[t] else "")
                  for t in range(len(f))]
        frames.append(render.label_frames(f, labels))
    fps = args.fps or (1.0 / env.dt if getattr(env, "dt", None) else 25.0)
    out = render.write_gif(np.concatenate(frames), args.video_out or run / "video.gif", fps)
    print("per-episode success:", [int(x) for x in eps.solved],
          f"(mean {eps.solved.mean():.2f})")
    print(f"video: {out}")
    return 0


def memory(args) -> int:
    """``--memory``: bytes of parameters (with optimiser state and targets) and of replay per
    level and per member, from the run's real state pytree (thesis Table 5.3)."""
    from mjxa2.core import memory as mem, runfiles

    cli.use_compilation_cache()
    import jax

    import envs_mjx
    for r in args.runs:
        run = Path(r)
        cfg = runfiles.load_config(run)
        env = run_env(cfg)
        n = len(cfg["members"])
        one = lambda tree: jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), tree)
        if cfg.get("experiment") in ("uof", "hac"):
            from mjxa2.uof import runs
            st = one(runs.checkpoint_template(cfg, env))
            high = ("high level (DDPG, subgoals)" if cfg["experiment"] == "hac" else
                    "high level (separated Qs)" if runs.separated(cfg) else
                    "high level (universal Q)")
            low = "low level (DDPG)" if cfg["experiment"] == "hac" else "low level (universal option)"
            entries = {low: {"params": st.low, "replay": st.low_buffer},
                       high: {"params": st.high, "replay": st.high_buffer}}
        else:
            from mjxa2.a2 import loop, sweep
            from mjxa2.agents import make as make_agent
            agent = make_agent(cfg["agent"], env)
            init, _ = loop.vmapped(env, agent, cli.run_config(cfg))
            st = one(jax.eval_shape(init, *sweep.member_inputs(cfg["members"])))
            entries = {f"{cfg['agent']} agent": {"params": st.agent, "replay": st.buffer}}
        print(f"{run} ({cfg['task']}), per member ({n} in the run):")
        print(mem.table(entries))
    return 0


def gam(args) -> int:
    from mjxa2.gam import report as gam_report
    runs = [gam_report.load(Path(r)) for r in args.runs]
    if not any(r["recorded"] or r["filter"] for r in runs):
        fail("the GAM runs have no policy or filter results yet")
    print(gam_report.fig_6_6_table(runs))
    if any(r["filter"] for r in runs):
        print()
        print(gam_report.fig_6_7_table(runs))
    figure = Path(args.figure or "gam.png")
    gam_report.plot(runs, figure, args.title)
    print(f"figure: {figure}")
    curves = figure.with_name(f"{figure.stem}_training{figure.suffix}")
    if gam_report.plot_training(runs, curves, args.title):
        print(f"training curves: {curves}")
    return 0


def main(argv=None) -> int:
    p = cli.Parser(prog="eval.py", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+",
                   help="run directories written by train.py; with --panels, missing:TITLE "
                        "keeps an empty panel in a figure's grid (a run not made yet)")
    p.add_argument("--figure", default=None,
                   help="learning-curve figure to write (default curves.png; none with --video, "
                        "or with --subgoal-figure alone)")
    p.add_argument("--title", default=None, help="figure title")
    p.add_argument("--subgoal-figure", default=None,
                   help="also draw the per-subgoal success of the demonstration-mode tests "
                        "(the S behind AE), one panel per run and grid point")
    p.add_argument("--panels", action="store_true",
                   help="one panel per run (task / agent), its grid points as lines: Fig. 4.9")
    p.add_argument("--select", action="append", default=[], metavar="NAME=V1,V2",
                   help="only the grid points with these values (repeatable), e.g. the η "
                        "ablation of a run that also holds Fig. 4.9's variants: "
                        "--select variant=ad --select tau_s=0.3")
    p.add_argument("--early", type=int, default=5, help="report mean success over epochs 1..N")
    p.add_argument("--epochs", type=int, default=None,
                   help="only each run's first N epochs (runs compared at equal training)")
    p.add_argument("--metric", default="success",
                   help="per-member metric to tabulate and draw (UOF: success = high level, "
                        "low_success = the option on demonstrated chains)")
    p.add_argument("--gam", action="store_true",
                   help="the runs are train.py gam runs: print and draw thesis Fig. 6.6 / 6.7")
    p.add_argument("--memory", action="store_true",
                   help="print parameter and replay bytes per level (thesis Table 5.3)")
    z = p.add_argument_group("zero-shot test (UOF runs, thesis 5.5.4)")
    z.add_argument("--test-on", default=None, metavar="TASK",
                   help="test every member's policies on another stacking task of the same "
                        "shapes without training (e.g. rbs1 for a task 1 run) and write "
                        "RUN/test_on_<task>.json")
    z.add_argument("--test-episodes", type=int, default=None,
                   help="test episodes per kind (default: the run's)")
    z.add_argument("--test-seed", type=int, default=0, help="seed of the test episodes")
    v = p.add_argument_group("video (MJX tasks)")
    v.add_argument("--video", action="store_true",
                   help="render greedy test episodes of the run's first member into RUN/video.gif")
    v.add_argument("--video-episodes", type=int, default=3, help="episodes in the video")
    v.add_argument("--video-out", default=None, help="GIF path (default RUN/video.gif)")
    v.add_argument("--video-seed", type=int, default=0, help="seed of the episodes' resets")
    v.add_argument("--camera", default="front", help="camera of the task's model: front | side")
    v.add_argument("--fps", type=float, default=None, help="GIF frame rate (default real time)")
    args = p.parse_args(argv)
    if args.epochs is not None and args.epochs < 1:
        p.error(f"--epochs must be ≥ 1, not {args.epochs}")
    if args.test_on is None and (args.test_episodes is not None or args.test_seed != 0):
        p.error("--test-episodes / --test-seed need --test-on TASK")

    from mjxa2.core import plots, runfiles

    missing = [r for r in args.runs if r.startswith(MISSING)]
    if missing and not args.panels:
        p.error(f"{missing[0]}: a {MISSING}TITLE panel needs --panels")
    for r in args.runs:
        if r.startswith(MISSING):
            continue
        if not (Path(r) / runfiles.CONFIG).exists():
            p.error(f"{r} is not a run directory (no {runfiles.CONFIG})")
        check_run(Path(r), args.gam)
    if args.gam:
        return gam(args)
    if args.video:
        return video(args)
    if args.memory:
        return memory(args)
    if args.test_on is not None:
        return test_on(args)
    if args.figure is None and not args.subgoal_figure:
        args.figure = "curves.png"
    runs = [Path(r) for r in args.runs if not r.startswith(MISSING)]
    curves = [c for r in runs for c in curves_of(r, args.metric, args.epochs)]
    if not curves:
        p.error("the runs have no finished epoch yet")
    if args.select:
        curves = select(curves, args.select)
        if not curves:
            p.error(f"no grid point matches --select {' '.join(args.select)}")
    print(table(curves, args.early))
    lines = by_point(curves) if len({c["run"] for c in curves}) == 1 else curves
    panels = None
    if args.panels:
        panels = []   # in the order given: a MISSING entry keeps its place in the grid
        for r in dict.fromkeys(args.runs):
            if r.startswith(MISSING):
                panels.append((r[len(MISSING):], None))
            elif cs := [c for c in curves if c["run"] == str(Path(r))]:
                panels.append((f"{Path(r).name}: {cs[0]['task']} / {cs[0]['agent']}", by_point(cs)))
    if args.figure:
        plots.plot_curves(lines, Path(args.figure), args.title, panels)
        print(f"figure: {args.figure}")
    if args.subgoal_figure:
        sub_panels = [(c["label"], [{"label": f"subgoal {i + 1}", "epochs": c["epochs"],
                                     "success": c["subgoal_success"][..., i]}
                                    for i in range(c["subgoal_success"].shape[-1])])
                      for c in curves if c["subgoal_success"] is not None]
        plots.plot_curves([], Path(args.subgoal_figure), args.title, sub_panels)
        print(f"subgoal figure: {args.subgoal_figure}")
    return 0

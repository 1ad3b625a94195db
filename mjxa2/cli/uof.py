"""``python train.py uof``: train the universal option framework (UOF, thesis ch. 5,
Algorithm 2) on a stacking task; ``python train.py hac``: the HAC baseline on the same tasks
(thesis 5.4.3, Fig. 5.8: two DDPG levels, the high one proposing a continuous subgoal every
``--horizon`` steps).

UOF learns a universal option (DDPG, low level) and a goal-conditioned high-level Q over the
subtasks (GIOL, Eq. 5.4-5.5), from scratch (``--mode parallel``) or with the option pre-trained
on abstract demonstrations first (``--mode separate``, ``--pretrain-epochs``). A proportion
``--demo`` (η) of the training episodes follows the demonstrated chain of subtasks. Each
training episode asks for the high-level goal of a subtask drawn from its chain
(``--final-goal-only``: the end subtask's). Tests ask for the end goal and, as the authors'
code, for every subtask's goal in turn.

Values and targets follow the authors' code (thesis 5.4.1, original-code-notes.md): both levels
Adam 1e-3, batch 128, γ 0.98, Polyak τ 0.1, 40 steps per cycle, and they act with their target
networks (``--act-online``: the online ones). High level: targets clipped to [−50, 0]
(``--high-clip``), no bootstrap from the training episode's last step
(``--high-time-limit-bootstrap``: bootstrap there). Low level: targets clipped to
[−T, 0], T the training episode length (``--low-clip``), no bootstrap where the subgoal is
reached (``--low-goal-bootstrap``), hindsight goals as truncated copies of each option segment
(``--low-her future``: HER future within the segment). τ_S is 0.3 as in chapter 4 (the
authors' UOF code: 0.05).

Seeds and a grid of η (``--grid demo=0,0.25,...``), adaptive exploration (``--grid ae=1,0``),
the goal rule (``--grid sample=1,0``) and the one-step-segment rule (``--grid trivial=1,0``,
``--no-trivial-segments``) run as one vmapped program. Writes ``config.json``,
``metrics.jsonl`` and checkpoints into ``--out``; ``--resume`` continues a run. Bad input
exits with code 2 and one line, before any compilation.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from mjxa2.cli import common as cli

#: task → epochs of the authors' code (original-code-notes.md)
THESIS_EPOCHS = {"uof_task1": 301, "uof_task2": 801, "uof_task3": 1001, "uof_task4": 1501,
                 "uof_pyramid": 2001, "uof_rotation": 301}
TASKS = ("uof_task1", "uof_task2", "uof_task3", "uof_task4", "uof_pyramid", "uof_rotation",
         "uof_rbs1", "uof_rbs2")
VALID_TASKS = "1, 2, 3, 4, pyramid, rotation, rbs1, rbs2"
GRID = ("demo", "ae", "sample", "trivial")
SWITCHES = ("ae", "sample", "trivial")   # grid names whose values are 0 or 1
_RESUMABLE = {"epochs", "checkpoint_every", "quiet", "resume", "out"}


def fail(message: str):
    cli.fail("train.py", message)


def task_name(arg: str) -> str | None:
    """``1`` / ``pyramid`` / ``uof_task1`` → the registered task name; None if unknown."""
    name = arg if arg.startswith("uof_") else f"uof_task{arg}" if arg.isdigit() else f"uof_{arg}"
    return name if name in TASKS else None


def build_parser(experiment: str = "uof"):
    p = cli.Parser(prog=f"train.py {experiment}", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="1", help="1 | 2 | 3 | 4 | pyramid | rotation (or uof_*)")
    p.add_argument("--mode", default="parallel", help="parallel | separate")
    p.add_argument("--high", default="universal",
                   help="universal (one goal-conditioned Q) | separated (one Q per outcome, Fig. 5.9)")
    p.add_argument("--demo", type=float, default=0.75, help="demonstration proportion η ∈ [0, 1]")
    p.add_argument("--no-ae", action="store_true", help="plain ε-Gaussian at the low level")
    p.add_argument("--final-goal-only", action="store_true",
                   help="UOF: train the high level on each outcome's end goal only (the default "
                        "draws each episode's goal among its chain's subtasks, thesis Algorithm 2)")
    p.add_argument("--no-trivial-segments", action="store_true",
                   help="UOF: give an option chosen where its goal already holds no low-level "
                        "replay row (Algorithm 2's \"while\"; the default gives its one step a "
                        "row, as the authors' code)")
    p.add_argument("--sample-by", default="rows",
                   help="UOF: low-level mini-batches uniform over option segments (rows) or "
                        "over stored transitions (transitions: the authors' flat memory, which "
                        "learnt place slower)")
    p.add_argument("--high-clip", default=None, metavar="V|T",
                   help="UOF: high-level targets clipped to [−V, 0] (default 50, the authors'; "
                        "T: the training episode length)")
    p.add_argument("--low-clip", default="T", metavar="V|T",
                   help="low-level targets clipped to [−V, 0] (default T, the training episode "
                        "length, the authors')")
    p.add_argument("--high-time-limit-bootstrap", action="store_true",
                   help="UOF: bootstrap the high-level target at the training episode's last "
                        "step too (the default treats the time limit as terminal, the authors')")
    p.add_argument("--low-goal-bootstrap", action="store_true",
                   help="bootstrap the low-level target where its goal is reached too (the "
                        "default ends it there, the authors')")
    p.add_argument("--low-her", default="truncated",
                   help="low-level hindsight goals: truncated (copies of the option segment cut "
                        "at the relabelled step, the authors') | future (within the segment)")
    p.add_argument("--act-online", action="store_true",
                   help="act with the online networks (the default acts with the target "
                        "networks, the authors')")
    p.add_argument("--tau-s", type=float, default=0.3, help="success-rate Polyak rate τ_S ∈ (0, 1]")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="sweep demo (η), ae (1/0), sample (1/0: --final-goal-only) or trivial "
                        "(1/0: --no-trivial-segments) in one program")
    p.add_argument("--also", action="append", default=[], metavar='"NAME=V1,V2 [NAME=...]"',
                   help="more grid points in the same program, a Cartesian block of its own "
                        "(repeatable), e.g. --grid demo=0,0.25,0.5,0.75,1 --also ae=0")
    p.add_argument("--seeds", type=int, default=3, help="seeds, run as one program")
    p.add_argument("--seed-start", type=int, default=0, help="first seed")
    p.add_argument("--epochs", type=int, default=None, help="epochs (default: the authors')")
    p.add_argument("--pretrain-epochs", type=int, default=300,
                   help="separate mode: epochs of option pre-training")
    p.add_argument("--cycles", type=int, default=50, help="cycles per epoch")
    p.add_argument("--episodes", type=int, default=16, help="episodes per cycle")
    p.add_argument("--updates", type=int, default=40, help="gradient steps per cycle and level")
    p.add_argument("--buffer", type=float, default=1e6, help="replay capacity per level")
    p.add_argument("--test-episodes", type=int, default=30, help="test episodes per kind")
    p.add_argument("--out", default=None, help="run directory (default runs/uof-<task>-<mode>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--checkpoint-every", type=int, default=1, help="epochs between checkpoints")
    p.add_argument("--time-limit", type=float, default=0, metavar="SECONDS",
                   help="stop (checkpoint saved) after the last epoch that ends within SECONDS "
                        "of the start (0: no limit)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    cli.add_physics_options(p)
    if experiment == "hac":
        p.add_argument("--horizon", type=int, default=10, help="H: low-level steps per subgoal")
    return p


def _grid(specs):
    grid = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        if not sep or name not in GRID:
            fail(f"bad --grid {spec!r}: use NAME=V1,V2,... with NAME in {', '.join(GRID)}")
        try:
            vals = [float(v) for v in values.split(",") if v.strip()]
        except ValueError:
            fail(f"bad --grid {spec!r}: values must be numbers")
        if name == "demo" and not all(0 <= v <= 1 for v in vals):
            fail(f"--grid demo values must lie in [0, 1], got {values}")
        if name in SWITCHES and not set(vals) <= {0.0, 1.0}:
            fail(f"--grid {name} values must be 0 or 1, got {values}")
        grid[name] = vals
    return grid


def _clip(flag: str, value):
    """``T`` or a positive number (the clip's magnitude) from a clip flag's text."""
    if value == "T":
        return "T"
    try:
        v = float(value)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        fail(f"bad {flag} {value!r}: use T (the training episode length) or a number > 0")
    return v


def validate(args, experiment: str = "uof") -> dict:
    from mjxa2.core import replay
    from mjxa2.uof import framework as uof
    task = task_name(args.task)
    if task is None:
        fail(f"unknown task {args.task!r}; valid: {VALID_TASKS}")
    if args.low_her not in uof.LOW_HERS:
        fail(f"unknown --low-her {args.low_her!r}; valid: {', '.join(uof.LOW_HERS)}")
    low_clip = _clip("--low-clip", args.low_clip)
    high_clip = _clip("--high-clip", "50" if args.high_clip is None else args.high_clip)
    if args.sample_by not in replay.SAMPLINGS:
        fail(f"unknown --sample-by {args.sample_by!r}; valid: {', '.join(replay.SAMPLINGS)}")
    if args.mode not in uof.MODES:
        fail(f"unknown mode {args.mode!r}; valid: {', '.join(uof.MODES)}")
    if args.high not in ("universal", "separated"):
        fail(f"unknown --high {args.high!r}; valid: universal, separated")
    if not 0 <= args.demo <= 1:
        fail(f"--demo must lie in [0, 1], got {args.demo}")
    if not 0 < args.tau_s <= 1:
        fail(f"--tau-s must lie in (0, 1], got {args.tau_s}")
    for name, value, low in (("--seeds", args.seeds, 1), ("--cycles", args.cycles, 1),
                             ("--episodes", args.episodes, 1), ("--updates", args.updates, 0),
                             ("--test-episodes", args.test_episodes, 1),
                             ("--pretrain-epochs", args.pretrain_epochs, 1),
                             ("--checkpoint-every", args.checkpoint_every, 0),
                             ("--seed-start", args.seed_start, 0)):
        if value < low:
            fail(f"{name} must be >= {low}, got {value}")
    if args.time_limit < 0:
        fail(f"--time-limit must be >= 0 seconds, got {args.time_limit:g}")
    if args.epochs is not None and args.epochs < 1:
        fail(f"--epochs must be >= 1, got {args.epochs}")
    if args.buffer < 1:
        fail(f"--buffer must be >= 1, got {args.buffer:g}")
    grid = _grid(args.grid)
    if any(not block.split() for block in args.also):
        fail('--also takes a quoted block "NAME=V1,V2 [NAME=...]", got an empty one')
    also = [_grid(block.split()) for block in args.also]
    if experiment == "hac":
        if args.mode != "parallel" or args.high != "universal":
            fail("hac trains both of its levels together: no --mode separate / --high separated")
        if any("ae" in block for block in (grid, *also)) or args.no_ae:
            fail("hac has no adaptive exploration to switch (constant ε-Gaussian); drop ae")
        if args.horizon < 1:
            fail(f"--horizon must be >= 1, got {args.horizon}")
        if args.high_clip is not None or args.high_time_limit_bootstrap:
            fail("hac's high level has its own clip −⌈T/H⌉ and bootstrap; drop --high-clip / "
                 "--high-time-limit-bootstrap")
        if (any("sample" in b or "trivial" in b for b in (grid, *also)) or args.final_goal_only
                or args.no_trivial_segments or args.sample_by != "rows"):
            fail("hac has no option segments or sampled high-level goals; drop "
                 "sample / trivial, --final-goal-only, --no-trivial-segments, --sample-by")
    epochs = args.epochs or THESIS_EPOCHS.get(task, 301)
    physics = cli.physics_options(args, task, f"train.py {experiment}")
    # a cycle's --episodes episodes of T steps go into a ring of --buffer // T episode slots,
    # and up to E·T high-level rows (HAC: 3·E·T) into a flat ring of --buffer rows: a smaller
    # ring would write one slot twice in one insert, whose winner is undefined
    import envs_mjx
    T = envs_mjx.make(task).episode_length
    rows, what = ((3, "3 × --episodes × episode length") if experiment == "hac"
                  else (1, "--episodes × episode length"))
    if int(args.buffer) < rows * args.episodes * T:
        fail(f"--buffer must hold one cycle's transitions: >= {what} = "
             f"{rows * args.episodes * T}, got {args.buffer:g}")
    from mjxa2.a2 import sweep
    base = {"demo": args.demo, "ae": 0.0 if args.no_ae else 1.0}
    if experiment == "uof":
        base.update(sample=0.0 if args.final_goal_only else 1.0,
                    trivial=0.0 if args.no_trivial_segments else 1.0)
    members = [dict(m, **{k: bool(m[k]) for k in SWITCHES if k in m})
               for m in sweep.members(list(range(args.seed_start, args.seed_start + args.seeds)),
                                         grid, base, also)]
    extra = {"horizon": args.horizon} if experiment == "hac" else {"high_clip": high_clip}
    rules = {"low_her": args.low_her, "low_goal_terminal": not args.low_goal_bootstrap,
             "act_with_targets": not args.act_online}
    if experiment == "uof":
        rules["high_time_limit_terminal"] = not args.high_time_limit_bootstrap
    return {"experiment": experiment, "task": task, "mode": args.mode, "high": args.high,
            **extra, "low_clip": low_clip, "epochs": epochs,
            "pretrain_epochs": args.pretrain_epochs if args.mode == "separate" else None,
            "tau_s": args.tau_s, "grid": grid, **({"also": also} if also else {}),
            "members": members,
            "run": {"cycles": args.cycles, "episodes": args.episodes,
                    "low_updates": args.updates, "high_updates": args.updates,
                    "batch_size": 128, "buffer_capacity": int(args.buffer), "her_k": 4,
                    "test_episodes": args.test_episodes,
                    "separated": args.high == "separated",
                    **({"sample_by": args.sample_by} if experiment == "uof" else {}), **rules},
            "checkpoint_every": args.checkpoint_every,
            **({"physics": physics} if physics else {})}


def cfg_sep(config: dict) -> bool:
    return bool(config["run"].get("separated", False))


def member_params(config: dict, phase: int):
    import jax
    import jax.numpy as jnp

    from mjxa2.uof import framework as uof
    # configs without per-member rules: the goal rule in "run" (absent: the end goal only);
    # their trivial-row rule is not recorded (read as no rows)
    legacy = config["run"].get("sample_goals", False)
    hps = [uof.params(eta=m["demo"], tau_s=config["tau_s"], adaptive=m["ae"],
                      mode=config["mode"], phase=phase, sample_goals=m.get("sample", legacy),
                      trivial_rows=m.get("trivial", False))
           for m in config["members"]]
    return jax.tree.map(lambda *x: jnp.stack(x), *hps)


def build(config: dict, env):
    """The run's option task, low and high agents, loop config and ``vmapped`` constructor
    (:func:`mjxa2.uof.framework.vmapped` or :func:`mjxa2.uof.hac.vmapped`) on ``env``, from its config."""
    from mjxa2.uof import framework as uof
    from mjxa2.agents import ddpg, giol

    task = uof.option_task(env)
    T = float(env.episode_length)
    clip = lambda v: (-(T if v == "T" else float(v)), 0.0)
    run = dict(config["run"])
    # configs without these keys ran the rules that preceded them
    for k, v in (("low_her", "future"), ("low_goal_terminal", False),
                 ("act_with_targets", False), ("high_time_limit_terminal", False)):
        run.setdefault(k, v)
    if config["experiment"] == "hac":
        run.pop("high_time_limit_terminal")
    low = ddpg.make_ddpg(env.obs_size, env.goal_size, env.action_size,
                         ddpg.DDPGConfig(tau=0.1, value_clip=clip(config.get("low_clip", 25.0))))
    if config["experiment"] == "hac":
        from mjxa2.uof import hac
        H = config["horizon"]
        high = ddpg.make_ddpg(env.obs_size, env.goal_size, env.goal_size,
                              ddpg.DDPGConfig(tau=0.1, value_clip=(-float(-(-env.episode_length // H)), 0.0)))
        cfg = hac.HACConfig(horizon=H, **run, test_steps=env.config.test_episode_length)
        return task, low, high, cfg, hac.vmapped
    high = giol.make_giol(env.obs_size, 0 if cfg_sep(config) else task.num_options,
                          task.num_options,
                          giol.GIOLConfig(value_clip=clip(config.get("high_clip", "T"))))
    run.pop("sample_goals", None)                # a member parameter
    run.setdefault("sample_by", "rows")          # configs without it: rows
    cfg = uof.UOFConfig(**run, test_steps=env.config.test_episode_length)
    return task, low, high, cfg, uof.vmapped


def template(config: dict, env):
    """The shapes of the run's state (all members) on ``env``, without compiling: the template
    its checkpoint restores into."""
    import jax
    import jax.numpy as jnp

    task, low, high, cfg, vmapped = build(config, env)
    init, _ = vmapped(task, low, high, cfg)
    keys = jax.ShapeDtypeStruct((len(config["members"]), 2), jnp.uint32)
    return jax.eval_shape(lambda k: init(k, member_params(config, 0)), keys)


_PROGRAMS: dict = {}


def program(config: dict):
    """The run's env, option task and jitted ``init`` / ``train_epoch``, built once per process
    for each run (its config less the resumable keys): a ``--resume`` in the same process, as
    the tests' stop-and-resume, reuses the traced epoch instead of tracing it again."""
    from mjxa2.core import runfiles
    key = json.dumps(runfiles.to_jsonable({k: v for k, v in config.items() if k not in _RESUMABLE}),
                     sort_keys=True)
    if key not in _PROGRAMS:
        env = cli.make_env(config)
        task, low, high, cfg, vmapped = build(config, env)
        _PROGRAMS.clear()                         # one run's program at a time
        _PROGRAMS[key] = (env, task, *vmapped(task, low, high, cfg))
    return _PROGRAMS[key]


def main(argv=None, experiment: str = "uof") -> int:
    started = time.monotonic()   # --time-limit counts from here
    args = build_parser(experiment).parse_args(argv)
    config = validate(args, experiment)
    from mjxa2.core import checkpoint, metrics, runfiles
    if args.out is None:
        if args.resume:
            fail("--resume needs --out RUN_DIR")
        out = Path("runs") / f"{experiment}-{config['task']}-{config['mode']}-{time.strftime('%Y%m%d-%H%M%S')}"
    else:
        out = Path(args.out)
        cli.check_out(f"train.py {experiment}", out)
        if args.resume:
            cli.check_resumed_config(f"train.py {experiment}", out, config, args.physics_impl,
                                     _RESUMABLE | {"env", "versions"})
        elif out.exists() and any(out.iterdir()):
            fail(f"{out} already holds a run; choose another --out or pass --resume")

    cli.use_compilation_cache()
    import jax
    import numpy as np
    from tqdm import tqdm

    env, task, init, train_epoch = program(config)
    config["env"] = dataclasses.asdict(env.config)
    config["versions"] = {"jax": jax.__version__, "device": str(jax.devices()[0].device_kind)}
    start = 0
    if args.resume:   # every file checked and the state read before anything is compiled
        shapes = template(config, env)
        start, nothing = cli.check_resume(f"train.py {experiment}", out, config, shapes,
                                          config["epochs"])
        if nothing:
            print(f"{out} has finished its {start} epochs: nothing to do (the run is left as "
                  "it is; give more --epochs to continue)")
            return 0
    n = len(config["members"])
    print(f"mjxa2 {experiment}: {config['task']} ({task.num_options} subtasks), {config['mode']}, "
          f"{n} member(s), {config['epochs']} epochs → {out}")
    print("config:", {k: v for k, v in config.items() if k != "members"})

    if args.resume:
        state = checkpoint.load_checkpoint(out, shapes)
        cli.check_state_epoch(f"train.py {experiment}", out, state, start)
        metrics.truncate_metrics(out, start)
        print(f"resumed from epoch {start}")
    else:
        keys = jax.vmap(jax.random.PRNGKey)(np.array([m["seed"] for m in config["members"]]))
        state = init(keys, member_params(config, 0))
    runfiles.save_config(out, config)
    pre = config["pretrain_epochs"]
    t0 = time.time()
    bar = tqdm(range(start, config["epochs"]), initial=start, total=config["epochs"],
               desc="epochs", disable=args.quiet, dynamic_ncols=True)
    stop = cli.StopAtEpochEnd(say=tqdm.write, time_limit=args.time_limit, start=started,
                              meta={"run": runfiles.run_digest(config)})
    with stop:
        for epoch in bar:
            if pre is not None and epoch >= pre:
                state = state.replace(hp=member_params(config, 1))
            state, m = train_epoch(state)
            m = jax.device_get(m)
            row = {"epoch": epoch + 1, "env_steps": int(np.mean(m["env_steps"])),
                   "wall_s": round(time.time() - t0, 2), **{k: v for k, v in m.items() if k != "env_steps"}}
            metrics.append_metrics(out, row)
            line = (f"epoch {epoch + 1:4d}  high-level success {np.mean(m['success']):.3f}  "
                    f"low-level (demo chain) {np.mean(m['low_success']):.3f}")
            if "success_all_goals" in m:
                line += (f"  every goal {np.mean(m['success_all_goals']):.3f} "
                         f"(demo {np.mean(m['low_success_all_goals']):.3f})")
            if "subtask_success" in m:
                line += f"  subtasks {' '.join(f'{x:.2f}' for x in np.mean(m['subtask_success'], 0))}"
            if "first_choice" in m:
                line += f"  first choice {' '.join(f'{x:.2f}' for x in np.mean(m['first_choice'], 0))}"
            tqdm.write(line)
            if stop.end_epoch(out, state, epoch + 1, config["epochs"], config["checkpoint_every"]):
                break
    bar.close()
    return 0

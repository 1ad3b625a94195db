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

from mjxa2.cli import common as cli, flags, runner
from mjxa2.uof import runs
from mjxa2.uof.hac import HACConfig
from mjxa2.uof.framework import UOFConfig

#: task → epochs of the authors' code (original-code-notes.md)
THESIS_EPOCHS = {"uof_task1": 301, "uof_task2": 801, "uof_task3": 1001, "uof_task4": 1501,
                 "uof_pyramid": 2001, "uof_rotation": 301}
GRID = ("demo", "ae", "sample", "trivial")
SWITCHES = ("ae", "sample", "trivial")   # grid names whose values are 0 or 1
#: the UOFConfig fields a command line sets, and their options where not ``--kebab-name``
RUN_FIELDS = ("cycles", "episodes", "batch_size", "buffer_capacity", "her_k", "test_episodes",
              "sample_by", "low_her", "low_goal_terminal", "high_time_limit_terminal",
              "act_with_targets")
RUN_FLAGS = {"buffer_capacity": "--buffer", "low_goal_terminal": "--low-goal-bootstrap",
             "high_time_limit_terminal": "--high-time-limit-bootstrap",
             "act_with_targets": "--act-online"}
#: the fields HAC records (it has neither option segments to sample by nor UOF's time rule)
HAC_SKIPS = ("sample_by", "high_time_limit_terminal")


def fail(message: str):
    cli.fail("train.py", message)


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
    p.add_argument("--high-clip", default=None, metavar="V|T",
                   help="UOF: high-level targets clipped to [−V, 0] (default 50, the authors'; "
                        "T: the training episode length)")
    p.add_argument("--low-clip", default="T", metavar="V|T",
                   help="low-level targets clipped to [−V, 0] (default T, the training episode "
                        "length, the authors')")
    p.add_argument("--tau-s", type=float, default=0.3, help="success-rate Polyak rate τ_S ∈ (0, 1]")
    p.add_argument("--epochs", type=int, default=None, help="epochs (default: the authors')")
    p.add_argument("--pretrain-epochs", type=int, default=300,
                   help="separate mode: epochs of option pre-training")
    p.add_argument("--updates", type=int, default=flags.default(UOFConfig, "low_updates"),
                   help="gradient steps per cycle and level")
    group = p.add_argument_group("schedule and replay (uof.UOFConfig)")
    flags.add_fields(group, UOFConfig, RUN_FIELDS, RUN_FLAGS)
    if experiment == "hac":
        flags.add_fields(group, HACConfig, ("horizon",))
    cli.add_members_options(p, "demo (η), ae (1/0), sample (1/0: --final-goal-only) or trivial "
                               "(1/0: --no-trivial-segments)",
                            "--grid demo=0,0.25,0.5,0.75,1 --also ae=0")
    cli.add_run_options(p, "runs/uof-<task>-<mode>-<time>", "default 0")
    cli.add_physics_options(p)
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
    task = runs.task_name(args.task)
    if task is None:
        fail(f"unknown task {args.task!r}; valid: {runs.VALID_TASKS}")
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
    cli.check_least(f"train.py {experiment}", args,
                    {"cycles": 1, "episodes": 1, "updates": 0, "test_episodes": 1,
                     "pretrain_epochs": 1, "batch_size": 1, "her_k": 0})
    cli.check_run_options(f"train.py {experiment}", args)
    if args.buffer_capacity < 1:
        fail(f"--buffer must be >= 1, got {args.buffer_capacity:g}")
    grid, also = cli.members_grids(f"train.py {experiment}", args, _grid)
    if experiment == "hac":
        if args.mode != "parallel" or args.high != "universal":
            fail("hac trains both of its levels together: no --mode separate / --high separated")
        if any("ae" in block for block in (grid, *also)) or args.no_ae:
            fail("hac has no adaptive exploration to switch (constant ε-Gaussian); drop ae")
        if args.horizon < 1:
            fail(f"--horizon must be >= 1, got {args.horizon}")
        if args.high_clip is not None or not args.high_time_limit_terminal:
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
    if args.buffer_capacity < rows * args.episodes * T:
        fail(f"--buffer must hold one cycle's transitions: >= {what} = "
             f"{rows * args.episodes * T}, got {args.buffer_capacity:g}")
    from mjxa2.a2 import sweep
    base = {"demo": args.demo, "ae": 0.0 if args.no_ae else 1.0}
    if experiment == "uof":
        base.update(sample=0.0 if args.final_goal_only else 1.0,
                    trivial=0.0 if args.no_trivial_segments else 1.0)
    members = [dict(m, **{k: bool(m[k]) for k in SWITCHES if k in m})
               for m in sweep.members(list(range(args.seed_start, args.seed_start + args.seeds)),
                                         grid, base, also)]
    extra = {"horizon": args.horizon} if experiment == "hac" else {"high_clip": high_clip}
    run = flags.values(args, UOFConfig, [f for f in RUN_FIELDS
                                         if experiment == "uof" or f not in HAC_SKIPS])
    return {"experiment": experiment, "task": task, "mode": args.mode, "high": args.high,
            **extra, "low_clip": low_clip, "epochs": epochs,
            "pretrain_epochs": args.pretrain_epochs if args.mode == "separate" else None,
            "tau_s": args.tau_s, "grid": grid, **({"also": also} if also else {}),
            "members": members,
            "run": {**run, "low_updates": args.updates, "high_updates": args.updates,
                    "separated": args.high == "separated"},
            "checkpoint_every": args.checkpoint_every,
            **({"physics": physics} if physics else {})}


_PROGRAMS: dict = {}


def program(config: dict):
    """The run's env, option task and jitted ``init`` / ``train_epoch``, built once per process
    for each run (its config less the resumable keys): a ``--resume`` in the same process, as
    the tests' stop-and-resume, reuses the traced epoch instead of tracing it again."""
    from mjxa2.core import runfiles
    key = json.dumps(runfiles.to_jsonable({k: v for k, v in config.items() if k not in runner.RESUMABLE}),
                     sort_keys=True)
    if key not in _PROGRAMS:
        env = cli.make_env(config)
        task, low, high, cfg, vmapped = runs.from_config(config, env)
        _PROGRAMS.clear()                         # one run's program at a time
        _PROGRAMS[key] = (env, task, *vmapped(task, low, high, cfg))
    return _PROGRAMS[key]


def program_of(config: dict, out) -> runner.Program:
    """The runner's :class:`~mjxa2.cli.runner.Program` of a UOF / HAC run: its members' ``init``,
    the epoch (in ``separate`` mode the high level learns from epoch ``pretrain_epochs`` on)
    and the epoch's report."""
    import jax
    import numpy as np

    env, task, init, train_epoch = program(config)
    config["env"] = dataclasses.asdict(env.config)
    pre = config["pretrain_epochs"]

    def epoch(state, i):
        if pre is not None and i >= pre:
            state = state.replace(hp=runs.member_params(config, 1))
        return runner.on_host(train_epoch)(state, i)

    def fresh():
        keys = jax.vmap(jax.random.PRNGKey)(np.array([m["seed"] for m in config["members"]]))
        return init(keys, runs.member_params(config, 0))

    title = (f"mjxa2 {config['experiment']}: {config['task']} ({task.num_options} subtasks), "
             f"{config['mode']}, {len(config['members'])} member(s)")
    return runner.Program(init=fresh, template=lambda: runs.checkpoint_template(config, env),
                          epoch=epoch, report=report, title=title)


def report(epoch: int, m: dict) -> list[str]:
    """The line printed after ``epoch`` (0-based): both levels' test success, per subtask."""
    import numpy as np

    line = (f"epoch {epoch + 1:4d}  high-level success {np.mean(m['success']):.3f}  "
            f"low-level (demo chain) {np.mean(m['low_success']):.3f}")
    if "success_all_goals" in m:
        line += (f"  every goal {np.mean(m['success_all_goals']):.3f} "
                 f"(demo {np.mean(m['low_success_all_goals']):.3f})")
    if "subtask_success" in m:
        line += f"  subtasks {' '.join(f'{x:.2f}' for x in np.mean(m['subtask_success'], 0))}"
    if "first_choice" in m:
        line += f"  first choice {' '.join(f'{x:.2f}' for x in np.mean(m['first_choice'], 0))}"
    return [line]


def system(experiment: str) -> runner.System:
    """The runner's :class:`~mjxa2.cli.runner.System` of ``train.py uof`` / ``hac``."""
    return runner.System(prog=f"train.py {experiment}", build=program_of,
                         stem=lambda c: f"{experiment}-{c['task']}-{c['mode']}")


def main(argv=None, experiment: str = "uof") -> int:
    import time

    started = time.monotonic()   # --time-limit counts from here
    args = build_parser(experiment).parse_args(argv)
    config = validate(args, experiment)
    return runner.train(system(experiment), config, args, args.time_limit or 0.0, started)

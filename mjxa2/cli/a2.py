"""``python train.py [a2] [options]``: A2 (thesis ch. 4) — a DQN, DDPG or SAC agent with
abstract demonstrations and adaptive exploration (``--variant vanilla | ad | adae``) on one
task; seeds and a grid of η, τ_S, learning rate and variant (``--grid``, ``--also``) run as
one vmapped program. ``python train.py uof | hac | gam --help``: the other systems.

With no arguments: A2 (``adae``) DQN on GridDoorKey-15 with 3 seeds in one vmapped program, on
the thesis schedule shortened from 30 to 12 epochs (6–11 minutes on the 2-core CPUs seen; it
stops, checkpoint saved, after the last epoch that ends within 9 minutes — ``--resume`` goes on).
Every run writes ``config.json``, ``metrics.jsonl`` and a checkpoint into ``--out``;
``--resume`` continues it. Bad input exits with code 2 and one line, before any compilation.
"""

from __future__ import annotations

import argparse
import dataclasses

from mjxa2.cli import common as cli, flags, runner
from mjxa2.a2.loop import RunConfig

PROG = "train.py"
DEFAULT_TASK, DEFAULT_EPOCHS = "grid_door_key_15", 12
# the default job (default task and epochs) stops, checkpoint saved, after the last epoch that
# ends within this many seconds, unless --time-limit says otherwise: 12 epochs take 6–11 min on
# the 2-core CPUs seen, and the job must end within 10 (on the slowest, 9–11 of its 12 epochs)
DEFAULT_JOB_TIME_LIMIT = 540.0
#: thesis epochs per task (4.3.1; the authors' code adds one)
THESIS_EPOCHS = {"grid_door_key_15": 30, "grid_door_key_25": 50, "grid_door_key_35": 70,
                 "chest_push": 30, "chest_pick_and_place": 50, "block_stack": 100}
#: the RunConfig fields a command line sets, and their options where not ``--kebab-name``
RUN_FIELDS = tuple(f.name for f in dataclasses.fields(RunConfig))
RUN_FLAGS = {"buffer_capacity": "--buffer", "her_strategy": "--her",
             "extrapolate": "--no-extrapolation"}
#: what a run recorded before these RunConfig fields existed ran with
LEGACY_RUN = {"presample": True, "buffer_count": "slots", "sampling": "rows", "terminal": "env",
              "her_future_from": 1}


def fail(message: str):
    cli.fail(PROG, message)


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog=PROG, description=__doc__,
                   formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", nargs="?", default="a2", help=f"one of {', '.join(cli.EXPERIMENTS)}")
    p.add_argument("--task", default=DEFAULT_TASK, help="task name (envs_mjx.names('goal'))")
    p.add_argument("--agent", default="dqn", help="dqn | ddpg | sac")
    p.add_argument("--variant", default="adae",
                   help="vanilla | ad | adae (or sweep them in one program: --grid variant=vanilla,ad,adae)")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"epochs to train to (default {DEFAULT_EPOCHS} for the default task, "
                        "else the thesis schedule of the task)")
    p.add_argument("--eta", type=float, default=0.75, help="demonstration proportion η ∈ [0, 1]")
    p.add_argument("--tau-s", type=float, default=0.3, help="success-rate Polyak rate τ_S ∈ (0, 1]")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    flags.add_fields(p.add_argument_group("schedule and replay (loop.RunConfig)"), RunConfig,
                     RUN_FIELDS, RUN_FLAGS)
    cli.add_physics_options(p)
    cli.add_members_options(p, "eta, tau_s, lr or variant",
                            '--also "variant=ad eta=0.25,0.5,1.0" beside '
                            "--grid variant=vanilla,ad,adae: extra members cost little on a GPU")
    cli.add_run_options(p, "runs/<task>-<agent>-<variant>-<time>",
                        f"default {DEFAULT_JOB_TIME_LIMIT:g} for the default job — default "
                        "task and epochs — else 0")
    return p


def validate(args) -> dict:
    """Check everything that can be checked without compiling; return the run config."""
    import envs_mjx
    from mjxa2.a2 import demos as a2, sweep
    from mjxa2.core import explore, replay
    from mjxa2.agents import AGENTS, DISCRETE
    from mjxa2.a2.loop import BUFFER_COUNTS, SUBGOAL_EVALS, TERMINALS

    if args.experiment not in cli.EXPERIMENTS:
        fail(f"unknown experiment {args.experiment!r}; valid: {', '.join(cli.EXPERIMENTS)}")
    if args.task not in envs_mjx.names("goal"):
        fail(f"unknown task {args.task!r}; valid tasks: {', '.join(envs_mjx.names('goal'))}")
    if args.agent not in AGENTS:
        fail(f"unknown agent {args.agent!r}; valid agents: {', '.join(AGENTS)}")
    if args.variant not in a2.VARIANTS:
        fail(f"unknown variant {args.variant!r}; valid variants: {', '.join(a2.VARIANTS)}")
    for flag, value, valid in (("--success-average", args.success_average, explore.AVERAGES),
                               ("--subgoal-eval", args.subgoal_eval, SUBGOAL_EVALS),
                               ("--her", args.her_strategy, replay.STRATEGIES),
                               ("--buffer-count", args.buffer_count, BUFFER_COUNTS),
                               ("--sampling", args.sampling, replay.SAMPLINGS),
                               ("--terminal", args.terminal, TERMINALS)):
        if value not in valid:
            fail(f"unknown {flag} {value!r}; valid: {', '.join(valid)}")
    for name, value in (("eta", args.eta), ("tau_s", args.tau_s), ("lr", args.lr)):
        err = sweep.check_value(name, value)
        if err:
            fail(err.replace("eta=", "--eta ").replace("tau_s=", "--tau-s ").replace("lr=", "--lr "))
    cli.check_least(PROG, args, {"cycles": 1, "episodes": 1, "test_episodes": 1,
                                 "updates_per_cycle": 0, "her_k": 0, "her_future_from": 1,
                                 "batch_size": 1})
    cli.check_run_options(PROG, args)
    if args.buffer_capacity < 1:
        fail(f"--buffer must be >= 1 transition, got {args.buffer_capacity:g}")
    grid, also = cli.members_grids(PROG, args, sweep.parse_grid)
    if DISCRETE[args.agent] != envs_mjx.make(args.task).discrete:
        kind = "discrete" if DISCRETE[args.agent] else "continuous"
        valid = [n for n in envs_mjx.names("goal") if envs_mjx.make(n).discrete == DISCRETE[args.agent]]
        fail(f"agent {args.agent} needs a {kind}-action task; valid tasks for it: "
             f"{', '.join(valid) or 'none registered yet'}")

    physics = cli.physics_options(args, args.task, PROG)
    # one cycle inserts --episodes episodes of T steps into a ring of --buffer // T episode
    # slots: fewer slots would write one slot twice in one insert, whose winner is undefined
    T = envs_mjx.make(args.task).episode_length
    if args.buffer_capacity < args.episodes * T:
        fail(f"--buffer must hold one cycle's episodes: >= --episodes × episode length = "
             f"{args.episodes} × {T} = {args.episodes * T} transitions, got {args.buffer_capacity:g}")

    epochs = args.epochs or (DEFAULT_EPOCHS if args.task == DEFAULT_TASK
                             else THESIS_EPOCHS.get(args.task, 50))
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    base = {"variant": args.variant, "eta": args.eta, "tau_s": args.tau_s, "lr": args.lr}
    return {
        "experiment": args.experiment, "task": args.task, "agent": args.agent,
        "variant": args.variant, "epochs": epochs, "seeds": seeds, "grid": grid,
        **({"also": also} if also else {}),
        "members": sweep.members(seeds, grid, base, also),
        "run": flags.values(args, RunConfig, RUN_FIELDS),
        "checkpoint_every": args.checkpoint_every,
        **({"physics": physics} if physics else {}),
    }


make_env = cli.make_env


def time_limit(args) -> float:
    """``--time-limit``, or for the default job (default task and epochs) its 540 s guard, which
    keeps it within 10 minutes."""
    if args.time_limit is not None:
        return args.time_limit
    return DEFAULT_JOB_TIME_LIMIT if args.task == DEFAULT_TASK and args.epochs is None else 0.0


def build(config: dict, out) -> runner.Program:
    """The A2 program of ``config``: one vmapped ``init`` / ``train_epoch`` over its members."""
    import jax

    from mjxa2.a2 import loop, sweep
    from mjxa2.agents import make as make_agent

    env = make_env(config)
    agent = make_agent(config["agent"], env)
    if "agent_config" in config:              # a resumed run: the agent it recorded
        runner.check_agent_config(PROG, out, config["agent_config"],
                                  dataclasses.asdict(agent.config))
    config["env"] = dataclasses.asdict(env.config)
    config["agent_config"] = dataclasses.asdict(agent.config)
    members = config["members"]
    init, train_epoch = loop.vmapped(env, agent, cli.run_config(config))
    title = (f"mjxa2 {config['experiment']}: {config['task']} / {config['agent']} / "
             f"{config['variant']}, {len(members)} member(s) (seeds {config['seeds']}"
             + (f", grid {config['grid']}" if config["grid"] else "")
             + "".join(f" + {block}" for block in config.get("also", [])) + ")")
    return runner.Program(
        init=lambda: init(*sweep.member_inputs(members)),
        template=lambda: cli.a2_template(init, members),
        epoch=runner.on_host(train_epoch),
        report=report, title=title, place=lambda state: sweep.shard(state, len(members)),
        summary=summary)


def report(epoch: int, m: dict) -> list[str]:
    """The lines printed after ``epoch`` (0-based): success per member, AE's cap, the
    authors' logged test success, physics faults and contact overflows."""
    import numpy as np

    succ = np.asarray(m["success"])
    line = (f"epoch {epoch + 1:3d}  success {succ.mean():.3f} ± {succ.std():.3f}  "
            f"per member {[round(float(x), 2) for x in succ]}")
    if "cap" in m:
        line += f"  cap {np.mean(m['cap']):.2f}"
    if "direct_mean_success" in m:   # the authors' logged test success (README)
        line += f"  subgoals alone {np.mean(m['direct_mean_success']):.2f}"
        line += f" (held ≥ 3 steps {np.mean(m['authors_mean_success']):.2f})"
    faults = int(np.sum(m.get("physics_faults", 0)) + np.sum(m.get("eval_physics_faults", 0)))
    if faults:
        line += f"  physics faults {faults} (episodes dropped)"
    lines = [line]
    overflows = int(np.sum(m.get("physics_overflows", 0))
                    + np.sum(m.get("eval_physics_overflows", 0)))
    if overflows:
        lines.append(f"WARNING: the physics ran out of contact room in {overflows} episodes of "
                     f"epoch {epoch + 1} (MuJoCo Warp dropped contacts; those episodes were "
                     f"dropped as faults): envs_mjx.gripper.scene.physics_capacity underestimates this "
                     f"scene")
    return lines


def summary(out) -> str | None:
    """The final success over the members, from the run's metrics."""
    import numpy as np

    from mjxa2.core import metrics

    rows = metrics.load_metrics(out)
    if not rows:
        return None
    final = np.asarray(rows[-1]["success"])
    return (f"final success {final.mean():.3f} ± {final.std():.3f} over {len(final)} "
            f"member(s); metrics in {out / metrics.METRICS}")


SYSTEM = runner.System(
    prog=PROG, build=build, legacy=LEGACY_RUN,
    stem=lambda c: f"{c['task']}-{c['agent']}-{c['variant']}")


def main(argv=None) -> int:
    import time

    started = time.monotonic()   # --time-limit counts from here
    args = build_parser().parse_args(argv)
    config = validate(args)
    return runner.train(SYSTEM, config, args, time_limit(args), started)

"""Train: ``python train.py [a2] [options]`` or ``python train.py uof [options]`` (UOF, see
``python train.py uof --help``) or ``python train.py hac [options]`` (the HAC baseline).

With no arguments: A2 (``adae``) DQN on GridDoorKey-15 with 3 seeds in one vmapped program, on
the thesis schedule shortened from 30 to 12 epochs (6–11 minutes on the 2-core CPUs seen; it
stops, checkpoint saved, after the last epoch that ends within 9 minutes — ``--resume`` goes on).
Every run writes ``config.json``, ``metrics.jsonl`` and a checkpoint into ``--out``;
``--resume`` continues it. Bad input exits with code 2 and one line, before any compilation.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from mjxa2.cli import common as cli

EXPERIMENTS = ("a2", "uof", "hac", "gam")
DEFAULT_TASK, DEFAULT_EPOCHS = "grid_door_key_15", 12
# the default job (default task and epochs) stops, checkpoint saved, after the last epoch that
# ends within this many seconds, unless --time-limit says otherwise: 12 epochs take 6–11 min on
# the 2-core CPUs seen, and the job must end within 10 (on the slowest, 9–11 of its 12 epochs)
DEFAULT_JOB_TIME_LIMIT = 540.0


def fail(message: str):
    cli.fail("train.py", message)


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog="train.py", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", nargs="?", default="a2", help=f"one of {', '.join(EXPERIMENTS)}")
    p.add_argument("--task", default=DEFAULT_TASK, help="task name (envs_mjx.names('goal'))")
    p.add_argument("--agent", default="dqn", help="dqn | ddpg | sac")
    p.add_argument("--variant", default="adae",
                   help="vanilla | ad | adae (or sweep them in one program: --grid variant=vanilla,ad,adae)")
    p.add_argument("--seeds", type=int, default=3, help="number of seeds, run as one program")
    p.add_argument("--seed-start", type=int, default=0, help="first seed")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"epochs to train to (default {DEFAULT_EPOCHS} for the default task, "
                        "else the thesis schedule of the task)")
    p.add_argument("--cycles", type=int, default=50, help="cycles per epoch")
    p.add_argument("--episodes", type=int, default=16, help="episodes per cycle (parallel envs)")
    p.add_argument("--updates-per-cycle", type=int, default=640,
                   help="gradient steps per cycle (authors' code: 40 per episode)")
    p.add_argument("--eta", type=float, default=0.75, help="demonstration proportion η ∈ [0, 1]")
    p.add_argument("--tau-s", type=float, default=0.3, help="success-rate Polyak rate τ_S ∈ (0, 1]")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--success-average", default="polyak", help="polyak | mean")
    p.add_argument("--her", default="future", help="future | final | episode | random")
    p.add_argument("--her-k", type=int, default=4, help="HER k (relabel prob. 1 − 1/(1+k))")
    p.add_argument("--buffer", type=float, default=1e6, help="replay capacity in transitions")
    # replay semantics (loop.RunConfig; defaults: the A2 authors' buffer)
    p.add_argument("--buffer-count", default="stored",
                   help="what --buffer counts: stored (the authors': HER copies too) | slots")
    p.add_argument("--sampling", default="authors",
                   help="mini-batch draw: authors (uniform over stored copies) | rows | transitions")
    p.add_argument("--terminal", default="authors",
                   help="stored discount: authors | achieved | dqn | env (real terminations only)")
    p.add_argument("--her-future-from", type=int, default=2,
                   help="future HER goals from t + this (2: the authors' buffer, 1: HER paper)")
    p.add_argument("--test-episodes", type=int, default=30, help="test episodes per subgoal")
    p.add_argument("--no-extrapolation", action="store_true", help="disable trajectory extrapolation")
    p.add_argument("--subgoal-eval", default="chain",
                   help="per-subgoal success for AE: chain (demonstration-mode tests) | direct")
    cli.add_physics_options(p)
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="sweep eta, tau_s, lr or variant in one program (repeatable: Cartesian product)")
    p.add_argument("--also", action="append", default=[], metavar='"NAME=V1,V2 [NAME=...]"',
                   help="more grid points in the same program, a Cartesian block of its own "
                        "(repeatable), e.g. --also \"variant=ad eta=0.25,0.5,1.0\" beside "
                        "--grid variant=vanilla,ad,adae: extra members cost little on a GPU")
    p.add_argument("--out", default=None, help="run directory (default runs/<task>-<agent>-<variant>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--checkpoint-every", type=int, default=1, help="epochs between checkpoints (0: none)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop (checkpoint saved) after the last epoch that ends within SECONDS "
                        f"of the start (0: no limit; default {DEFAULT_JOB_TIME_LIMIT:g} for the "
                        "default job — default task and epochs — else 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


# Thesis epochs per task (4.3.1; the authors' code adds one).
THESIS_EPOCHS = {"grid_door_key_15": 30, "grid_door_key_25": 50, "grid_door_key_35": 70,
                 "chest_push": 30, "chest_pick_and_place": 50, "block_stack": 100}

# Settings that may differ between a run and its resumption.
_RESUMABLE = {"epochs", "checkpoint_every", "quiet", "resume", "out"}
# what a run recorded before these RunConfig fields existed ran with
_LEGACY_RUN = {"presample": True, "buffer_count": "slots", "sampling": "rows", "terminal": "env",
               "her_future_from": 1}


def validate(args) -> dict:
    """Check everything that can be checked without compiling; return the run config."""
    import envs_mjx
    from mjxa2.a2 import demos as a2, sweep
    from mjxa2.core import explore, replay
    from mjxa2.agents import AGENTS

    if args.experiment not in EXPERIMENTS:
        fail(f"unknown experiment {args.experiment!r}; valid: {', '.join(EXPERIMENTS)}")
    if args.task not in envs_mjx.names("goal"):
        fail(f"unknown task {args.task!r}; valid tasks: {', '.join(envs_mjx.names('goal'))}")
    if args.agent not in AGENTS:
        fail(f"unknown agent {args.agent!r}; valid agents: {', '.join(AGENTS)}")
    if args.variant not in a2.VARIANTS:
        fail(f"unknown variant {args.variant!r}; valid variants: {', '.join(a2.VARIANTS)}")
    if args.success_average not in explore.AVERAGES:
        fail(f"unknown --success-average {args.success_average!r}; valid: {', '.join(explore.AVERAGES)}")
    from mjxa2.a2.loop import SUBGOAL_EVALS
    if args.subgoal_eval not in SUBGOAL_EVALS:
        fail(f"unknown --subgoal-eval {args.subgoal_eval!r}; valid: {', '.join(SUBGOAL_EVALS)}")
    if args.her not in replay.STRATEGIES:
        fail(f"unknown --her {args.her!r}; valid: {', '.join(replay.STRATEGIES)}")
    from mjxa2.a2.loop import BUFFER_COUNTS, TERMINALS
    for flag, value, valid in (("--buffer-count", args.buffer_count, BUFFER_COUNTS),
                               ("--sampling", args.sampling, replay.SAMPLINGS),
                               ("--terminal", args.terminal, TERMINALS)):
        if value not in valid:
            fail(f"unknown {flag} {value!r}; valid: {', '.join(valid)}")
    if args.her_future_from < 1:
        fail(f"--her-future-from must be >= 1, got {args.her_future_from}")
    for name, value in (("eta", args.eta), ("tau_s", args.tau_s), ("lr", args.lr)):
        err = sweep.check_value(name, value)
        if err:
            fail(err.replace("eta=", "--eta ").replace("tau_s=", "--tau-s ").replace("lr=", "--lr "))
    for name, value, low in (("--seeds", args.seeds, 1), ("--cycles", args.cycles, 1),
                             ("--episodes", args.episodes, 1), ("--test-episodes", args.test_episodes, 1),
                             ("--updates-per-cycle", args.updates_per_cycle, 0),
                             ("--her-k", args.her_k, 0), ("--seed-start", args.seed_start, 0),
                             ("--checkpoint-every", args.checkpoint_every, 0)):
        if value < low:
            fail(f"{name} must be >= {low}, got {value}")
    if args.time_limit is not None and args.time_limit < 0:
        fail(f"--time-limit must be >= 0 seconds, got {args.time_limit:g}")
    if args.buffer < 1:
        fail(f"--buffer must be >= 1 transition, got {args.buffer:g}")
    if args.epochs is not None and args.epochs < 1:
        fail(f"--epochs must be >= 1, got {args.epochs}")
    try:
        grid = sweep.parse_grid(args.grid)
        also = [sweep.parse_grid(block.split()) for block in args.also]
        if not all(also):
            raise ValueError('--also takes a quoted block "NAME=V1,V2 [NAME=...]", got an empty one')
    except ValueError as e:
        fail(str(e).replace("bad --grid", "bad --grid/--also"))
    from mjxa2.agents import DISCRETE
    if DISCRETE[args.agent] != envs_mjx.make(args.task).discrete:
        kind = "discrete" if DISCRETE[args.agent] else "continuous"
        valid = [n for n in envs_mjx.names("goal") if envs_mjx.make(n).discrete == DISCRETE[args.agent]]
        fail(f"agent {args.agent} needs a {kind}-action task; valid tasks for it: "
             f"{', '.join(valid) or 'none registered yet'}")

    physics = cli.physics_options(args, args.task, "train.py")
    # one cycle inserts --episodes episodes of T steps into a ring of --buffer // T episode
    # slots: fewer slots would write one slot twice in one insert, whose winner is undefined
    T = envs_mjx.make(args.task).episode_length
    if int(args.buffer) < args.episodes * T:
        fail(f"--buffer must hold one cycle's episodes: >= --episodes × episode length = "
             f"{args.episodes} × {T} = {args.episodes * T} transitions, got {args.buffer:g}")

    epochs = args.epochs or (DEFAULT_EPOCHS if args.task == DEFAULT_TASK
                             else THESIS_EPOCHS.get(args.task, 50))
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    base = {"variant": args.variant, "eta": args.eta, "tau_s": args.tau_s, "lr": args.lr}
    return {
        "experiment": args.experiment, "task": args.task, "agent": args.agent,
        "variant": args.variant, "epochs": epochs, "seeds": seeds, "grid": grid,
        **({"also": also} if also else {}),
        "members": sweep.members(seeds, grid, base, also),
        "run": {"cycles": args.cycles, "episodes": args.episodes,
                "updates_per_cycle": args.updates_per_cycle, "batch_size": 128,
                "buffer_capacity": int(args.buffer), "her_strategy": args.her,
                "her_k": args.her_k, "test_episodes": args.test_episodes,
                "success_average": args.success_average,
                "extrapolate": not args.no_extrapolation, "subgoal_eval": args.subgoal_eval,
                "presample": True,         # the cycle's mini-batches drawn at once (RunConfig)
                "buffer_count": args.buffer_count, "sampling": args.sampling,
                "terminal": args.terminal, "her_future_from": args.her_future_from},
        "checkpoint_every": args.checkpoint_every,
        **({"physics": physics} if physics else {}),
    }


make_env = cli.make_env


def resolve_out(args, config: dict) -> Path:
    """The run directory; refuses to overwrite a run or to resume nothing (exit 2)."""
    from mjxa2.core import runfiles

    if args.out is None:
        if args.resume:
            fail("--resume needs --out RUN_DIR")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return Path("runs") / f"{config['task']}-{config['agent']}-{config['variant']}-{stamp}"
    out = Path(args.out)
    cli.check_out("train.py", out)
    has_run = (out / runfiles.CONFIG).exists()
    if args.resume:
        cli.check_resumed_config("train.py", out, config, args.physics_impl,
                                 _RESUMABLE | {"env", "agent_config", "versions"},
                                 legacy=_LEGACY_RUN)
    elif has_run or (out.exists() and any(out.iterdir())):
        fail(f"{out} already holds a run; choose another --out or pass --resume")
    return out


def time_limit(args) -> float:
    """``--time-limit``, or for the default job (default task and epochs) its 540 s guard, which
    keeps it within 10 minutes."""
    if args.time_limit is not None:
        return args.time_limit
    return DEFAULT_JOB_TIME_LIMIT if args.task == DEFAULT_TASK and args.epochs is None else 0.0


def main(argv=None) -> int:
    started = time.monotonic()   # --time-limit counts from here
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["uof"], ["hac"]):
        from mjxa2.cli import uof as cli_uof
        return cli_uof.main(argv[1:], argv[0])
    if argv[:1] == ["gam"]:
        from mjxa2.cli import gam as cli_gam
        return cli_gam.main(argv[1:])
    args = build_parser().parse_args(argv)
    config = validate(args)
    out = resolve_out(args, config)

    cli.use_compilation_cache()
    import jax
    import numpy as np
    from tqdm import tqdm

    import envs_mjx
    from mjxa2.core import checkpoint, metrics, runfiles
    from mjxa2.a2 import loop, sweep
    from mjxa2.agents import make as make_agent

    env = make_env(config)
    agent = make_agent(config["agent"], env)
    if args.resume and "agent_config" in config:
        cli.check_agent_config("train.py", out, config["agent_config"],
                               dataclasses.asdict(agent.config))
    run_cfg = loop.RunConfig(**config["run"])
    config["env"] = dataclasses.asdict(env.config)
    config["agent_config"] = dataclasses.asdict(agent.config)
    config["versions"] = {"jax": jax.__version__, "device": str(jax.devices()[0].device_kind),
                          "n_devices": jax.device_count()}

    members = config["members"]
    init, train_epoch = loop.vmapped(env, agent, run_cfg)
    start_epoch = 0
    if args.resume:   # every file checked and the state read before anything is compiled
        template = cli.a2_template(init, members)
        start_epoch, nothing = cli.check_resume("train.py", out, config, template,
                                                config["epochs"])
        if nothing:
            print(f"{out} has finished its {start_epoch} epochs: nothing to do (the run is "
                  "left as it is; give more --epochs to continue)")
            return 0
    print(f"mjxa2 {config['experiment']}: {config['task']} / {config['agent']} / "
          f"{config['variant']}, {len(members)} member(s) (seeds {config['seeds']}"
          + (f", grid {config['grid']}" if config["grid"] else "")
          + "".join(f" + {block}" for block in config.get("also", [])) + f"), "
          f"{config['epochs']} epochs → {out}")
    print("config:", {k: v for k, v in config.items() if k not in ("members",)})
    if args.resume:
        state = checkpoint.load_checkpoint(out, template)
        cli.check_state_epoch("train.py", out, state, start_epoch)
        metrics.truncate_metrics(out, start_epoch)
        print(f"resumed from epoch {start_epoch}")
    else:
        state = init(*sweep.member_inputs(members))
        out.mkdir(parents=True, exist_ok=True)
    runfiles.save_config(out, config)
    state = sweep.shard(state, len(members))

    t0 = time.time()
    bar = tqdm(range(start_epoch, config["epochs"]), initial=start_epoch, total=config["epochs"],
               desc="epochs", disable=args.quiet, dynamic_ncols=True)
    stop = cli.StopAtEpochEnd(say=tqdm.write, time_limit=time_limit(args), start=started,
                              meta={"run": runfiles.run_digest(config)})
    with stop:
        for epoch in bar:
            state, m = train_epoch(state)
            m = jax.device_get(m)
            succ = np.asarray(m["success"])
            row = {"epoch": epoch + 1, "env_steps": int(np.mean(m["env_steps"])),
                   "wall_s": round(time.time() - t0, 2), "success": succ,
                   **{k: v for k, v in m.items() if k not in ("success", "env_steps")}}
            metrics.append_metrics(out, row)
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
            tqdm.write(line)
            overflows = int(np.sum(m.get("physics_overflows", 0))
                            + np.sum(m.get("eval_physics_overflows", 0)))
            if overflows:
                tqdm.write(f"WARNING: the physics ran out of contact room in {overflows} episodes "
                           f"of epoch {epoch + 1} (MuJoCo Warp dropped contacts; those episodes "
                           f"were dropped as faults): envs_mjx.gripper.scene.physics_capacity "
                           f"underestimates this scene")
            if stop.end_epoch(out, state, epoch + 1, config["epochs"], config["checkpoint_every"]):
                break
    bar.close()
    rows = metrics.load_metrics(out)
    if rows:
        final = np.asarray(rows[-1]["success"])
        print(f"final success {final.mean():.3f} ± {final.std():.3f} over {len(final)} member(s); "
              f"metrics in {out / metrics.METRICS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

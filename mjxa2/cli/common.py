"""What every command line here shares: bad input ends the program with exit code 2 and one
line that names the problem (and the valid choices), before anything is compiled."""

from __future__ import annotations

import argparse
import sys

#: ``train.py``'s experiments: the first word of its command line
EXPERIMENTS = ("a2", "uof", "hac", "gam")


def main(argv=None) -> int:
    """``train.py [a2|uof|hac|gam] [options]``: the experiment's command line."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] in (["uof"], ["hac"]):
        from mjxa2.cli import uof as cli_uof
        return cli_uof.main(argv[1:], argv[0])
    if argv[:1] == ["gam"]:
        from mjxa2.cli import gam as cli_gam
        return cli_gam.main(argv[1:])
    from mjxa2.cli import a2 as cli_a2
    return cli_a2.main(argv)


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line and exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def fail(prog: str, message: str):
    """Exit with code 2 and ``PROG: error: MESSAGE``."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.exit(2)


def add_members_options(p: argparse.ArgumentParser, names: str, example: str) -> None:
    """``--seeds``, ``--seed-start``, ``--grid`` (over ``names``) and ``--also``: the members
    of one vmapped program."""
    p.add_argument("--seeds", type=int, default=3, help="number of seeds, run as one program")
    p.add_argument("--seed-start", type=int, default=0, help="first seed")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help=f"sweep {names} in one program (repeatable: Cartesian product)")
    p.add_argument("--also", action="append", default=[], metavar='"NAME=V1,V2 [NAME=...]"',
                   help="more grid points in the same program, a Cartesian block of its own "
                        f"(repeatable), e.g. {example}")


def members_grids(prog: str, args, parse) -> tuple[dict, list[dict]]:
    """``(grid, also blocks)`` of ``--grid`` / ``--also``, each parsed by ``parse`` (a list
    of ``NAME=V1,V2`` → a dict; ValueError, or exit 2 itself, on a bad one)."""
    if any(not block.split() for block in args.also):
        fail(prog, '--also takes a quoted block "NAME=V1,V2 [NAME=...]", got an empty one')
    try:
        return parse(args.grid), [parse(block.split()) for block in args.also]
    except ValueError as e:
        fail(prog, str(e).replace("bad --grid", "bad --grid/--also"))


def add_run_options(p: argparse.ArgumentParser, default_out: str, limit: str) -> None:
    """``--out``, ``--resume``, ``--checkpoint-every``, ``--time-limit`` (its default:
    ``limit``) and ``--quiet``: the run directory and the epoch loop (:mod:`mjxa2.cli.runner`)."""
    p.add_argument("--out", default=None, help=f"run directory (default {default_out})")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--checkpoint-every", type=int, default=1,
                   help="epochs between checkpoints (0: none)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop (checkpoint saved) after the last epoch that ends within SECONDS "
                        f"of the start (0: no limit; {limit})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def check_least(prog: str, args, lows: dict) -> None:
    """Exit 2 where an option ``args.<name>`` is below ``lows[name]``."""
    for name, low in lows.items():
        value = getattr(args, name)
        if value < low:
            fail(prog, f"--{name.replace('_', '-')} must be >= {low}, got {value:g}")


def check_run_options(prog: str, args) -> None:
    """Exit 2 on a bad ``--seeds``, ``--seed-start``, ``--epochs``, ``--checkpoint-every`` or
    ``--time-limit``."""
    check_least(prog, args, {"seeds": 1, "seed_start": 0, "checkpoint_every": 0})
    if args.epochs is not None and args.epochs < 1:
        fail(prog, f"--epochs must be >= 1, got {args.epochs}")
    if args.time_limit is not None and args.time_limit < 0:
        fail(prog, f"--time-limit must be >= 0 seconds, got {args.time_limit:g}")


def add_physics_options(p: argparse.ArgumentParser) -> None:
    """``--substeps`` and ``--solver``: cheaper physics for the gripper tasks; ``--finger-kp``:
    stiffer fingers; ``--finger-pad``: two capsules per finger (wide pads); ``--finger-shape``:
    capsule or the authors' box fingers; ``--solver-loop``: the solver's iterations as a loop of
    known trip count (same physics)."""
    p.add_argument("--substeps", type=int, default=None,
                   help="gripper tasks: physics steps per 0.04 s control step (default 10)")
    p.add_argument("--solver", default=None, metavar="IT/LS",
                   help="gripper tasks: solver / line-search iterations (default 4/8)")
    p.add_argument("--finger-kp", type=float, default=None, metavar="KP",
                   help="gripper tasks: finger position-actuator gain, N/m (default 300)")
    p.add_argument("--finger-pad", type=float, default=None, metavar="DX",
                   help="gripper tasks: two capsules per finger at x = ±DX m, a pad wide "
                        "along x; 0: one capsule (default: 0.0125 for the A2 tasks, the "
                        "authors' 0.025 m pads; one capsule for the UOF tasks)")
    p.add_argument("--finger-shape", default=None, metavar="SHAPE",
                   help="gripper tasks: capsule (the default: one capsule per finger, or the "
                        "--finger-pad pair) or box (each finger the authors' 0.025 x 0.01 x "
                        "0.08 m box; no --finger-pad)")
    p.add_argument("--physics-impl", default="auto", metavar="IMPL",
                   help="gripper tasks: jax (MJX-JAX), warp (MuJoCo Warp) or auto (the "
                        "default: warp on an NVIDIA GPU when warp-lang is installed, else jax); "
                        "the run records the resolved one and resumes with it")
    p.add_argument("--solver-loop", default=None, metavar="LOOP",
                   help="gripper tasks: MJX's data-dependent solver loop (while, the default) or "
                        "the same iterations as a fixed-trip-count loop (fixed: the same "
                        "physics, no per-iteration host read on a GPU)")


def physics_options(args, task: str, prog: str) -> dict | None:
    """The run config's ``physics`` (``{"substeps", "solver", "impl"[, "finger_kp"][,
    "finger_pad_dx"][, "finger_shape"][, "solver_loop"]}``) from ``--substeps`` / ``--solver`` /
    ``--finger-kp`` / ``--finger-pad`` / ``--finger-shape`` / ``--solver-loop`` /
    ``--physics-impl`` (resolved:
    :func:`envs_mjx.gripper.scene.resolve_impl`), or None for the default physics on MJX-JAX; bad values
    exit with code 2 before anything is compiled."""
    kp, pad, loop = args.finger_kp, args.finger_pad, args.solver_loop
    shape = getattr(args, "finger_shape", None)
    impl = getattr(args, "physics_impl", "auto")
    import envs_mjx
    from envs_mjx.gripper import scene
    if impl not in scene.IMPLS:
        fail(prog, f"unknown --physics-impl {impl!r}; valid: {', '.join(scene.IMPLS)}")
    if not hasattr(envs_mjx.default_config(task), "scene"):
        if args.substeps is None and args.solver is None and kp is None and pad is None \
                and shape is None and loop is None and impl == "auto":
            return None
        gripper = [n for n in envs_mjx.names() if hasattr(envs_mjx.default_config(n), "scene")]
        fail(prog, f"--substeps / --solver / --finger-kp / --finger-pad / --finger-shape / "
                   f"--solver-loop / --physics-impl apply to the gripper tasks; valid: "
                   f"{', '.join(gripper)}")
    if args.substeps is not None and args.substeps < 1:
        fail(prog, f"--substeps must be >= 1, got {args.substeps}")
    if kp is not None and not kp > 0:
        fail(prog, f"--finger-kp must be > 0 (N/m), got {kp}")
    if pad is not None and not 0 <= pad <= 0.03:
        fail(prog, f"--finger-pad must be in [0, 0.03] m (0: one capsule per finger), got {pad}")
    if shape is not None and shape not in scene.FINGER_SHAPES:
        fail(prog, f"unknown --finger-shape {shape!r}; valid: {', '.join(scene.FINGER_SHAPES)}")
    if shape == "box" and pad is not None:
        fail(prog, "--finger-pad applies to capsule fingers, not to --finger-shape box")
    if loop is not None and loop not in scene.SOLVER_LOOPS:
        fail(prog, f"unknown --solver-loop {loop!r}; valid: {', '.join(scene.SOLVER_LOOPS)}")
    try:
        solver = None if args.solver is None else scene.parse_solver(args.solver)
    except ValueError as e:
        fail(prog, str(e))
    try:
        impl = scene.resolve_impl(impl)
    except ValueError as e:
        fail(prog, str(e))
    if args.substeps is None and args.solver is None and kp is None and pad is None \
            and shape is None and loop is None and impl == "jax":
        return None        # the default physics (a config without ``physics`` runs MJX-JAX)
    physics = {"substeps": args.substeps, "solver": solver, "impl": impl}
    if kp is not None:
        physics["finger_kp"] = kp
    if pad is not None:
        physics["finger_pad_dx"] = pad
    if shape is not None:
        physics["finger_shape"] = shape
    if loop is not None:
        physics["solver_loop"] = loop
    return physics


def run_config(config: dict):
    """The ``loop.RunConfig`` of an A2 run's ``config.json`` (its ``run`` entry)."""
    import dataclasses

    from mjxa2.a2 import loop

    fields = {f.name for f in dataclasses.fields(loop.RunConfig)}
    return loop.RunConfig(**{k: v for k, v in config["run"].items() if k in fields})


def a2_template(init, members: list[dict]):
    """The shapes and dtypes of an A2 run's state (members on the leading axis):
    ``jax.eval_shape`` of its ``init``, nothing lowered or compiled."""
    import jax

    from mjxa2.a2 import sweep
    return jax.eval_shape(lambda: init(*sweep.member_inputs(members)))


def load_a2_checkpoint(run_dir, config: dict, env):
    """``(agent, TrainState)`` of an A2 run's checkpoint (members on the leading axis), the
    state's shapes from ``jax.eval_shape`` of its init: nothing is compiled to read it."""
    from mjxa2.core import checkpoint
    from mjxa2.a2 import loop
    from mjxa2.agents import make as make_agent

    agent = make_agent(config["agent"], env)
    init, _ = loop.vmapped(env, agent, run_config(config))
    return agent, checkpoint.load_checkpoint(run_dir, a2_template(init, config["members"]))


def physics_worlds(config: dict, num_subgoals: int) -> int:
    """The most worlds one physics call of a run steps: members × the larger of a cycle's
    episodes and an evaluation's batch, bounded by ``(I + 2) × test_episodes`` (A2 tests
    ``(I + 1) × n`` episodes at once, UOF / HAC fewer); MuJoCo Warp sizes its contact pool by
    it (:func:`envs_mjx.gripper.scene.physics_capacity`)."""
    run = config.get("run", {})
    per_member = max(run.get("episodes", 16), (num_subgoals + 2) * run.get("test_episodes", 30))
    return len(config.get("members", [None])) * per_member


def saved_task_config(task: str, saved: dict | None):
    """The task config a run was trained with: the task's default config with the fields of
    ``saved`` (its ``dataclasses.asdict`` in ``config.json``) put back, nested dataclasses too.
    A field the saved config lacks was added after the run was made, and takes the value that
    reproduces the behaviour before it: its ``metadata["before"]``, else its class default
    (e.g. ``SceneConfig``'s own defaults, where the A2 tasks' ``A2_SCENE`` differs)."""
    import envs_mjx

    default = envs_mjx.default_config(task)
    return default if saved is None else _restore(default, saved)


def _restore(default, saved):
    import dataclasses

    if not dataclasses.is_dataclass(default) or not isinstance(saved, dict):
        return default
    out = {}
    for f in dataclasses.fields(default):
        d = getattr(default, f.name)
        if f.name not in saved:
            if "before" in f.metadata:
                out[f.name] = f.metadata["before"]
            elif dataclasses.is_dataclass(d):
                out[f.name] = _restore(d, {})
            elif f.default is not dataclasses.MISSING:
                out[f.name] = f.default
            continue
        v = saved[f.name]
        if dataclasses.is_dataclass(d):
            v = _restore(d, v)
        elif isinstance(d, tuple) and isinstance(v, list):
            v = tuple(v)
        out[f.name] = v
    return dataclasses.replace(default, **out)


def make_env(config: dict, worlds: int | None = None, **overrides):
    """The run's task: its recorded task config (``env``, :func:`saved_task_config`; a new run:
    the task's default) with its ``physics`` (``--substeps``, ``--solver``, ``--finger-kp``,
    ``--finger-pad``, ``--finger-shape``, ``--solver-loop``, ``--physics-impl``; a config
    without ``impl`` ran on MJX-JAX); ``worlds``: the largest batch of one physics call (default
    :func:`physics_worlds`; MuJoCo Warp only); ``overrides``: more task-config fields (e.g.
    ``episode_length``)."""
    import dataclasses

    import envs_mjx

    task_cfg = saved_task_config(config["task"], config.get("env"))
    fields = {f.name: getattr(task_cfg, f.name) for f in dataclasses.fields(task_cfg)}
    physics = config.get("physics")
    if physics:
        from envs_mjx.gripper import scene
        cfg = scene.with_physics(task_cfg.scene, physics["substeps"],
                                 physics["solver"] and tuple(physics["solver"]),
                                 physics.get("finger_kp"), physics.get("finger_pad_dx"),
                                 physics.get("solver_loop"), physics.get("finger_shape"))
        impl = physics.get("impl", "jax")
        if impl == "warp" and worlds is None:
            worlds = physics_worlds(config, envs_mjx.make(config["task"]).num_subgoals)
        fields["scene"] = dataclasses.replace(cfg, impl=scene.resolve_impl(impl),
                                              worlds=worlds if impl == "warp" else 1)
    fields.update(overrides)
    return envs_mjx.make(config["task"], **fields)


def use_compilation_cache(default: str = ".jax_cache") -> None:
    """Switch on JAX's persistent compilation cache in ``$JAX_COMPILATION_CACHE_DIR`` (default
    ``./.jax_cache``): a rerun or a resumed run loads its compiled programs instead of compiling."""
    import os
    from pathlib import Path

    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(default).resolve()))
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])

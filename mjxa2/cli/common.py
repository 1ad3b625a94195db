"""What every command line here shares: bad input ends the program with exit code 2 and one
line that names the problem (and the valid choices), before anything is compiled."""

from __future__ import annotations

import argparse
import sys


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line and exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def fail(prog: str, message: str):
    """Exit with code 2 and ``PROG: error: MESSAGE``."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.exit(2)


def add_physics_options(p: argparse.ArgumentParser) -> None:
    """``--substeps`` and ``--solver``: cheaper physics for the gripper tasks; ``--finger-kp``:
    stiffer fingers; ``--finger-pad``: two capsules per finger (wide pads); ``--solver-loop``:
    the solver's iterations as a loop of known trip count (same physics)."""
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
    "finger_pad_dx"][, "solver_loop"]}``) from ``--substeps`` / ``--solver`` / ``--finger-kp`` /
    ``--finger-pad`` / ``--solver-loop`` / ``--physics-impl`` (resolved:
    :func:`envs_mjx.gripper.scene.resolve_impl`), or None for the default physics on MJX-JAX; bad values
    exit with code 2 before anything is compiled."""
    kp, pad, loop = args.finger_kp, args.finger_pad, args.solver_loop
    impl = getattr(args, "physics_impl", "auto")
    import envs_mjx
    from envs_mjx.gripper import scene
    if impl not in scene.IMPLS:
        fail(prog, f"unknown --physics-impl {impl!r}; valid: {', '.join(scene.IMPLS)}")
    if not hasattr(envs_mjx.default_config(task), "scene"):
        if args.substeps is None and args.solver is None and kp is None and pad is None \
                and loop is None and impl == "auto":
            return None
        gripper = [n for n in envs_mjx.names() if hasattr(envs_mjx.default_config(n), "scene")]
        fail(prog, f"--substeps / --solver / --finger-kp / --finger-pad / --solver-loop / "
                   f"--physics-impl apply to the gripper tasks; valid: {', '.join(gripper)}")
    if args.substeps is not None and args.substeps < 1:
        fail(prog, f"--substeps must be >= 1, got {args.substeps}")
    if kp is not None and not kp > 0:
        fail(prog, f"--finger-kp must be > 0 (N/m), got {kp}")
    if pad is not None and not 0 <= pad <= 0.03:
        fail(prog, f"--finger-pad must be in [0, 0.03] m (0: one capsule per finger), got {pad}")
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
            and loop is None and impl == "jax":
        return None        # the default physics (a config without ``physics`` runs MJX-JAX)
    physics = {"substeps": args.substeps, "solver": solver, "impl": impl}
    if kp is not None:
        physics["finger_kp"] = kp
    if pad is not None:
        physics["finger_pad_dx"] = pad
    if loop is not None:
        physics["solver_loop"] = loop
    return physics


def keep_recorded_impl(config: dict, old: dict, requested: str) -> dict:
    """On ``--resume``, in place: with ``--physics-impl auto`` the run goes on with the physics
    it recorded (a config without ``physics``, or without its ``impl``, ran on MJX-JAX),
    whatever this machine would pick; an explicit ``jax`` / ``warp`` is compared like any other
    option. Returns ``config``."""
    if requested != "auto" or "task" not in config:
        return config
    recorded = (old.get("physics") or {}).get("impl", "jax")
    physics = dict(config.get("physics") or {"substeps": None, "solver": None})
    physics["impl"] = recorded
    if recorded == "jax" and not any(v is not None for k, v in physics.items() if k != "impl"):
        config.pop("physics", None)
    else:
        config["physics"] = physics
    return config


def check_resumed_config(prog: str, out, config: dict, physics_impl: str, ignore,
                         legacy: dict | None = None) -> dict:
    """``--resume``: the run's recorded ``config.json``, read before anything is compiled.
    ``config`` (this command line's) takes the recorded physics (:func:`keep_recorded_impl`),
    task (``env``) and agent configs; ``legacy`` fills the recorded ``run`` entries a run made
    before they existed lacks (the values it ran with). Exits 2 with one line where the run
    files are missing or damaged, or where the two differ in a key other than ``ignore``.
    Returns the recorded config."""
    from mjxa2.core import checkpoint, runfiles

    if not checkpoint.has_checkpoint(out) or not (out / runfiles.CONFIG).exists():
        fail(prog, f"--resume: no run with a checkpoint in {out}")
    try:
        old = runfiles.load_config(out)
    except runfiles.RunFileError as e:
        fail(prog, str(e))
    keep_recorded_impl(config, old, physics_impl)
    for key in ("env", "agent_config"):     # the task and agent as the run recorded them
        if key in old:
            config[key] = old[key]
    for k, v in (legacy or {}).items():
        old.get("run", {}).setdefault(k, v)
    diff = sorted(k for k in set(old) | set(config) if k not in ignore
                  and runfiles.to_jsonable(old.get(k)) != runfiles.to_jsonable(config.get(k)))
    if diff:
        fail(prog, f"--resume: {out} holds a different run (differs in: {', '.join(diff)})")
    return old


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


def check_out(prog: str, out) -> None:
    """Exit 2 where ``--out`` names something that is not a directory (or under a file)."""
    from pathlib import Path

    out = Path(out)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                fail(prog, f"--out {out}: {p} is a file, not a directory")
            break


def check_resume(prog: str, out, config: dict, template, epochs: int) -> tuple[int, bool]:
    """Everything ``--resume`` reads, validated before anything is compiled, the files left as
    they are: ``metrics.jsonl`` (rows 1, 2, … covering the checkpoint's epochs), the
    checkpoint against the run's state ``template`` (tree paths, dtypes, shapes, length) and
    against its config (the digest in its header), and ``epochs`` against the epochs done.
    Returns ``(epochs done, nothing to do)``; exits 2 with one line naming the file and the
    problem, or where ``epochs`` is fewer than those done."""
    from mjxa2.core import checkpoint, metrics, runfiles

    try:
        meta = checkpoint.check_checkpoint(out, template)
        done = meta.get("epoch")
        if type(done) is not int or done < 0:
            raise runfiles.RunFileError(f"{out / checkpoint.CHECKPOINT}: its header has no epoch count")
        if meta.get("run") != runfiles.run_digest(config):
            raise runfiles.RunFileError(f"{out / checkpoint.CHECKPOINT}: another run's checkpoint (its run "
                                  f"digest {meta.get('run')} is not {runfiles.run_digest(config)}, "
                                  f"that of {out / runfiles.CONFIG})")
        metrics.check_epochs(out, metrics.load_metrics(out), done)
    except runfiles.RunFileError as e:
        fail(prog, str(e))
    if epochs < done:
        fail(prog, f"--resume --epochs {epochs}: {out} has finished {done} epochs; give "
                   f"--epochs {done} or more (the run is left as it is)")
    return done, epochs == done


def check_agent_config(prog: str, out, recorded: dict, current: dict) -> None:
    """Exit 2 (before anything is compiled) where the agent this code builds for a resumed run
    is not the one it recorded — a setting changed, or added since the run was made (e.g.
    DQN's input normalisation): the checkpoint would be trained on under other rules."""
    from mjxa2.core import runfiles

    new, old = runfiles.to_jsonable(current), runfiles.to_jsonable(recorded)
    diff = sorted(k for k in set(new) | set(old) if new.get(k, "<absent>") != old.get(k, "<absent>"))
    if diff:
        fail(prog, f"--resume: {out} was trained with other agent settings than this code "
                   f"builds (differs in: {', '.join(diff)}); resume it with the code it was "
                   f"made with")


def check_state_epoch(prog: str, out, state, done: int) -> None:
    """Exit 2 where a restored state's epoch counter is not its checkpoint header's."""
    import numpy as np

    from mjxa2.core import checkpoint

    epoch = int(np.asarray(state.epoch).reshape(-1)[0])
    if epoch != done:
        fail(prog, f"{out / checkpoint.CHECKPOINT}: its state is at epoch {epoch}, its header says {done}")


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
    ``--finger-pad``, ``--solver-loop``, ``--physics-impl``; a config without ``impl`` ran on
    MJX-JAX); ``worlds``: the largest batch of one physics call (default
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
                                 physics.get("solver_loop"))
        impl = physics.get("impl", "jax")
        if impl == "warp" and worlds is None:
            worlds = physics_worlds(config, envs_mjx.make(config["task"]).num_subgoals)
        fields["scene"] = dataclasses.replace(cfg, impl=scene.resolve_impl(impl),
                                              worlds=worlds if impl == "warp" else 1)
    fields.update(overrides)
    return envs_mjx.make(config["task"], **fields)


class StopAtEpochEnd:
    """Turn the first SIGINT / SIGTERM into a request to stop at the end of the current epoch
    (``asked`` becomes true), so a run cut short by ``timeout --signal=INT`` or Ctrl-C can save
    a checkpoint and resume; a second signal interrupts at once, except during a checkpoint save,
    which it lets finish first (an interrupted save loses the checkpoint: a 55-member GPU program
    writes ≈ 13 GB). Handlers are restored on exit.

    ``time_limit`` (seconds since ``start``, default: construction) asks the stop by itself
    after the epoch whose successor would end past the limit, judged by the latest epoch's
    duration and the latest checkpoint's save time (before the first save, the state's bytes at
    ``SAVE_BYTES_PER_S``): a run given a device call's time ends on an epoch boundary with its
    checkpoint saved instead of being killed mid-epoch or mid-save."""

    SIGNALS = ("SIGINT", "SIGTERM")
    SAVE_BYTES_PER_S = 5e8   # half an H200 machine's measured rate (3.57 GB in 3.8 s), twice this
                             # 2-core CPU machine's (0.57 GB in 2.5 s: seconds, beside 100-s epochs)

    def __init__(self, say=print, time_limit: float | None = None, start: float | None = None,
                 clock=None, meta: dict | None = None):
        import time

        self.asked, self._say, self._old = False, say, {}
        self.meta = meta or {}     # more of each checkpoint's header meta (the run's digest)
        self._clock = clock or time.monotonic
        self.time_limit = time_limit
        self._start = self._mark = self._clock() if start is None else start
        self._save_s, self._saving = 0.0, False

    def _handle(self, signum, frame):
        if self._saving:                   # the save runs on; the run stops after it
            self.asked = True
            self._say("stop asked: finishing the checkpoint save first")
            return
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True
        self._say("stop asked: finishing this epoch, then saving a checkpoint (again to abort)")

    def end_epoch(self, out, state, epoch: int, epochs: int, every: int) -> bool:
        """After ``epoch`` (1-based) of ``epochs``: save a checkpoint every ``every`` epochs, at
        the last and when a stop was asked (``every`` 0: never); True when the run stops here."""
        import jax

        from mjxa2.core import checkpoint

        now = self._clock()
        if self.time_limit and not self.asked and epoch < epochs:
            last = now - self._mark
            save = self._save_s or (every and sum(getattr(leaf, "nbytes", 0) for leaf in
                                                  jax.tree.leaves(state)) / self.SAVE_BYTES_PER_S)
            if now - self._start + last + 2 * save > self.time_limit:
                self.asked = True
                self._say(f"time limit {self.time_limit:g} s: another epoch (≈ {last:.0f} s) "
                          f"would end past it")
        if every and (epoch % every == 0 or epoch == epochs or self.asked):
            self._saving = True
            try:
                checkpoint.save_checkpoint(out, state, {"epoch": epoch, **self.meta})
            finally:
                self._saving = False
            self._save_s = self._clock() - now
        self._mark = self._clock()
        if self.asked:
            self._say(f"stopped after epoch {epoch}" + (
                f" (checkpoint {checkpoint.checkpoint_bytes(out) / 1e9:.2f} GB saved in "
                f"{self._save_s:.1f} s); continue with --resume --out {out}" if every
                else " (no checkpoint: --checkpoint-every 0)"))
        return self.asked

    def __enter__(self):
        import signal

        for name in self.SIGNALS:
            sig = getattr(signal, name)
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def use_compilation_cache(default: str = ".jax_cache") -> None:
    """Switch on JAX's persistent compilation cache in ``$JAX_COMPILATION_CACHE_DIR`` (default
    ``./.jax_cache``): a rerun or a resumed run loads its compiled programs instead of compiling."""
    import os
    from pathlib import Path

    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(default).resolve()))
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])

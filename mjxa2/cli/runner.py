"""One training runner for every experiment (A2, UOF, HAC, the GAM policy stage): the run
directory, ``config.json`` and the checks of ``--resume``, and the epoch loop — progress bar,
``metrics.jsonl`` rows, the stop at an epoch's end (``--time-limit``, SIGINT / SIGTERM) and the
checkpoints. An experiment gives its :class:`System`: a name, the config keys a resumption may
change, and ``build``, which makes its :class:`Program` (init, state template, one epoch, the
epoch's report lines). Every check of a run's files runs before anything is compiled; a
failed one exits with code 2 and one line."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

from mjxa2.cli.common import fail

#: config keys that may differ between a run and its resumption
RESUMABLE = frozenset({"epochs", "checkpoint_every", "quiet", "resume", "out"})
#: config keys recorded from the build (task and agent configs, versions), not the command line
RECORDED = frozenset({"env", "agent_config", "versions"})


@dataclasses.dataclass(frozen=True)
class Program:
    """What the runner needs of a built experiment. ``init()``: the fresh state (all members);
    ``template()``: its shapes and dtypes (``jax.eval_shape``, nothing compiled);
    ``epoch(state, i)``: epoch ``i`` (0-based) → ``(state, metrics)``, the metrics on the host
    with their ``env_steps`` (:func:`host_metrics`); ``report(i, metrics)``: the lines printed
    after it; ``title``: the line printed before the first epoch; ``place(state)``: the state
    put on the devices; ``summary(out)``: the last line printed (None: none)."""

    init: Callable[[], Any]
    template: Callable[[], Any]
    epoch: Callable[[Any, int], tuple[Any, dict]]
    report: Callable[[int, dict], list[str]]
    title: str
    place: Callable[[Any], Any] = lambda state: state
    summary: Callable[[Path], str | None] = lambda out: None


@dataclasses.dataclass(frozen=True)
class System:
    """One experiment's command line. ``prog``: its name in error lines; ``stem(config)``: the
    default run directory's name before its time stamp; ``build(config, out)``: its
    :class:`Program`, called after :func:`run_dir` (it records ``env`` / ``agent_config`` in
    ``config`` and may exit 2 before compiling); ``resumable``: the config keys a resumption
    may change; ``legacy``: the ``run`` entries a run recorded before they existed ran with."""

    prog: str
    stem: Callable[[dict], str]
    build: Callable[[dict, Path], Program]
    resumable: frozenset = RESUMABLE
    legacy: dict = dataclasses.field(default_factory=dict)


def run_dir(system: System, config: dict, out: str | None, resume: bool,
            physics_impl: str = "auto") -> Path:
    """The run directory: ``out``, else ``runs/<stem>-<time>``. Exits 2 where ``out`` is not a
    directory, where a new run would overwrite one, or where ``resume`` finds no run or
    another one (:func:`check_resumed_config`)."""
    if out is None:
        if resume:
            fail(system.prog, "--resume needs --out RUN_DIR")
        return Path("runs") / f"{system.stem(config)}-{time.strftime('%Y%m%d-%H%M%S')}"
    path = Path(out)
    check_out(system.prog, path)
    if resume:
        check_resumed_config(system.prog, path, config, physics_impl,
                             system.resumable | RECORDED, legacy=system.legacy)
    elif path.exists() and any(path.iterdir()):
        fail(system.prog, f"{path} already holds a run; choose another --out or pass --resume")
    return path


def host_metrics(m: dict) -> dict:
    """An epoch's metrics on the host, ``env_steps`` as the members' mean."""
    import jax
    import numpy as np

    m = jax.device_get(m)
    return {**m, "env_steps": int(np.mean(m["env_steps"]))}


def on_host(train_epoch):
    """``epoch(state, i)`` of a ``train_epoch(state) → (state, metrics)``: the metrics on the
    host (:func:`host_metrics`)."""
    def epoch(state, i):
        state, m = train_epoch(state)
        return state, host_metrics(m)
    return epoch


def versions() -> dict:
    """Where a run ran: the jax version, the device kind and count."""
    import jax

    return {"jax": jax.__version__, "device": str(jax.devices()[0].device_kind),
            "n_devices": jax.device_count()}


def train(system: System, config: dict, args, time_limit: float = 0.0,
          started: float | None = None) -> int:
    """Run ``config`` (validated) under ``system``: ``args`` gives ``out``, ``resume``,
    ``quiet`` and ``physics_impl``; ``time_limit`` counts from ``started`` (default: now).
    Every file ``--resume`` reads is checked and the state read before anything is
    compiled."""
    from mjxa2.cli import common as cli
    from mjxa2.core import checkpoint, metrics, runfiles

    started = time.monotonic() if started is None else started
    out = run_dir(system, config, args.out, args.resume, getattr(args, "physics_impl", "auto"))
    cli.use_compilation_cache()
    program = system.build(config, out)
    config["versions"] = versions()
    start = 0
    if args.resume:
        template = program.template()
        start, nothing = check_resume(system.prog, out, config, template, config["epochs"])
        if nothing:
            print(f"{out} has finished its {start} epochs: nothing to do (the run is left as "
                  "it is; give more --epochs to continue)")
            return 0
    print(program.title + f", {config['epochs']} epochs → {out}")
    print("config:", {k: v for k, v in config.items() if k != "members"})
    if args.resume:
        state = checkpoint.load_checkpoint(out, template)
        check_state_epoch(system.prog, out, state, start)
        metrics.truncate_metrics(out, start)
        print(f"resumed from epoch {start}")
    else:
        state = program.init()
    runfiles.save_config(out, config)
    run_epochs(out, program.place(state), start, config["epochs"], program.epoch,
               program.report, every=config["checkpoint_every"], progress=not args.quiet,
               time_limit=time_limit, started=started, meta={"run": runfiles.run_digest(config)})
    line = program.summary(out)
    if line:
        print(line)
    return 0


def run_epochs(out: Path, state, start: int, epochs: int, epoch, report, *, every: int = 1,
               progress: bool = True, say=None, time_limit: float = 0.0,
               started: float | None = None, meta: dict | None = None, wall0: float = 0.0,
               metrics: str | None = None, checkpoint: str | None = None,
               again: str | None = None):
    """Epochs ``start + 1 … epochs`` of ``epoch(state, i) → (state, metrics)``: each appends its
    row (``epoch``, ``env_steps``, ``wall_s`` — seconds since this call, plus ``wall0`` — and the
    rest of its metrics) to ``out/metrics``, prints ``report(i, metrics)`` and ends at
    :meth:`StopAtEpochEnd.end_epoch` (a checkpoint ``out/checkpoint`` every ``every`` epochs, at
    the last and on a stop; ``meta`` goes into its header). ``say``: the printer (default
    ``tqdm.write`` under the progress bar); ``again``: how to go on after a stop. Returns
    ``(state, stopped early)``."""
    from tqdm import tqdm

    from mjxa2.core import checkpoint as checkpoint_files, metrics as metric_files

    metrics = metrics or metric_files.METRICS
    checkpoint = checkpoint or checkpoint_files.CHECKPOINT
    say = say or tqdm.write
    t0 = time.time() - wall0
    bar = tqdm(range(start, epochs), initial=start, total=epochs, desc="epochs",
               disable=not progress, dynamic_ncols=True)
    stop = StopAtEpochEnd(say=say, time_limit=time_limit, start=started, meta=meta,
                          name=checkpoint, again=again)
    with stop:
        for i in bar:
            state, m = epoch(state, i)
            row = {"epoch": i + 1, "env_steps": m["env_steps"],
                   "wall_s": round(time.time() - t0, 2),
                   **{k: v for k, v in m.items() if k != "env_steps"}}
            metric_files.append_metrics(out, row,
                                        *([metrics] if metrics != metric_files.METRICS else []))
            for line in report(i, m):
                say(line)
            if stop.end_epoch(out, state, i + 1, epochs, every,
                              wall_s=round(time.time() - t0, 2)):
                break
    bar.close()
    return state, stop.asked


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


def check_out(prog: str, out) -> None:
    """Exit 2 where ``--out`` names something that is not a directory (or under a file)."""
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
                 clock=None, meta: dict | None = None, name: str | None = None,
                 again: str | None = None):
        self.asked, self._say, self._old = False, say, {}
        self.again = again         # how to go on after a stop (default: --resume --out OUT)
        self.meta = meta or {}     # more of each checkpoint's header meta (the run's digest)
        self.name = name           # the checkpoint's file name (default io.CHECKPOINT)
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

    def end_epoch(self, out, state, epoch: int, epochs: int, every: int, **meta) -> bool:
        """After ``epoch`` (1-based) of ``epochs``: save a checkpoint every ``every`` epochs, at
        the last and when a stop was asked (``every`` 0: never), ``meta`` added to its header;
        True when the run stops here."""
        import jax

        from mjxa2.core import checkpoint

        name, now = self.name or checkpoint.CHECKPOINT, self._clock()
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
                checkpoint.save_checkpoint(out, state, {"epoch": epoch, **self.meta, **meta}, name)
            finally:
                self._saving = False
            self._save_s = self._clock() - now
        self._mark = self._clock()
        if self.asked:
            self._say(f"stopped after epoch {epoch}" + (
                f" (checkpoint {checkpoint.checkpoint_bytes(out, name) / 1e9:.2f} GB saved in "
                f"{self._save_s:.1f} s); continue with {self.again or f'--resume --out {out}'}"
                if every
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



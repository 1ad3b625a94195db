"""Damaged run directories and bad paths: exit code 2, one line naming the file and the problem,
the run directory byte-identical afterwards, nothing lowered or compiled before the message; a
run killed (SIGKILL) during an epoch and during a checkpoint write resumes to exactly the
metrics of an uninterrupted run; a checkpoint restores by tree path (docs/reliability.md)."""

import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import eval as eval_cli  # noqa: E402
import train  # noqa: E402

# GridDoorKey-15, one member, 2 cycles of 4 episodes: seconds per epoch; the 400000-transition
# ring makes the checkpoint ≈ 20 MB, so that its write lasts long enough to be killed in
LITTLE = ["--cycles", "2", "--episodes", "4", "--updates-per-cycle", "8", "--test-episodes", "4",
          "--buffer", "400000", "--seeds", "1", "--quiet", "--checkpoint-every", "1"]
EPOCHS = 3
LOWERED = "/jax/core/compile/jaxpr_to_mlir_module_duration"


@contextlib.contextmanager
def lowerings():
    """Count the programs JAX lowers (the step before every compilation, cache hit or not)
    inside the block."""
    from jax import monitoring

    n = [0]

    def listen(name, *args, **kwargs):
        n[0] += name == LOWERED

    monitoring.register_event_duration_secs_listener(listen)
    try:
        yield n
    finally:
        monitoring.unregister_event_duration_listener(listen)


def snapshot(run: Path) -> dict:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def refused(capsys, main, argv, match, run: Path | None = None) -> str:
    """``main(argv)`` exits 2 with one stderr line containing ``match``, lowers nothing and
    leaves ``run`` byte-identical."""
    before = snapshot(run) if run is not None else None
    capsys.readouterr()
    with lowerings() as n, pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2, err
    assert len(err) == 1 and match in err[0], err
    assert n[0] == 0, f"{n[0]} program(s) lowered before the message"
    if run is not None:
        assert snapshot(run) == before, "the run directory changed"
    return err[0]


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    """A finished 3-epoch run (checkpoint every epoch): the uninterrupted reference."""
    run = tmp_path_factory.mktemp("ref") / "run"
    assert train.main(LITTLE + ["--epochs", str(EPOCHS), "--out", str(run)]) == 0
    return run


@pytest.fixture
def run(done_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(done_run, copy)
    return copy


def resume(run: Path, epochs: int = EPOCHS + 1, extra=()):
    return LITTLE + ["--epochs", str(epochs), "--out", str(run), "--resume", *extra]


# --- damaged files --------------------------------------------------------------------------
def _cut(path: Path, keep: float):
    raw = path.read_bytes()
    path.write_bytes(raw[:int(len(raw) * keep)])


@pytest.mark.slow
@pytest.mark.parametrize("damage, match", [
    ("truncated", "truncated at leaf"),
    ("random", "not an mjxa2 checkpoint"),
    ("empty", "checkpoint.npys: empty"),
    ("old_format", "not an mjxa2 checkpoint"),
    ("trailing", "bytes after the last leaf"),
])
def test_resume_refuses_a_damaged_checkpoint(capsys, run, damage, match):
    ck = run / "checkpoint.npys"
    if damage == "truncated":
        _cut(ck, 0.6)
    elif damage == "random":
        ck.write_bytes(np.random.default_rng(0).bytes(4096))
    elif damage == "empty":
        ck.write_bytes(b"")
    elif damage == "old_format":      # the leaves alone, in tree order (no header of paths)
        import jax
        from mjxa2.core import checkpoint
        state = checkpoint.load_checkpoint(run, _template(run))
        with open(ck, "wb") as f:
            for leaf in jax.tree.leaves(state):
                np.save(f, np.asarray(leaf))
    else:
        ck.write_bytes(ck.read_bytes() + b"\0")
    line = refused(capsys, train.main, resume(run), match, run)
    assert str(ck) in line


def _template(run: Path):
    from mjxa2.cli import common as cli
    from mjxa2.core import runfiles
    from mjxa2.a2 import loop
    from mjxa2.agents import make

    cfg = runfiles.load_config(run)
    env = cli.make_env(cfg)
    init, _ = loop.vmapped(env, make(cfg["agent"], env), cli.run_config(cfg))
    return cli.a2_template(init, cfg["members"])


@pytest.mark.slow
def test_resume_refuses_a_checkpoint_of_another_run(capsys, run, tmp_path):
    """Another run's checkpoint copied in: refused by its shapes (another member count) or,
    of the same shapes (another seed), by the run digest in its header."""
    cfg = json.loads((run / "config.json").read_text())
    other = tmp_path / "seed1"
    other.mkdir()
    shutil.copy(run / "checkpoint.npys", other)
    shutil.copy(run / "metrics.jsonl", other)
    (other / "config.json").write_text(json.dumps(
        {**cfg, "seeds": [1], "members": [{**cfg["members"][0], "seed": 1}]}))
    refused(capsys, train.main, resume(other, extra=["--seed-start", "1"]),
            "another run's checkpoint", other)
    two = tmp_path / "two_seeds"
    shutil.copytree(other, two)
    (two / "config.json").write_text(json.dumps(
        {**cfg, "seeds": [0, 1], "members": [cfg["members"][0], {**cfg["members"][0], "seed": 1}]}))
    refused(capsys, train.main, [*resume(two), "--seeds", "2"], "in the file, the run's state has",
            two)


@pytest.mark.slow
@pytest.mark.parametrize("damage, match", [
    ("garbage", "metrics.jsonl: line 2 is not valid JSON"),
    ("half_line", "metrics.jsonl: line 3 is a half-written last line"),
    ("missing_epoch", "metrics.jsonl: 1 epoch(s), the checkpoint has 3"),
    ("not_a_row", "metrics.jsonl: line 1 is not a metrics row"),
])
def test_resume_and_eval_refuse_damaged_metrics(capsys, run, damage, match):
    m = run / "metrics.jsonl"
    lines = m.read_text().splitlines()
    if damage == "garbage":
        lines[1] = "garbage {"
    elif damage == "half_line":
        lines[2] = lines[2][:len(lines[2]) // 2]
    elif damage == "missing_epoch":
        lines = lines[:1]
    else:
        lines[0] = "[1, 2]"
    m.write_text("\n".join(lines) + ("" if damage == "half_line" else "\n"))
    refused(capsys, train.main, resume(run), match, run)
    if damage != "missing_epoch":             # eval.py reads runs of any epoch count
        refused(capsys, eval_cli.main, [str(run), "--figure", str(run.parent / "f.png")], match,
                run)


@pytest.mark.slow
@pytest.mark.parametrize("content, match", [
    (lambda t: t[:len(t) // 2], "config.json: not valid JSON"),
    (lambda t: "", "config.json: empty"),
    (lambda t: "[1, 2]", "config.json: not a run config"),
])
def test_resume_and_eval_refuse_a_damaged_config(capsys, run, content, match):
    c = run / "config.json"
    c.write_text(content(c.read_text()))
    refused(capsys, train.main, resume(run), match, run)
    refused(capsys, eval_cli.main, [str(run), "--figure", str(run.parent / "f.png")], match, run)
    refused(capsys, eval_cli.main, [str(run), "--memory"], match, run)


@pytest.mark.slow
def test_uof_and_gam_refuse_damaged_files_and_paths(capsys, tmp_path):
    """The UOF / HAC and GAM command lines: a truncated config.json, a truncated checkpoint
    and a damaged metrics.json are named; --out a regular file is refused. (The task is built
    once first: an MJX task's constructor runs a few eager jnp ops, each compiled at its first
    use in a process, milliseconds; what is counted is what the command lowers beyond them.)"""
    import envs_mjx

    envs_mjx.make("uof_task1")
    run = tmp_path / "uof"
    run.mkdir()
    (run / "config.json").write_text('{"experiment": "uof", "task": "uof_')
    (run / "checkpoint.npys").write_bytes(b"\x93NUMPY")
    uof = ["uof", "--task", "1", "--cycles", "1", "--episodes", "2", "--updates", "2",
           "--test-episodes", "2", "--buffer", "2000", "--seeds", "1", "--quiet", "--out", str(run)]
    refused(capsys, train.main, uof + ["--resume"], "config.json: not valid JSON", run)
    from mjxa2.cli import uof as cli_uof
    config = cli_uof.validate(cli_uof.build_parser().parse_args(uof[1:]))
    (run / "config.json").write_text(json.dumps(config))
    refused(capsys, train.main, uof + ["--resume"], "checkpoint.npys: not an mjxa2 checkpoint", run)
    (tmp_path / "file").write_text("x")
    for argv in (uof[:-1], ["hac", *uof[1:-1]]):
        refused(capsys, train.main, argv + [str(tmp_path / "file")], "is a file, not a directory")
    refused(capsys, train.main, ["gam", "--hooks", "2C", "--out", str(tmp_path / "file" / "x")],
            "is a file, not a directory")
    gam = tmp_path / "gam"
    gam.mkdir()
    (gam / "grasps.npz").write_bytes(b"")
    (gam / "config.json").write_text('{"hooks": "2C"}')
    (gam / "metrics.json").write_text('{"data": {"stable"')
    refused(capsys, train.main, ["gam", "--hooks", "2C", "--stage", "policy", "--out", str(gam)],
            "metrics.json: not valid JSON", gam)


@pytest.mark.slow
def test_bad_paths_and_limits(capsys, run, tmp_path):
    """--out a regular file (or under one); a ring smaller than one cycle's episodes (each slot
    written at most once per insert); --resume to fewer epochs than done is refused, to as many
    does nothing — the run left as it is either way."""
    f = tmp_path / "file"
    f.write_text("not a run\n")
    refused(capsys, train.main, LITTLE + ["--out", str(f)], f"{f} is a file, not a directory")
    refused(capsys, train.main, LITTLE + ["--out", str(f / "run")], "is a file, not a directory")
    assert f.read_text() == "not a run\n"
    refused(capsys, train.main, LITTLE + ["--buffer", "159"],
            "--buffer must hold one cycle's episodes: >= --episodes × episode length = 4 × 40")
    refused(capsys, train.main, ["uof", "--episodes", "4", "--buffer", "99"],
            "--buffer must hold one cycle's transitions: >= --episodes × episode length = 100")
    refused(capsys, train.main, ["hac", "--episodes", "4", "--buffer", "299"],
            "3 × --episodes × episode length = 300")
    refused(capsys, train.main, resume(run, epochs=1),
            "--resume --epochs 1: " + str(run) + " has finished 3 epochs", run)
    before = snapshot(run)
    with lowerings() as n:
        assert train.main(resume(run, epochs=EPOCHS)) == 0
    assert n[0] == 0 and snapshot(run) == before
    assert "nothing to do" in capsys.readouterr().out


def test_a_checkpoint_restores_by_tree_path(tmp_path):
    """Two leaves of the same shape swapped in the state's structure (a refactor reordering
    fields) restore each under its own name, where restoring by position would swap them
    silently; a renamed leaf is refused, naming it."""
    import jax.numpy as jnp
    from flax import struct
    from mjxa2.core import checkpoint, runfiles

    @struct.dataclass
    class Old:
        mean: jnp.ndarray
        std: jnp.ndarray

    @struct.dataclass
    class Reordered:
        std: jnp.ndarray
        mean: jnp.ndarray

    @struct.dataclass
    class Renamed:
        mean: jnp.ndarray
        scale: jnp.ndarray

    checkpoint.save_checkpoint(tmp_path, Old(mean=jnp.zeros(3), std=jnp.ones(3)))
    back = checkpoint.load_checkpoint(tmp_path, Reordered(std=jnp.zeros(3), mean=jnp.zeros(3)))
    np.testing.assert_array_equal(back.mean, np.zeros(3))
    np.testing.assert_array_equal(back.std, np.ones(3))
    with pytest.raises(runfiles.RunFileError, match=r"the run's state has '\.scale', the file has not; "
                                              r"the file has '\.std', the run's state has not"):
        checkpoint.load_checkpoint(tmp_path, Renamed(mean=jnp.zeros(3), scale=jnp.zeros(3)))


def test_atomic_writes_leave_the_old_file_when_a_write_fails(tmp_path, monkeypatch):
    """A write that dies part-way (here: raises after some bytes) leaves the previous file
    byte-identical and no temporary file; appending a metrics row rewrites the file whole."""
    from mjxa2.core import checkpoint, metrics, runfiles

    runfiles.save_config(tmp_path, {"a": 1})
    metrics.append_metrics(tmp_path, {"epoch": 1, "x": 0.5})
    checkpoint.save_checkpoint(tmp_path, {"w": np.arange(4.0)}, {"epoch": 1})
    before = snapshot(tmp_path)

    def dies(f):
        f.write(b"partial")
        raise OSError("disk full")

    for name in ("config.json", "metrics.jsonl", "checkpoint.npys"):
        with pytest.raises(OSError):
            runfiles.atomic_write(tmp_path / name, dies)
    assert snapshot(tmp_path) == before
    metrics.append_metrics(tmp_path, {"epoch": 2, "x": 0.25})
    assert [r["epoch"] for r in metrics.load_metrics(tmp_path)] == [1, 2]


# --- SIGKILL at random moments ----------------------------------------------------------------
def _start(run: Path, epochs: int, resume_: bool):
    argv = LITTLE + ["--epochs", str(epochs), "--out", str(run)] + (["--resume"] if resume_ else [])
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *argv], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _rows(run: Path) -> int:
    m = run / "metrics.jsonl"
    return len(m.read_text().splitlines()) if m.exists() else 0


def _kill_when(proc, ready, fast=lambda: True, timeout=300.0):
    """SIGKILL ``proc`` as soon as ``ready()`` (polled every 0.5 ms while ``fast()``, else every
    10 ms); False if it ended first."""
    t = time.time()
    while proc.poll() is None:
        if ready():
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        if time.time() - t > timeout:
            proc.kill()
            raise AssertionError("the run took too long")
        time.sleep(0.0005 if fast() else 0.01)
    return False


@pytest.mark.slow
def test_sigkill_during_a_checkpoint_write_and_an_epoch_then_resume_is_exact(done_run, tmp_path):
    """A run killed while writing its epoch-2 checkpoint (its temporary file on disk) keeps
    the epoch-1 checkpoint whole; resumed and killed again at a random moment of its next
    epoch (after its second, within an epoch's time), then resumed to the end, it has the
    uninterrupted run's metrics bit for bit."""
    from mjxa2.core import checkpoint, metrics, runfiles

    run = tmp_path / "killed"
    tmp = run / (checkpoint.CHECKPOINT + ".tmp")
    proc = _start(run, EPOCHS, False)
    # the second save: a checkpoint exists and its successor is being written (the checkpoint is
    # looked at first: a temporary file seen before it could be the first save's, renamed between
    # the two looks)
    caught = _kill_when(proc, lambda: (run / checkpoint.CHECKPOINT).exists() and tmp.exists(),
                        fast=lambda: (run / checkpoint.CHECKPOINT).exists())
    assert caught, f"the run ended before its second checkpoint write: {proc.stderr.read()[-2000:]}"
    assert checkpoint.read_checkpoint_meta(run)["epoch"] == 1      # the old checkpoint, whole
    assert _rows(run) == 2                                 # epoch 2's row, before its save
    wall = [r["wall_s"] for r in metrics.load_metrics(done_run)]   # epoch 2's save + epoch 3
    delay = random.Random(os.urandom(8)).uniform(0.0, 0.8 * (wall[2] - wall[1]))
    proc = _start(run, EPOCHS, True)
    seen = {}

    def during_epoch_3():
        rows = _rows(run)
        if rows == 1:
            seen["truncated"] = True               # resumed: metrics cut back to epoch 1
        elif rows == 2 and seen.get("truncated") and "t" not in seen:
            seen["t"] = time.time()                # epoch 2 done: epoch 3 (or the save) next
        return "t" in seen and time.time() - seen["t"] > delay

    assert _kill_when(proc, during_epoch_3, fast=lambda: "truncated" in seen), (
        f"the resumed run ended before its kill ({delay:.2f} s into epoch 3)")
    runfiles.load_config(run), metrics.load_metrics(run)                  # whole, whatever the moment
    assert train.main(LITTLE + ["--epochs", str(EPOCHS), "--out", str(run), "--resume"]) == 0
    assert strip(metrics.load_metrics(run)) == strip(metrics.load_metrics(done_run)), f"delay {delay:.2f} s"

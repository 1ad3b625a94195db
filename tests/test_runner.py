"""mjxa2.cli.runner on a fake experiment (a counter, no program compiled): a resumed run equals a
straight one, a resumption drops the metrics rows its checkpoint has not seen, a time limit
stops at an epoch's end with a checkpoint, and another run's directory is refused."""

import json
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest

from mjxa2.core import checkpoint, metrics, runfiles
from mjxa2.cli import runner


class State(NamedTuple):
    w: np.ndarray
    epoch: np.ndarray


def fresh() -> State:
    return State(np.zeros(3, np.float32), np.zeros((), np.int32))


def build(config: dict, out) -> runner.Program:
    config["env"] = {"size": 3}

    def epoch(state, i):
        state = State(state.w + np.float32(config["lr"]), state.epoch + 1)
        return state, runner.host_metrics({"env_steps": np.array([10, 30]) * int(state.epoch),
                                           "success": float(state.w.mean())})

    return runner.Program(init=fresh, template=fresh, epoch=epoch, title="fake",
                          report=lambda i, m: [f"epoch {i + 1} success {m['success']:.2f}"])


SYSTEM = runner.System(prog="fake.py", stem=lambda c: "fake", build=build)


def train(out, epochs, resume=False, lr=0.5, every=1, **kw):
    config = {"lr": lr, "epochs": epochs, "checkpoint_every": every}
    args = SimpleNamespace(out=str(out), resume=resume, quiet=True, physics_impl="auto")
    return runner.train(SYSTEM, config, args, **kw)


def rows(out):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in metrics.load_metrics(out)]


def refused(capsys, match, *args, **kw):
    with pytest.raises(SystemExit) as e:
        train(*args, **kw)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and match in err[0], err


def test_a_resumed_run_equals_a_straight_one(tmp_path, capsys):
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert train(straight, 4) == 0
    assert train(split, 2) == 0 and train(split, 4, resume=True) == 0
    assert rows(split) == rows(straight)
    assert [r["epoch"] for r in rows(split)] == [1, 2, 3, 4]
    assert rows(split)[-1] == {"epoch": 4, "env_steps": 80, "success": 2.0}
    saved = json.loads((split / runfiles.CONFIG).read_text())
    assert saved["lr"] == 0.5 and saved["env"] == {"size": 3} and "versions" in saved
    assert "nothing to do" not in capsys.readouterr().out
    assert train(split, 4, resume=True) == 0
    assert "nothing to do" in capsys.readouterr().out


def test_resume_drops_the_rows_the_checkpoint_has_not_seen(tmp_path):
    run = tmp_path / "run"
    assert train(run, 3, every=2) == 0          # checkpoints after epochs 2 and 3 (the last)
    metrics.append_metrics(run, {"epoch": 4, "env_steps": 0, "success": -1.0})   # killed mid-save
    assert train(run, 5, every=2, resume=True) == 0
    assert [r["epoch"] for r in rows(run)] == [1, 2, 3, 4, 5]
    assert rows(run)[3]["success"] == 2.0 and checkpoint.read_checkpoint_meta(run)["epoch"] == 5


def test_a_time_limit_stops_at_an_epoch_end_with_a_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    assert train(run, 5, every=0, time_limit=1e-9) == 0
    assert "no checkpoint" in capsys.readouterr().out and not checkpoint.has_checkpoint(run)
    run = tmp_path / "saved"
    assert train(run, 5, every=3, time_limit=1e-9) == 0
    out = capsys.readouterr().out
    assert "stopped after epoch 1" in out and f"--resume --out {run}" in out
    assert len(rows(run)) == 1 and checkpoint.read_checkpoint_meta(run)["epoch"] == 1
    state, stopped = runner.run_epochs(run, fresh(), 0, 2, build({"lr": 1.0}, run).epoch,
                                       lambda i, m: [], progress=False, say=lambda s: None,
                                       metrics="other.jsonl", checkpoint="other.npys",
                                       meta={"tag": 7})
    assert not stopped and int(state.epoch) == 2
    assert checkpoint.read_checkpoint_meta(run, "other.npys")["tag"] == 7
    assert [r["epoch"] for r in metrics.load_metrics(run, "other.jsonl")] == [1, 2]


def test_another_run_or_no_run_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    assert train(run, 2) == 0
    refused(capsys, "holds a different run (differs in: lr)", run, 3, resume=True, lr=0.25)
    refused(capsys, "already holds a run", run, 3)
    refused(capsys, "no run with a checkpoint", tmp_path / "none", 3, resume=True)
    refused(capsys, "has finished 2 epochs", run, 1, resume=True)
    (tmp_path / "file").write_text("")
    refused(capsys, "is a file, not a directory", tmp_path / "file" / "run", 2)
    with pytest.raises(SystemExit):
        runner.run_dir(SYSTEM, {}, None, True)
    assert capsys.readouterr().err.strip() == "fake.py: error: --resume needs --out RUN_DIR"

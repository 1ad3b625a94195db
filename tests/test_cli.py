"""train.py / eval.py: bad input fails fast with exit code 2 and one line; a run stopped by SIGINT
saves a checkpoint at the end of its epoch; a run resumes to
exactly the metrics of an uninterrupted run; eval.py tabulates and plots runs."""

import json
import os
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
from mjxa2.cli import common as cli  # noqa: E402

TINY = ["--cycles", "2", "--episodes", "4", "--updates-per-cycle", "8", "--test-episodes", "4",
        "--buffer", "4000", "--seeds", "1", "--quiet"]


def fails(capsys, argv, match):
    with pytest.raises(SystemExit) as e:
        train.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert match in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("argv, match", [
    (["sweep"], "valid: a2"),
    (["--task", "gridworld"], "grid_door_key_15, grid_door_key_25, grid_door_key_35"),
    (["--agent", "ppo"], "valid agents: dqn, ddpg, sac"),
    (["--agent", "sac"], "agent sac needs a continuous-action task"),
    (["--variant", "ae"], "valid variants: vanilla, ad, adae"),
    (["--eta", "1.5"], "--eta 1.5 is out of range [0.0, 1.0]"),
    (["--tau-s", "0"], "--tau-s 0.0 is out of range (0.0, 1.0]"),
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--grid", "eta=0.5,2"], "eta=2.0 is out of range"),
    (["--grid", "gamma=0.9"], "NAME in eta, tau_s, lr"),
    (["--her", "past"], "valid: future, final, episode, random"),
    (["--success-average", "median"], "valid: polyak, mean"),
    (["--subgoal-eval", "all"], "valid: chain, direct"),
    (["--resume"], "--resume needs --out"),
    (["--substeps", "6"], "apply to the gripper tasks; valid: block_stack"),
    (["--task", "chest_push", "--agent", "ddpg", "--solver", "2"], "--solver takes IT/LS"),
    (["--task", "chest_push", "--agent", "ddpg", "--substeps", "0"], "--substeps must be >= 1"),
    (["--task", "chest_push", "--agent", "ddpg", "--finger-shape", "cube"],
     "unknown --finger-shape 'cube'; valid: capsule, box"),
    (["--task", "chest_push", "--agent", "ddpg", "--finger-shape", "box", "--finger-pad", "0.0125"],
     "--finger-pad applies to capsule fingers, not to --finger-shape box"),
    (["--finger-shape", "box"], "--finger-shape / --solver-loop / --physics-impl apply to"),
    (["--epochs", "0"], "--epochs must be >= 1"),
    (["--buffer", "0"], "--buffer must be >= 1"),
    (["--seeds", "x"], "invalid int value"),
    (["--time-limit", "-5"], "--time-limit must be >= 0 seconds"),
    (["--also", "variant=ad eta=2"], "eta=2.0 is out of range"),
    (["--also", ""], "--also takes a quoted block"),
])
def test_bad_input(capsys, argv, match):
    fails(capsys, argv, match)


@pytest.mark.parametrize("argv, match", [
    (["uof", "--task", "9"], "valid: 1, 2, 3, 4, pyramid, rotation, rbs1, rbs2"),
    (["uof", "--mode", "joint"], "valid: parallel, separate"),
    (["uof", "--demo", "1.5"], "--demo must lie in [0, 1]"),
    (["uof", "--grid", "demo=0,2"], "--grid demo values must lie in [0, 1]"),
    (["uof", "--grid", "eta=0.5"], "NAME in demo, ae"),
    (["uof", "--grid", "ae=0.5"], "must be 0 or 1"),
    (["uof", "--pretrain-epochs", "0"], "--pretrain-epochs must be >= 1"),
    (["uof", "--resume"], "--resume needs --out"),
    (["uof", "--seeds", "0"], "--seeds must be >= 1"),
    (["uof", "--seed-start", "-1"], "--seed-start must be >= 0"),
    (["uof", "--high", "flat"], "valid: universal, separated"),
    (["hac", "--mode", "separate", "--epochs", "400"], "hac trains both of its levels"),
    (["hac", "--grid", "ae=1,0"], "hac has no adaptive exploration"),
    (["hac", "--horizon", "0"], "--horizon must be >= 1"),
    (["hac", "--task", "7"], "valid: 1, 2, 3, 4"),
    (["uof", "--time-limit", "-1"], "--time-limit must be >= 0 seconds"),
    (["uof", "--also", ""], "--also takes a quoted block"),
    (["hac", "--also", "ae=0"], "hac has no adaptive exploration"),
    (["uof", "--grid", "trivial=0,2"], "--grid trivial values must be 0 or 1"),
    (["hac", "--no-trivial-segments"], "hac has no option segments"),
    (["hac", "--sample-by", "transitions"], "hac has no option segments"),
    (["uof", "--sample-by", "episodes"], "valid: rows, transitions"),
    (["hac", "--grid", "sample=1,0"], "hac has no option segments"),
    (["uof", "--substeps", "0"], "--substeps must be >= 1"),
    (["uof", "--finger-kp", "0"], "--finger-kp must be > 0"),
    (["uof", "--finger-pad", "0.05"], "--finger-pad must be in [0, 0.03]"),
    (["uof", "--finger-shape", "sphere"], "valid: capsule, box"),
    (["hac", "--solver", "2"], "--solver takes IT/LS"),
    (["uof", "--solver-loop", "scan"], "valid: while, fixed"),
])
def test_uof_bad_input(capsys, argv, match):
    fails(capsys, argv, match)


@pytest.mark.slow
def test_uof_physics_options_reach_the_env():
    from mjxa2.cli import common as cli, uof as cli_uof

    config = cli_uof.validate(cli_uof.build_parser().parse_args(
        ["--task", "2", "--substeps", "6", "--solver", "2/4"]))
    assert config["physics"] == {"substeps": 6, "solver": (2, 4), "impl": "jax"}
    sc = cli.make_env(config).scene
    assert (sc.substeps, sc.iterations, sc.ls_iterations) == (6, 2, 4)
    assert abs(sc.timestep * sc.substeps - 0.04) < 1e-12 and sc.finger_max == 0.05  # the task's own
    assert "physics" not in cli_uof.validate(cli_uof.build_parser().parse_args([]))
    config = cli_uof.validate(cli_uof.build_parser().parse_args(["--finger-kp", "1000"]))
    assert config["physics"] == {"substeps": None, "solver": None, "impl": "jax",
                                 "finger_kp": 1000.0}
    env = cli.make_env(config)
    assert (env.scene.finger_kp, env.scene.substeps) == (1000.0, 10)
    assert np.allclose(env.mj_model.actuator_gainprm[:2, 0], 1000.0)   # both fingers' kp
    config = cli_uof.validate(cli_uof.build_parser().parse_args(["--finger-pad", "0.0125"]))
    assert config["physics"] == {"substeps": None, "solver": None, "impl": "jax", "finger_pad_dx": 0.0125}
    m = cli.make_env(config).mj_model
    assert sum(m.geom_bodyid[g] == m.body("finger_l").id for g in range(m.ngeom)) == 2
    config = cli_uof.validate(cli_uof.build_parser().parse_args(["--solver-loop", "fixed"]))
    assert config["physics"] == {"substeps": None, "solver": None, "impl": "jax", "solver_loop": "fixed"}
    assert cli.make_env(config).scene.solver_loop == "fixed"


@pytest.mark.slow
def test_uof_goal_and_row_rules_are_member_parameters():
    """The three task-1 rules (sampled goals without / with trivial-segment rows, the end goal
    only) as grid points of one program; the flags set the base point (trivial rows,
    as the authors' code; batches by segment unless --sample-by transitions);
    configs written before
    the rules were per member read as the code that wrote them."""
    from mjxa2.cli import uof as cli_uof
    from mjxa2.uof import runs

    parse = lambda argv: cli_uof.validate(cli_uof.build_parser().parse_args(argv))
    config = parse(["--grid", "trivial=0,1", "--also", "sample=0", "--seeds", "2"])
    assert [(m["seed"], m["sample"], m["trivial"]) for m in config["members"]] == [
        (0, True, False), (1, True, False), (0, True, True), (1, True, True),
        (0, False, True), (1, False, True)]
    assert "sample_goals" not in config["run"]
    hp = runs.member_params(config, 0)
    np.testing.assert_array_equal(hp.sample_goals, [1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(hp.trivial_rows, [0, 0, 1, 1, 1, 1])
    assert config["run"]["sample_by"] == "rows"
    assert parse(["--sample-by", "transitions"])["run"]["sample_by"] == "transitions"
    assert [m["seed"] for m in parse(["--seeds", "2", "--seed-start", "2"])["members"]] == [2, 3]
    m = parse(["--final-goal-only", "--no-trivial-segments"])["members"][0]
    assert (m["sample"], m["trivial"]) == (False, False)
    old = {**config, "members": [{"seed": 0, "demo": 0.75, "ae": True}]}
    for run, sample in (({}, 0), ({"sample_goals": True}, 1)):      # configs without / with it
        hp = runs.member_params({**old, "run": run}, 0)
        assert (float(hp.sample_goals[0]), float(hp.trivial_rows[0])) == (sample, 0)
    import envs_mjx                       # and configs without sample_by batch by option segment
    env = envs_mjx.make("uof_task1")
    legacy = {k: v for k, v in config["run"].items() if k != "sample_by"}
    assert runs.from_config({**config, "run": legacy}, env)[3].sample_by == "rows"
    flat = parse(["--sample-by", "transitions"])
    assert runs.from_config(flat, env)[3].sample_by == "transitions"


@pytest.mark.slow
def test_physics_options_reach_the_env_and_its_saved_config():
    """--substeps keeps the 0.04 s control period; eval.py rebuilds the same scene from config."""
    import dataclasses

    import mujoco

    import envs_mjx

    args = train.build_parser().parse_args(["--task", "block_stack", "--agent", "sac",
                                            "--substeps", "6", "--solver", "2/4"])
    config = train.validate(args)
    assert config["physics"] == {"substeps": 6, "solver": (2, 4), "impl": "jax"}
    env = train.make_env(config)
    sc = env.scene
    assert (sc.substeps, sc.iterations, sc.ls_iterations) == (6, 2, 4)
    assert abs(sc.timestep * sc.substeps - 0.04) < 1e-12
    assert env.mj_model.opt.iterations == 2 and abs(env.mj_model.opt.timestep - 0.04 / 6) < 1e-9
    saved = json.loads(json.dumps(dataclasses.asdict(env.config)))
    assert cli.saved_task_config("block_stack", saved).scene == sc
    assert eval_cli.run_env({**config, "env": saved}).scene == sc
    assert "physics" not in train.validate(train.build_parser().parse_args([]))
    # --finger-shape box: the authors' finger boxes (the A2 tasks' capsule pads dropped)
    config = train.validate(train.build_parser().parse_args(
        ["--task", "chest_pick_and_place", "--agent", "ddpg", "--finger-shape", "box"]))
    assert config["physics"] == {"substeps": None, "solver": None, "impl": "jax",
                                 "finger_shape": "box"}
    box = train.make_env(config)
    assert (box.scene.finger_shape, box.scene.finger_pad_dx) == ("box", 0.0)
    assert box.mj_model.geom_type[box.mj_model.geom("finger_l").id] == mujoco.mjtGeom.mjGEOM_BOX
    box_saved = json.loads(json.dumps(dataclasses.asdict(box.config)))
    assert box_saved["scene"]["finger_shape"] == "box"
    assert cli.saved_task_config("chest_pick_and_place", box_saved).scene == box.scene
    assert eval_cli.run_env({**config, "env": box_saved}).scene == box.scene
    # a run recorded before a field existed gets the value that reproduces it
    for field in ("target", "block_inertia_scaling", "finger_pad_dx", "finger_shape"):
        del saved["scene"][field]
    old = cli.saved_task_config("block_stack", saved).scene
    assert (old.target, old.block_inertia_scaling, old.finger_pad_dx, old.finger_shape) == (
        "tip", 1.0, 0.0, "capsule")
    chest = cli.saved_task_config("chest_push", {"episode_length": 50})
    assert chest.chest_y_range == 0.15 and chest.scene.target == "tip"
    assert envs_mjx.default_config("chest_push").chest_y_range == 0.0


def test_out_and_resume_errors(capsys, tmp_path):
    fails(capsys, ["--resume", "--out", str(tmp_path / "nothing")], "no run with a checkpoint")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    fails(capsys, ["--out", str(run)], "already holds a run")


@pytest.mark.slow
def test_bad_input_exits_before_compiling():
    t = time.time()
    r = subprocess.run([sys.executable, str(ROOT / "train.py"), "--variant", "nope"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "valid variants" in r.stderr and time.time() - t < 60


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.mark.slow
def test_resume_matches_straight_run(tmp_path, capsys, monkeypatch):
    from mjxa2.core import checkpoint, metrics

    straight, split = tmp_path / "straight", tmp_path / "split"
    assert train.main(TINY + ["--epochs", "4", "--out", str(straight)]) == 0
    # SIGINT (as `timeout --signal=INT` sends) during epoch 2 of 3: the run finishes that epoch,
    # saves a checkpoint although --checkpoint-every would not yet, and stops
    append = metrics.append_metrics

    def append_then_interrupt(run_dir, row):
        append(run_dir, row)
        if row["epoch"] == 2:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(metrics, "append_metrics", append_then_interrupt)
    handler = signal.getsignal(signal.SIGINT)     # SIG_IGN where the suite runs in the background
    assert train.main(TINY + ["--epochs", "3", "--checkpoint-every", "5", "--out", str(split)]) == 0
    monkeypatch.setattr(metrics, "append_metrics", append)
    out = capsys.readouterr().out
    assert "stopped after epoch 2 (checkpoint" in out and " GB saved in " in out
    assert len(metrics.load_metrics(split)) == 2 and checkpoint.has_checkpoint(split)
    assert signal.getsignal(signal.SIGINT) == handler   # restored
    # a different run in the same directory is refused
    fails(capsys, TINY + ["--epochs", "4", "--checkpoint-every", "5", "--eta", "0.5", "--out",
                          str(split), "--resume"],
          "holds a different run (differs in: members")
    assert train.main(TINY + ["--epochs", "4", "--checkpoint-every", "5", "--out", str(split),
                              "--resume"]) == 0
    a, b = strip(metrics.load_metrics(straight)), strip(metrics.load_metrics(split))
    assert [r["epoch"] for r in b] == [1, 2, 3, 4]
    assert a == b
    cfg = json.loads((split / "config.json").read_text())
    assert cfg["task"] == "grid_door_key_15" and cfg["members"][0]["seed"] == 0
    row = metrics.load_metrics(split)[-1]
    assert {"epoch", "env_steps", "wall_s", "success", "cap", "subgoal_success"} <= set(row)

    # eval.py: a table with mean ± std and a figure
    fig = tmp_path / "curves.png"
    assert eval_cli.main([str(straight), str(split), "--figure", str(fig)]) == 0
    out = capsys.readouterr().out
    assert "straight" in out and "±" in out and fig.stat().st_size > 10_000


def test_time_limit_stops_before_an_epoch_that_would_overrun_it(tmp_path):
    """--time-limit: stop (and checkpoint) after the last epoch whose successor, judged by the
    latest epoch's duration and checkpoint save time, would end past the limit. The default job
    (default task and epochs) has a limit of its own, that any --time-limit replaces."""
    from mjxa2.core import checkpoint
    from mjxa2.cli import runner

    limit = lambda argv: train.time_limit(train.build_parser().parse_args(argv))
    assert limit([]) == limit(["--resume"]) == train.DEFAULT_JOB_TIME_LIMIT < 600
    assert limit(["--time-limit", "0"]) == 0 and limit(["--time-limit", "7"]) == 7
    assert limit(["--epochs", "12"]) == limit(["--task", "grid_door_key_25"]) == 0

    now = [0.0]
    said = []
    stop = runner.StopAtEpochEnd(say=said.append, time_limit=10.0, clock=lambda: now[0])
    state = {"w": np.arange(3.0)}
    ends = []
    for epoch in range(1, 6):
        now[0] += 3.0                      # each epoch takes 3 s
        if stop.end_epoch(tmp_path, state, epoch, 5, every=0):
            break
        ends.append(epoch)
    # epoch 3 ends at 9 s: a 4th would end at 12 s > 10 s, so the run stops after epoch 3
    assert ends == [1, 2] and epoch == 3 and "time limit 10 s" in said[0]
    assert not checkpoint.has_checkpoint(tmp_path)            # every 0: no checkpoint, said so
    assert "no checkpoint" in said[-1]
    now[0] = 0.0
    stop = runner.StopAtEpochEnd(say=said.append, time_limit=10.0, clock=lambda: now[0])
    for epoch in range(1, 6):
        now[0] += 3.0
        if stop.end_epoch(tmp_path, state, epoch, 5, every=5):
            break
    assert epoch == 3 and checkpoint.has_checkpoint(tmp_path)  # saved on stopping, not every 5 epochs
    # before its first save a run keeps room for one, reckoned from the state's bytes: at 24
    # bytes/s the 24-byte state takes ≈ 1 s, so epoch 2 (6 s) + 3 s + 2 × 1 s > 10 s stops it
    now[0] = 0.0
    stop = runner.StopAtEpochEnd(say=said.append, time_limit=10.0, clock=lambda: now[0])
    stop.SAVE_BYTES_PER_S = 24.0
    for epoch in range(1, 6):
        now[0] += 3.0
        if stop.end_epoch(tmp_path, state, epoch, 5, every=5):
            break
    assert epoch == 2
    # no limit: the last epoch ends the loop, nothing is asked
    stop = runner.StopAtEpochEnd(say=said.append, clock=lambda: 1e9)
    assert not stop.end_epoch(tmp_path, state, 1, 2, every=0)


def test_checkpoint_file_round_trip_and_mismatch(tmp_path):
    """The checkpoint (a header of tree paths, then one .npy record per leaf) restores every
    leaf bit for bit in the template's structure, Python scalars included, with its meta; a
    state of another shape or leaf set is refused by the leaf's path."""
    import jax
    import jax.numpy as jnp
    from mjxa2.core import checkpoint, runfiles

    state = {"w": jnp.arange(6.0).reshape(2, 3), "key": jax.random.PRNGKey(3), "n": 7,
             "done": jnp.array([True, False])}
    checkpoint.save_checkpoint(tmp_path, state, {"epoch": 3})
    back = checkpoint.load_checkpoint(tmp_path, state)
    assert back["n"] == 7 and isinstance(back["n"], int)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(state)):
        assert np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b)
    assert checkpoint.read_checkpoint_meta(tmp_path) == {"epoch": 3}
    with pytest.raises(runfiles.RunFileError, match=r"leaf \['w'\] is float32\[2, 3\] in the file, "
                                              r"the run's state has float32\[3, 3\]"):
        checkpoint.load_checkpoint(tmp_path, {**state, "w": jnp.zeros((3, 3))})
    with pytest.raises(runfiles.RunFileError, match="the run's state has \"\\['x'\\]\", the file has not"):
        checkpoint.load_checkpoint(tmp_path, {**state, "x": jnp.zeros(1)})
    with pytest.raises(runfiles.RunFileError, match="the file has \"\\['w'\\]\", the run's state has not"):
        checkpoint.load_checkpoint(tmp_path, {k: v for k, v in state.items() if k != "w"})
    assert sorted(p.name for p in tmp_path.iterdir()) == [checkpoint.CHECKPOINT]   # no .tmp left


def test_a_signal_during_a_checkpoint_save_lets_the_save_finish(tmp_path, monkeypatch):
    """A stop signal that arrives while a checkpoint is being written (the backstop SIGINT of a
    device call) no longer aborts the save: the checkpoint lands and the run stops after it; a
    second signal outside a save still interrupts at once."""
    from mjxa2.core import checkpoint
    from mjxa2.cli import runner

    said = []
    stop = runner.StopAtEpochEnd(say=said.append, clock=lambda: 0.0)
    stop._handle(None, None)                      # the first signal: stop at the epoch's end
    real_save = checkpoint.save_checkpoint

    def save_hit_by_a_signal(out, state, *meta):
        stop._handle(None, None)                  # arrives mid-save: must not raise
        real_save(out, state, *meta)

    monkeypatch.setattr(checkpoint, "save_checkpoint", save_hit_by_a_signal)
    assert stop.end_epoch(tmp_path, {"w": np.arange(3.0)}, 1, 5, every=5)
    assert checkpoint.has_checkpoint(tmp_path) and "checkpoint save first" in said[1]
    with pytest.raises(KeyboardInterrupt):
        stop._handle(None, None)


@pytest.mark.slow
@pytest.mark.xdist_group("cli_uof")   # the longest test: a worker of its own
def test_uof_run_stops_at_its_time_limit_and_resumes(tmp_path, capsys):
    """The UOF command line's loop end to end: a run whose time limit allows one epoch saves a
    checkpoint after it and stops; --resume continues it to its last epoch; --also adds a
    grid point, which eval.py --select picks; eval.py --test-on tests the policies zero-shot on
    RBS 1 and refuses tasks of other shapes and non-UOF runs."""
    from mjxa2.core import checkpoint, metrics

    run = tmp_path / "uof"
    tiny = ["uof", "--task", "1", "--cycles", "1", "--episodes", "2", "--updates", "2",
            "--test-episodes", "2", "--buffer", "2000", "--seeds", "1", "--epochs", "2",
            "--checkpoint-every", "5", "--quiet", "--also", "demo=0.25", "--out", str(run)]
    assert train.main(tiny + ["--time-limit", "0.001"]) == 0
    out = capsys.readouterr().out
    assert "time limit 0.001 s" in out and "stopped after epoch 1" in out
    assert [r["epoch"] for r in metrics.load_metrics(run)] == [1] and checkpoint.has_checkpoint(run)
    assert train.main(tiny + ["--resume"]) == 0
    assert "resumed from epoch 1" in capsys.readouterr().out
    rows = metrics.load_metrics(run)
    assert [r["epoch"] for r in rows] == [1, 2]
    assert {"success", "low_success", "env_steps"} <= set(rows[-1])
    assert len(rows[-1]["success"]) == 2          # demo 0.75 and, from --also, 0.25
    capsys.readouterr()
    assert eval_cli.main([str(run), "--select", "demo=0.25", "--figure", str(tmp_path / "f.png")]) == 0
    assert [l.split()[:2] for l in capsys.readouterr().out.splitlines()
            if l.startswith("uof ")] == [["uof", "demo=0.25"]]
    # zero-shot (thesis 5.5.4): every member's policies on RBS 1, no training
    assert eval_cli.main([str(run), "--test-on", "rbs1", "--test-episodes", "3"]) == 0
    out = capsys.readouterr().out
    assert "trained on uof_task1 for 2 epoch(s), tested on uof_rbs1" in out
    res = json.loads((run / "test_on_uof_rbs1.json").read_text())
    assert (res["trained_on"], res["test_on"], res["epoch"], res["test_episodes"]) == (
        "uof_task1", "uof_rbs1", 2, 3)
    assert len(res["success"]) == len(res["low_success"]) == 2 == len(res["members"])
    assert all(0 <= x <= 1 and abs(3 * x - round(3 * x)) < 1e-5 for x in res["success"])  # 3 episodes
    assert np.asarray(res["subtask_success"]).shape == (2, 3)
    # the authors' every-goal test: 3 goals of 1 episode each (⌈3 / 3⌉), in the table too
    assert np.asarray(res["success_by_goal"]).shape == (2, 3) and "every goal" in out
    np.testing.assert_allclose(res["success_all_goals"], np.mean(res["success_by_goal"], 1),
                               atol=1e-6)
    assert res["own_task_success"] == rows[-1]["success"]
    assert "success_all_goals" in rows[-1] and "low_success_all_goals" in rows[-1]
    for argv, match in (([str(run), "--test-on", "2"], "valid: 1, rbs1"),
                        ([str(run), "--test-on", "9"], "valid: 1, 2, 3, 4, pyramid"),
                        ([str(run), "--test-episodes", "3"], "need --test-on TASK"),
                        ([str(ROOT / "bench" / "results" / "gdk25_fig4_9b"), "--test-on", "rbs1"],
                         "needs a UOF or HAC run")):
        with pytest.raises(SystemExit) as e:
            eval_cli.main(argv)
        assert e.value.code == 2 and match in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.xdist_group("cli_hac")
def test_hac_run_reports_the_every_goal_tests(tmp_path, capsys):
    """``train.py hac`` end to end on task 1 (one tiny epoch): its tests of every subtask's
    goal (⌈2 / 3⌉ = 1 episode per goal) reach the epoch line and metrics.jsonl; eval.py
    --test-on rbs1 tests its checkpoint zero-shot on RBS 1."""
    from mjxa2.core import metrics

    run = tmp_path / "hac"
    assert train.main(["hac", "--task", "1", "--cycles", "1", "--episodes", "2", "--updates", "2",
                       "--test-episodes", "2", "--buffer", "2000", "--seeds", "1", "--epochs", "1",
                       "--quiet", "--out", str(run)]) == 0
    assert "every goal" in capsys.readouterr().out
    (row,) = metrics.load_metrics(run)
    by_goal = np.asarray(row["success_by_goal"])
    assert by_goal.shape == (1, 3) and set(by_goal.ravel()) <= {0.0, 1.0}
    np.testing.assert_allclose(row["success_all_goals"], by_goal.mean(1), atol=1e-6)
    assert np.asarray(row["low_success_by_goal"]).shape == (1, 3)
    assert {"success", "low_success", "high_loss", "physics_faults"} <= set(row)
    capsys.readouterr()
    assert eval_cli.main([str(run), "--test-on", "rbs1", "--test-episodes", "3"]) == 0
    assert "trained on uof_task1 for 1 epoch(s), tested on uof_rbs1" in capsys.readouterr().out
    res = json.loads((run / "test_on_uof_rbs1.json").read_text())
    assert res["epoch"] == 1 and res["own_task_success"] == row["success"]
    assert all(abs(3 * x - round(3 * x)) < 1e-5 for x in res["success"] + res["low_success"])
    assert np.asarray(res["success_by_goal"]).shape == (1, 3)


@pytest.mark.slow
def test_also_adds_grid_points_to_one_program(tmp_path, capsys):
    """--also: Fig. 4.9's variants and an η ablation as one program; a point given twice runs
    once; eval.py --select picks the ablation's curves out of the run."""
    run = tmp_path / "union"
    assert train.main(TINY + ["--epochs", "1", "--checkpoint-every", "0", "--grid",
                              "variant=vanilla,ad", "--also", "variant=ad eta=0.25,0.75",
                              "--out", str(run)]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert [(m["variant"], m["eta"]) for m in cfg["members"]] == [
        ("vanilla", 0.75), ("ad", 0.75), ("ad", 0.25)]          # (ad, 0.75) not repeated
    assert cfg["also"] == [{"variant": ["ad"], "eta": [0.25, 0.75]}]
    assert len(json.loads((run / "metrics.jsonl").read_text())["success"]) == 3
    capsys.readouterr()
    assert eval_cli.main([str(run), "--select", "variant=ad", "--figure", str(tmp_path / "f.png")]) == 0
    rows = [l.split()[:3] for l in capsys.readouterr().out.splitlines() if l.startswith("union")]
    assert rows == [["union", "variant=ad,", "eta=0.75"], ["union", "variant=ad,", "eta=0.25"]]
    with pytest.raises(SystemExit) as e:
        eval_cli.main([str(run), "--select", "eta=0.5"])
    assert e.value.code == 2 and "no grid point matches" in capsys.readouterr().err


def test_eval_refuses_non_runs(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        eval_cli.main([str(tmp_path)])
    assert e.value.code == 2 and "not a run directory" in capsys.readouterr().err


def test_eval_reads_the_committed_gpu_run(tmp_path, capsys):
    """The Fig. 4.9b run in bench/results: one row per variant of the grid."""
    run = ROOT / "bench" / "results" / "gdk25_fig4_9b"
    assert eval_cli.main([str(run), "--figure", str(tmp_path / "f.png")]) == 0
    rows = [l for l in capsys.readouterr().out.splitlines() if "variant=" in l]
    assert [r.split()[1].split("=")[1] for r in rows] == ["vanilla", "ad", "adae"]
    # the authors' final checkpoints beside (original-code-notes.md: 0.78 / 0.82 / 0.77)
    assert [r.split()[-1] for r in rows] == ["0.78", "0.82", "0.77"]
    eta = {"task": "grid_door_key_25", "agent": "dqn", "variant": "ad", "hp": {"eta": 0.5}}
    assert eval_cli.authors_final(eta) is None    # not the authors' setting: no reference
    # --epochs N: the runs cut at epoch N, "final" being epoch N's tests
    assert eval_cli.main([str(run), "--epochs", "12", "--figure", str(tmp_path / "g.png")]) == 0
    rows = [l.split() for l in capsys.readouterr().out.splitlines() if "variant=" in l]
    twelfth = json.loads((run / "metrics.jsonl").read_text().splitlines()[11])["success"]
    assert [r[6] for r in rows] == ["12"] * 3
    assert float(rows[2][7]) == pytest.approx(np.mean(twelfth[10:15]), abs=5e-4)   # adae, epoch 12
    with pytest.raises(SystemExit) as e:
        eval_cli.main([str(run), "--epochs", "0"])
    assert e.value.code == 2 and "--epochs must be ≥ 1" in capsys.readouterr().err


def test_eval_table_names_every_grid_point(tmp_path, capsys):
    """The 55-member ChestPush ablation run: ``--select variant=adae`` gives its six τ_S grid
    points, each row naming its point in full (a long run name does not cut it off)."""
    run = ROOT / "bench" / "results" / "chest_push_ddpg_gpu_ablations_8ep"
    assert eval_cli.main([str(run), "--select", "variant=adae",
                          "--figure", str(tmp_path / "f.png")]) == 0
    rows = [l for l in capsys.readouterr().out.splitlines() if "variant=" in l]
    assert [r.split("tau_s=")[1].split()[0] for r in rows] == ["0.3", "0.1", "0.5", "0.7", "0.9", "1"]
    assert [r.split()[-1] for r in rows] == ["0.12"] + ["-"] * 5   # authors' setting only τ_S 0.3


@pytest.mark.slow
@pytest.mark.xdist_group("cli_benches")
def test_throughput_bench_runs(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "gdk_throughput.py"), "--smoke",
                        "--envs", "1,16", "--seeds", "1,2", "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (out,) = tmp_path.glob("gdk_throughput_*.json")
    res = json.loads(out.read_text())
    assert [e["batch"] for e in res["env"]] == [1, 16] and [l["seeds"] for l in res["loop"]] == [1, 2]
    assert all(l["env_steps_per_s"] > 0 for l in res["loop"])


@pytest.mark.slow
@pytest.mark.xdist_group("cli_benches")
def test_mjx_benches_run(tmp_path, capsys):
    """env_throughput on a tiny batch: the records it promises; train_throughput's and
    gam_throughput's input checks (in this process: each is refused before any compilation)
    (its whole-loop smoke run costs a minute of MJX compilation: run it by hand with --smoke;
    the A2 loop on an MJX task is compiled by test_render's trained run)."""
    import importlib

    r = subprocess.run([sys.executable, str(ROOT / "bench" / "env_throughput.py"), "--smoke",
                        "--tasks", "block_stack", "--out", str(tmp_path)], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    checks = {"train_throughput": ((["--task", "nope"], "valid: block_stack"),
                                   (["--agent", "dqn"], "valid: ddpg, sac"),
                                   (["--solver", "2"], "--solver takes IT/LS"),
                                   (["--solver-loop", "scan"], "solver_loop must be one of")),
              "gam_throughput": ((["--hooks", "5C"], "valid: 2C, 3C"),
                                 (["--scenes", "4,8", "--grasps", "8"], "as many values"))}
    for bench, cases in checks.items():
        main = importlib.import_module(f"bench.{bench}").main
        for argv, match in cases:
            capsys.readouterr()
            assert main(argv) == 2
            assert match in capsys.readouterr().err
    (env_file,) = tmp_path.glob("env_throughput_*.json")
    (rec,) = json.loads(env_file.read_text())
    assert rec["task"] == "block_stack" and rec["batch"] == 4
    assert rec["env_steps_per_s"] > 0 and rec["raw_mjx_steps_per_s"] > 0
    assert rec["ratio"] == pytest.approx(rec["env_steps_per_s"] / rec["raw_mjx_steps_per_s"], rel=1e-2)


@pytest.mark.slow
@pytest.mark.xdist_group("cli_benches")
def test_finger_geometry_bench_runs(tmp_path, capsys):
    """bench/finger_geometry.py: its input checks (in this process, each refused before any
    compilation) and one tiny record (box fingers, 2 ChestPickAndPlace episodes): the fields
    that the GPU run's table reads."""
    from bench import finger_geometry

    for argv, match in ((["--fingers", "capsule,disc"], "valid: capsule, pads, box"),
                        (["--tasks", "uof_task1"], "valid: block_stack, chest_push, chest_pick"),
                        (["--impl", "jax,cuda"], "valid: jax, warp, auto"),
                        (["--envs", "0"], "--envs must be >= 1")):
        capsys.readouterr()
        assert finger_geometry.main(argv) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "finger_geometry.py"), "--fingers",
                        "box", "--envs", "2", "--out", str(tmp_path)], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (out,) = tmp_path.glob("finger_geometry_cpu_jax.json")
    (rec,) = json.loads(out.read_text())
    assert (rec["task"], rec["fingers"], rec["finger_shape"], rec["impl"]) == (
        "chest_pick_and_place", "box", "box", "jax")
    assert rec["envs"] == 2 and rec["control_steps"] == 50 and 0 <= rec["solved"] <= 2
    assert rec["overflowed_worlds"] == 0 and rec["step_wall_ms"] > 0 and rec["commit"]
    assert rec["step_wall_ms"] == pytest.approx(1e3 * rec["batch_wall_s"] / 50, rel=1e-2)


def test_eval_draws_one_panel_per_run(tmp_path, capsys):
    """``--panels``: the Fig. 4.9 layout, one subplot per run."""
    runs = [str(ROOT / "bench" / "results" / d) for d in ("gdk25_fig4_9b", "gdk15_fig4_9a")]
    fig = tmp_path / "panels.png"
    assert eval_cli.main([*runs, "--panels", "--figure", str(fig)]) == 0
    import matplotlib.image
    h, w = matplotlib.image.imread(fig).shape[:2]
    assert w > 1.5 * h   # two panels side by side
    nine = tmp_path / "nine.png"   # Fig. 4.9's grid with panels not run yet
    assert eval_cli.main([runs[1], runs[0], *[f"missing:panel {c}" for c in "cdefghi"],
                          "--panels", "--figure", str(nine)]) == 0
    h, w = matplotlib.image.imread(nine).shape[:2]
    assert 0.8 < w / h < 1.25   # 3 × 3
    with pytest.raises(SystemExit) as e:
        eval_cli.main([runs[0], "missing:x", "--figure", str(nine)])
    assert e.value.code == 2
    assert "needs --panels" in capsys.readouterr().err


@pytest.mark.slow
def test_fig4_9_manipulation_script_resumes_in_chunks(tmp_path):
    """The GPU script's back-to-back calls: the second call continues the run to EPOCHS (the
    mechanics are task-independent: GridDoorKey keeps the test cheap); GRID replaces the
    program's own grid (Fig. 4.9's variants by default), ALSO adds points to it. The script
    runs $PYTHON (the test's interpreter), not whatever python is first on PATH (here one that
    fails, as a virtualenv's packages are missing from the system's python)."""
    fake = tmp_path / "bin"
    fake.mkdir()
    for name in ("python", "python3"):
        (fake / name).write_text("#!/bin/sh\necho not this python >&2\nexit 1\n")
        (fake / name).chmod(0o755)
    env = dict(os.environ, PATH=f"{fake}:{os.environ['PATH']}", PYTHON=sys.executable,
               PAIRS="grid_door_key_15:dqn", SEEDS="1",
               GRID="variant=ad eta=0.5,1.0",
               ALSO="variant=adae",
               EXTRA="--cycles 1 --episodes 2 --updates-per-cycle 2 --test-episodes 2 --buffer 2000")
    runs = tmp_path / "runs"
    log = runs / "grid_door_key_15-dqn.log"
    for epochs in (1, 2):
        r = subprocess.run(["bash", str(ROOT / "experiments" / "fig4_9_manipulation.sh"), str(runs)],
                           env=dict(env, EPOCHS=str(epochs)), cwd=ROOT, capture_output=True,
                           text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-1000:] + (log.read_text()[-2000:] if log.exists()
                                                      else "")
    rows = [json.loads(l) for l in (runs / "grid_door_key_15-dqn" / "metrics.jsonl").open()]
    assert [r["epoch"] for r in rows] == [1, 2] and len(rows[0]["success"]) == 3  # 2 + ALSO
    members = json.loads((runs / "grid_door_key_15-dqn" / "config.json").read_text())["members"]
    assert [(m["variant"], m["eta"]) for m in members] == [("ad", 0.5), ("ad", 1.0), ("adae", 0.75)]
    assert "resumed from epoch 1" in log.read_text()


def test_eval_draws_the_subgoal_curves(tmp_path, monkeypatch):
    run = str(ROOT / "bench" / "results" / "gdk25_fig4_9b")
    sub = tmp_path / "sub.png"
    assert eval_cli.main([run, "--figure", str(tmp_path / "f.png"), "--subgoal-figure", str(sub)]) == 0
    assert sub.stat().st_size > 10_000   # three panels (one per variant) of three subgoal curves
    monkeypatch.chdir(tmp_path)
    assert eval_cli.main([run, "--subgoal-figure", "alone.png"]) == 0
    assert (tmp_path / "alone.png").exists() and not (tmp_path / "curves.png").exists()

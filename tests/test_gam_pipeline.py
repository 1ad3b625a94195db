"""The GAM grasp data set and the ``train.py gam`` pipeline (CPU): bad input exits with code 2
and one line before any compilation; :func:`mjxa2.gam.data.record`'s bookkeeping (settled
scenes, held grasps, the padded stability batches, counts) on stand-in programs, its file read
back by numpy alone; the real stability program keeps a held grasp and drops a missed one from
their restart states (thesis 6.4.1).

A real tiny ``record`` (2 scenes) compiles five MJX programs, about 50 s cold on 2 cores, over
this file's budget: its pieces are tested here, the whole by the smoke run in
:mod:`mjxa2.cli.gam`'s docstring."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train
from envs_mjx.hooks import hook_scene as hooks
from mjxa2.cli import gam as cli_gam
from mjxa2.gam import camera, data as gam_data, grasp_sampler

ROOT = str(__import__("pathlib").Path(__file__).resolve().parents[1])
R = np.sqrt(0.5)
FLAT = np.array([R, -R, 0.0, 0.0])
UP = np.array([1.0, 0.0, 0.0, 0.0])
CENTRE = np.array(hooks.CENTRE)


def run_cli(capsys, *args):
    with pytest.raises(SystemExit) as e:
        train.main(["gam", *args])
    err = capsys.readouterr().err
    return e.value.code, err


@pytest.mark.parametrize("args, message", [
    (["--hooks", "5C"], "unknown --hooks '5C'; valid: 2C, 3C, 4C, 3C+, 3S"),
    (["--stage", "train"], "unknown --stage 'train'"),
    (["--actions", "xm"], "unknown --actions 'xm'; valid: cm, hm, slm"),
    (["--y1-min", "1.5"], "--y1-min must lie in [0, 1]"),
    (["--y3-max", "-0.1"], "--y3-max must be >= 0"),
    (["--scenes", "0"], "--scenes must be >= 1"),
    (["--gap-hidden", "64,0"], "--gap-hidden must be positive layer sizes like 64,64, got '64,0'"),
    (["--gap-hidden", "64,x"], "argument --gap-hidden: expected comma-separated integers"),
    (["--steps", "1.5"], "argument --steps: invalid int value: '1.5'"),
    (["--physics-impl", "cuda"], "unknown --physics-impl 'cuda'; valid: jax, warp, auto"),
    (["--stage", "policy"], "--stage policy needs"),
    (["--stage", "filter"], "--stage filter needs"),
])
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, args, message):
    code, err = run_cli(capsys, "--out", str(tmp_path / "run"), *args)
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "run").exists()               # nothing written, nothing compiled


def test_data_option_is_checked(capsys, tmp_path):
    code, err = run_cli(capsys, "--out", str(tmp_path / "run"), "--data", str(tmp_path / "none"))
    assert code == 2 and "holds no grasps.npz" in err
    code, err = run_cli(capsys, "--out", str(tmp_path / "run"), "--data", str(tmp_path),
                        "--stage", "data")
    assert code == 2 and "replaces the data stage" in err
    (tmp_path / cli_gam.GRASPS).write_bytes(b"")
    (tmp_path / "config.json").write_text(json.dumps({"hooks": "3C"}))
    code, err = run_cli(capsys, "--out", str(tmp_path / "run"), "--data", str(tmp_path),
                        "--hooks", "2C")
    assert code == 2 and "holds a 3C data set, not 2C" in err
    assert not (tmp_path / "run").exists()


def test_eval_gam_tables(tmp_path, capsys):
    """``eval.py --gam``: Fig. 6.6 rows (mean ± std over seeds) and Fig. 6.7 from metrics.json."""
    import eval as eval_cli
    runs = []
    for acts, sep in (("slm", [0.4]), ("cm", [0.9, 0.7])):
        run = tmp_path / f"2C-{acts}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"hooks": "2C", "policy": {"actions": acts}}))
        metrics = {"policy": {"actions": acts, "recorded": {
            "separated": sep, "dropped": [0.1] * len(sep), "movement": [0.02] * len(sep),
            "grasps": 50}}}
        if acts == "cm":
            rates = {"separated": 0.8, "dropped": 0.05, "movement": 0.01}
            metrics["filter"] = {"grasps": 10, "y1_min": 0.5, "y3_max": 0.01, "all": rates,
                                 "I": {"kept": 6, "discarded": 0.4, **rates},
                                 "II": {"kept": 0, "discarded": 1.0, "separated": None,
                                        "dropped": None, "movement": None},
                                 "III": {"kept": 5, "discarded": 0.5, **rates}}
        (run / "metrics.json").write_text(json.dumps(metrics))
        if acts == "cm":
            (run / "policy_metrics.jsonl").write_text("".join(
                json.dumps({"epoch": e, "env_steps": [100 * e] * 2, "separated": [0.5, 0.6]}) + "\n"
                for e in (1, 2)))
        runs.append(str(run))
    fig = tmp_path / "gam.png"
    assert eval_cli.main([*runs, "--gam", "--figure", str(fig)]) == 0
    out = capsys.readouterr().out
    assert "0.800 ± 0.100" in out and "0.400" in out            # CM over 2 seeds, SLM over 1
    assert out.index("SLM") < out.index("CM ")                  # action sets in thesis order
    assert "Fig. 6.7" in out and "1.000" in out and "—" in out  # II kept nothing
    assert fig.stat().st_size > 0
    assert "training curves:" in out and (tmp_path / "gam_training.png").stat().st_size > 0


def test_gap_stage_takes_the_policy_stage_labels(tmp_path, monkeypatch):
    """The gap stage fits GAP on the labels the policy stage's evaluation saved (no second
    simulation); without that record it labels the grasps itself."""
    n = 24
    rng = np.random.default_rng(0)
    arrays = {"tip": rng.normal(size=(n, 3)).astype(np.float32),
              "rot": np.broadcast_to(np.eye(3, dtype=np.float32), (n, 3, 3)).copy(),
              "feature": rng.normal(size=(n, 256)).astype(np.float32),
              "hook": np.zeros(n, np.int32), "scene": np.arange(n) // 4}
    gam_data.save(tmp_path / cli_gam.GRASPS, arrays,
                  gam_data.dataset_config("2C", 6, gam_data.RecordConfig(), 0), {})
    sep = (np.arange(n) % 3 == 0)
    np.savez_compressed(tmp_path / cli_gam.LABELS, separated=sep, dropped=~sep,
                        movement=np.full(n, 0.02, np.float32))
    (tmp_path / cli_gam.METRICS).write_text(json.dumps(
        {"policy": {"recorded": {"labels": cli_gam.LABELS, "grasps": n}}}))
    (tmp_path / "config.json").write_text(json.dumps({"hooks": "2C", "policy": {
        "actions": "cm", "seeds": 1, "hidden": [8]}}))
    config = {"seed": 0, "record": {"fast_compile": True}, "policy": {},
              "gap": {"steps": 5, "batch": 8, "hidden": [8], "test_split": 0.25,
                      "label_batch": 8}}

    def no_simulation(*args):
        raise AssertionError("the grasps were simulated again")
    monkeypatch.setattr(cli_gam, "_load_policy", no_simulation)
    res = cli_gam.stage_gap(tmp_path, config, lambda *a: None)
    assert res["label_rate"]["separated"] == pytest.approx(sep.mean())
    assert res["wall_label_s"] < 1.0
    metrics = (tmp_path / cli_gam.METRICS).read_text()
    (tmp_path / cli_gam.METRICS).write_text(json.dumps({"policy": {"recorded": {"grasps": n}}}))
    with pytest.raises(AssertionError, match="simulated again"):   # a file, but no record
        cli_gam.stage_gap(tmp_path, config, lambda *a: None)
    (tmp_path / cli_gam.METRICS).write_text(metrics)
    (tmp_path / cli_gam.LABELS).unlink()
    with pytest.raises(AssertionError, match="simulated again"):   # a record, but no file
        cli_gam.stage_gap(tmp_path, config, lambda *a: None)


def test_stage_inputs_and_outputs_are_checked(capsys, tmp_path):
    code, err = run_cli(capsys, "--stage", "data")
    assert code == 2 and "--out DIR is required" in err
    (tmp_path / cli_gam.GRASPS).write_bytes(b"")
    code, err = run_cli(capsys, "--out", str(tmp_path), "--stage", "data")
    assert code == 2 and "already exists" in err          # never overwrites a data set
    code, err = run_cli(capsys, "--out", str(tmp_path), "--stage", "gap")
    assert code == 2 and cli_gam.POLICY in err
    assert cli_gam.HOOKS == tuple(hooks.TASKS)
    assert "gam" in train.EXPERIMENTS


# --- record's bookkeeping on stand-in programs ---------------------------------------------------
N, CHUNK, K = 5, 2, 3


def fake_programs():
    """Scene s (global index) is settled unless s = 1; its grasp j is valid unless (s, j) =
    (0, 2), held when valid and s + j is even, stable when j ≠ 1. qpos[0:2] = (s, j)."""
    chunk = {"c": 0}

    def perceive(keys):
        c = chunk["c"]
        chunk["c"] += 1
        s = c * CHUNK + np.arange(CHUNK)[:, None] + 0 * np.arange(K)[None]
        j = 0 * s + np.arange(K)[None]
        valid = ~((s == 0) & (j == 2))
        held = valid & ((s + j) % 2 == 0)
        z = np.zeros((CHUNK, K))
        qpos = np.concatenate([np.stack([s, j], -1), np.zeros((CHUNK, K, 21))], -1)
        state = {"qpos": qpos.astype(np.float32), "qvel": np.zeros((CHUNK, K, 20), np.float32),
                 "mocap_pos": np.zeros((CHUNK, K, 1, 3), np.float32),
                 "mocap_quat": np.zeros((CHUNK, K, 1, 4), np.float32),
                 "ctrl": np.zeros((CHUNK, K, 2), np.float32),
                 "qacc_warmstart": np.zeros((CHUNK, K, 20), np.float32)}
        g = grasp_sampler.Grasps(tip=np.stack([s, j, z], -1),
                            rot=np.broadcast_to(np.eye(3), (CHUNK, K, 3, 3)),
                            quat=np.broadcast_to(UP, (CHUNK, K, 4)), width=z + 0.01, score=z + 1.0,
                            valid=valid, contacts=np.zeros((CHUNK, K, 2, 3)))
        cloud = camera.Cloud(points=np.zeros((CHUNK, 8, 3)), normals=np.zeros((CHUNK, 8, 3)),
                               valid=np.ones((CHUNK, 8), bool), geom=np.zeros((CHUNK, 8), np.int32))
        return s[:, 0] != 1, cloud, g, state, (s % 2).astype(np.int32), held

    def train_(key, clouds):
        assert clouds.points.shape[0] == CHUNK            # the first chunk's clouds
        return {"w": np.ones(1)}, np.ones((4, 4))

    def feats(params, clouds, g):
        return np.broadcast_to(np.asarray(g.tip)[..., :1], (CHUNK, K, 256))

    sizes = []

    def stability(state, hook):
        sizes.append(len(hook))
        return state["qpos"][:, 1] != 1

    return (perceive, train_, feats, stability), sizes


def test_record_keeps_held_stable_grasps_of_settled_scenes(tmp_path):
    cfg = gam_data.RecordConfig(chunk=CHUNK, stab_chunk=2, grasps_per_scene=K)
    programs, sizes = fake_programs()
    arrays, counts = gam_data.record(jax.random.PRNGKey(0), "2C", N, cfg, programs=programs)
    want = [(s, j) for s in range(N) for j in range(K) if s != 1 and not (s == 0 and j == 2)
            and (s + j) % 2 == 0 and j != 1]
    got = sorted(zip(arrays["scene"].tolist(), arrays["qpos"][:, 1].astype(int).tolist()))
    assert got == want
    assert counts["scenes"] == N and counts["settled"] == N - 1            # scene 5 is padding
    assert counts["proposed"] == 4 * K - 1
    assert counts["held"] == sum((s + j) % 2 == 0 for s in (0, 2, 3, 4) for j in range(K)
                                 if (s, j) != (0, 2))
    assert counts["stable"] == len(want)
    assert set(sizes) == {2}                                # one compiled batch size, padded
    np.testing.assert_array_equal(arrays["qpos"][:, 0], arrays["scene"])   # rows stay aligned
    np.testing.assert_array_equal(arrays["feature"][:, 0], arrays["scene"])
    np.testing.assert_array_equal(arrays["hook"], arrays["scene"] % 2)
    n = len(want)
    shapes = {"qpos": (n, 23), "mocap_pos": (n, 1, 3), "tip": (n, 3), "rot": (n, 3, 3),
              "quat": (n, 4), "hook": (n,), "width": (n,), "feature": (n, 256)}
    assert all(arrays[k].shape == v for k, v in shapes.items())
    # the file: read back by numpy alone (no JAX, no MuJoCo), config and counts as JSON
    path = tmp_path / "grasps.npz"
    conf = gam_data.dataset_config("2C", N, cfg, 0)
    gam_data.save(path, arrays, conf, counts)
    code = ("import sys, json; from mjxa2.gam import data as gam_data; "
            f"a, c, n = gam_data.load({str(path)!r}); "
            "assert 'mujoco' not in sys.modules and 'jax' not in sys.modules; "
            "print(json.dumps({'shapes': {k: list(v.shape) for k, v in a.items()}, "
            "'config': c, 'counts': n}))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    back = json.loads(res.stdout)
    assert back["shapes"] == {k: list(v.shape) for k, v in arrays.items()}
    assert back["config"]["task"] == "2C" and back["config"]["record"]["chunk"] == CHUNK
    assert back["counts"]["stable"] == counts["stable"]
    a, c, _ = gam_data.load(path)
    np.testing.assert_array_equal(a["qpos"], arrays["qpos"])
    assert gam_data.RecordConfig(**{k: tuple(v) if isinstance(v, list) else v
                                    for k, v in c["record"].items()}) == cfg
    # max_grasps: stops after the chunk that reaches it (scenes 0–3 of 5), keeps the first 2
    programs, _ = fake_programs()
    arrays, counts = gam_data.record(jax.random.PRNGKey(0), "2C", N, cfg, programs=programs,
                                     max_grasps=2)
    assert counts["scenes"] == 4 and counts["kept"] == 2 and len(arrays["hook"]) == 2
    assert sorted(zip(arrays["scene"].tolist(), arrays["qpos"][:, 1].astype(int).tolist())) \
        == want[:2]


# --- the real stability program on restart states ------------------------------------------------
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_hook_manip import c_grasp  # noqa: E402  (the open gripper closed by MuJoCo C)


@pytest.mark.slow
def test_stability_program_keeps_held_grasp_drops_miss():
    cfg = gam_data.RecordConfig(fast_compile=True)
    scene, manip, _, _, _, stability, _ = gam_data.task_programs("2C", cfg)
    q0 = jnp.asarray(scene.mj_model.qpos0)
    a = CENTRE + [0.0, 0.0, 0.007]
    free = scene.set_hooks(q0, jnp.array([a, CENTRE + [0.12, 0.12, 0.007]]),
                           jnp.array([FLAT, FLAT]))
    states = [gam_data.restart_state(c_grasp(scene, free, tip))
              for tip in (a, a + [0.0, 0.0, 0.05])]      # held; closed on nothing
    batch = {f: jnp.stack([st[f] for st in states]) for f in gam_data.STATE_FIELDS}
    stable = np.asarray(stability(batch, jnp.zeros(2, jnp.int32)))
    assert stable.tolist() == [True, False]


def test_policy_stage_resumes_from_its_last_finished_epoch(tmp_path):
    """save_partial / load_partial: the same options give back the state, its epoch count and
    the metrics rows up to it; other options (or no file) start afresh."""
    options = {"policy": {"actions": "cm", "steps": 100, "seeds": 2}, "seed": 0}
    state = {"w": jnp.arange(6.0).reshape(2, 3), "n": jnp.array([3, 4], jnp.int32)}
    template = jax.tree.map(jnp.zeros_like, state)
    assert cli_gam.load_partial(tmp_path, options, template)[0] == 0
    rows = tmp_path / "policy_metrics.jsonl"
    rows.write_text("".join(json.dumps({"epoch": e}) + "\n" for e in (1, 2, 3)))
    cli_gam.save_partial(tmp_path, options, 2, state, 12.5)
    assert not (tmp_path / (cli_gam.PARTIAL + ".tmp")).exists()
    done, got, wall = cli_gam.load_partial(tmp_path, options, template)
    assert (done, wall) == (2, 12.5)
    np.testing.assert_array_equal(got["w"], state["w"])
    np.testing.assert_array_equal(got["n"], state["n"])
    assert [json.loads(r)["epoch"] for r in rows.read_text().splitlines()] == [1, 2]
    other = {**options, "seed": 1}
    done, got, _ = cli_gam.load_partial(tmp_path, other, template)
    assert done == 0 and got is template

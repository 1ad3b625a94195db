"""``train.py gam``'s command line on the CPU, nothing of MJX compiled: its options are the config
dataclasses' fields (one preset: RecordConfig's 0 fields resolved), the config.json of a default
run is the one the hand-written options wrote (recorded below), ``--physics-impl`` is recorded
and kept by later stages and ``--data`` runs, MuJoCo Warp's worlds per stage
(:func:`mjxa2.gam.data.stage_worlds`), and episodes whose physics overflowed are dropped, counted
(``physics_overflows``) and warned about in the policy and gap stages (stand-in tasks; the real
scene under MJX-JAX counts 0: ``tests/test_gam_physics.py``)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train
from envs_mjx.gripper import scene
from envs_mjx.hooks import hook_manip as hm, hook_scene as hooks
from mjxa2.agents.gam_dqn import GamDQNConfig
from mjxa2.cli import gam as cli_gam
from mjxa2.gam import camera, data as gam_data, grasp_sampler
from mjxa2.gam.gap import GAPConfig
from mjxa2.gam.policy import GamTrainConfig

# the config.json written by ``train.py gam --out DIR`` (and by the smoke run of the module
# docstring of mjxa2.cli.gam) at b747eed, with the options written by hand, before they were
# generated from the dataclasses (and before the physics entry)
DEFAULT_CONFIG = {
    "hooks": "3C",
    "data": {"chunk": 64, "stab_chunk": 256, "settle_steps": 500, "close_steps": 50,
             "move_steps": 40, "action_settle_steps": 20, "resolution": 64, "n_points": 2048,
             "n_seeds": 128, "n_angles": 8, "encoder_steps": 200, "encoder_hidden": [64, 128],
             "fast_compile": False, "scenes": 40000, "grasps": 250000, "seed": 0},
    "policy": {"actions": "cm", "seeds": 1, "steps": 2000000, "envs": 16, "iterations": 100,
               "buffer": 1000000, "warmup": 2000, "epsilon_steps": 50000, "target_period": 1000,
               "hidden": [256, 256, 256]},
    "gap": {"steps": 10000, "batch": 1024, "hidden": [512, 512, 256], "test_split": 0.2,
            "label_batch": 4096},
    "filter": {"y1_min": 0.5, "y3_max": 0.01}}
SMOKE = ("--hooks 2C --scenes 8 --chunk 8 --stab-chunk 32 --settle-steps 300 --resolution 32 "
         "--n-points 512 --n-seeds 64 --encoder-steps 20 --encoder-hidden 32 --steps 960 --envs 8 "
         "--iterations 20 --buffer 2000 --warmup 100 --epsilon-steps 500 --target-period 50 "
         "--dqn-hidden 64,64 --gap-steps 200 --gap-batch 64 --gap-hidden 64,64 --label-batch 64 "
         "--test-split 0.5 --fast-compile").split()
SMOKE_CONFIG = {
    "hooks": "2C",
    "data": {"chunk": 8, "stab_chunk": 32, "settle_steps": 300, "close_steps": 50,
             "move_steps": 40, "action_settle_steps": 20, "resolution": 32, "n_points": 512,
             "n_seeds": 64, "n_angles": 8, "encoder_steps": 20, "encoder_hidden": [32],
             "fast_compile": True, "scenes": 8, "grasps": 250000, "seed": 0},
    "policy": {"actions": "cm", "seeds": 1, "steps": 960, "envs": 8, "iterations": 20,
               "buffer": 2000, "warmup": 100, "epsilon_steps": 500, "target_period": 50,
               "hidden": [64, 64]},
    "gap": {"steps": 200, "batch": 64, "hidden": [64, 64], "test_split": 0.5, "label_batch": 64},
    "filter": {"y1_min": 0.5, "y3_max": 0.01}}


def refused(capsys, argv, match):
    with pytest.raises(SystemExit) as e:
        train.main(["gam", *argv])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and match in err, err
    return err


def no_stages(monkeypatch):
    for name in ("stage_data", "stage_policy", "stage_gap", "stage_filter", "stage_evaluate"):
        monkeypatch.setattr(cli_gam, name, lambda out, config, log: {"stub": 1})


@pytest.mark.parametrize("argv, want", [((), DEFAULT_CONFIG), (SMOKE, SMOKE_CONFIG)])
def test_a_default_run_writes_the_config_it_wrote_before(tmp_path, monkeypatch, argv, want):
    no_stages(monkeypatch)
    assert cli_gam.main(["--out", str(tmp_path), "--quiet", *argv]) == 0
    got = json.loads((tmp_path / "config.json").read_text())
    assert got.pop("physics") == {"impl": scene.resolve_impl("auto")}
    assert got == want


def test_options_are_the_dataclass_fields():
    """Every option's default is its field's, but RecordConfig's 0 fields (the owning modules'
    defaults), which the CLI preset resolves; the help is the field's docstring."""
    p = cli_gam.build_parser()
    args = p.parse_args([])
    preset = cli_gam.record_preset()
    rc = gam_data.RecordConfig()
    for f in dataclasses.fields(rc):
        if getattr(rc, f.name) != getattr(preset, f.name):
            assert f.name in cli_gam.RESOLVED_FIELDS and getattr(rc, f.name) == 0
    assert (preset.settle_steps, preset.close_steps) == (hooks.HookConfig().settle_steps,
                                                         hooks.HookConfig().close_steps)
    assert (preset.move_steps, preset.action_settle_steps) == (hm.ManipConfig().move_steps,
                                                               hm.ManipConfig().settle_steps)
    assert preset.resolution == camera.CameraConfig().resolution
    assert preset.n_points == grasp_sampler.GraspConfig().n_points
    assert gam_data.resolved(preset) == preset
    for cls, names, prefix, defaults in (
            (gam_data.RecordConfig, cli_gam.RECORD_FIELDS, "", preset),
            (GamTrainConfig, cli_gam.TRAIN_FIELDS, "", GamTrainConfig()),
            (GamDQNConfig, cli_gam.DQN_FIELDS, "dqn_", GamDQNConfig()),
            (GAPConfig, cli_gam.GAP_FIELDS, "gap_", GAPConfig()),
            (cli_gam.GamRunConfig, [f.name for f in dataclasses.fields(cli_gam.GamRunConfig)],
             "", cli_gam.GamRunConfig())):
        for name in names:
            assert getattr(args, prefix + name) == getattr(defaults, name), (cls, name)
    text = " ".join(p.format_help().split())
    assert "--dqn-hidden DQN_HIDDEN hidden layers of each Q network (default 256,256,256)" in text
    assert "--buffer BUFFER replay capacity (transitions) (default 1000000)" in text
    assert "--gap-batch GAP_BATCH grasps per step (default 1024)" in text
    assert "(0: HookConfig's 500) (default 500)" in text


def test_a_zero_record_field_is_recorded_resolved(tmp_path):
    args = cli_gam.build_parser().parse_args(["--out", str(tmp_path), "--settle-steps", "0",
                                              "--n-points", "0", "--steps", "2e5"])
    config = cli_gam.validate(args)
    assert config["record"]["settle_steps"] == hooks.HookConfig().settle_steps
    assert config["record"]["n_points"] == grasp_sampler.GraspConfig().n_points
    assert config["policy"]["steps"] == 200000


def test_stage_worlds():
    rc = gam_data.RecordConfig(chunk=8, stab_chunk=32)              # 10 grasps per scene
    assert gam_data.stage_worlds("data", rc, 100) == max(8 * 32, 32 * 12)
    assert gam_data.stage_worlds("data", rc, 2) == max(2 * 32, 20 * 12)   # record's own sizes
    assert gam_data.stage_worlds("data", rc, 100) == gam_data.task_configs("2C", rc)[0].worlds
    kw = dict(seeds=2, envs=16, label_batch=64)
    assert gam_data.stage_worlds("policy", rc, 1000, **kw) == 64
    assert gam_data.stage_worlds("policy", rc, 1000, **{**kw, "envs": 48}) == 96
    assert gam_data.stage_worlds("policy", rc, 1000, actions="slm", **{**kw, "envs": 48}) == 64
    for stage in ("evaluate", "gap", "filter"):
        assert gam_data.stage_worlds(stage, rc, 1000, **kw) == 64
        assert gam_data.stage_worlds(stage, rc, 10, **kw) == 10
    with pytest.raises(ValueError, match="valid: data, policy"):
        gam_data.stage_worlds("train", rc, 10)


def tiny_data_set(out, n=6, task="2C"):
    rng = np.random.default_rng(0)
    arrays = {"hook": np.zeros(n, np.int32), "scene": np.arange(n),
              "tip": rng.normal(size=(n, 3)).astype(np.float32),
              "rot": np.broadcast_to(np.eye(3, dtype=np.float32), (n, 3, 3)).copy(),
              "feature": rng.normal(size=(n, 256)).astype(np.float32)}
    gam_data.save(out / cli_gam.GRASPS, arrays,
                  gam_data.dataset_config(task, n, gam_data.RecordConfig(), 0), {})
    return arrays


def test_task_is_built_on_the_run_physics_and_the_stage_worlds(tmp_path):
    tiny_data_set(tmp_path, n=6)
    config = {"physics": {"impl": "jax"}}
    s, manip, _, _ = cli_gam._task(tmp_path, "cm", config, "policy", seeds=2, envs=8,
                                   label_batch=64)
    assert s.impl == "jax" and s.cfg.worlds == 16 and manip.num_actions == 12
    s, manip, _, _ = cli_gam._task(tmp_path, "slm", config, "gap", label_batch=64)
    assert s.cfg.worlds == 6 and manip.num_actions == 0


def test_physics_impl_is_recorded_and_kept(tmp_path, capsys, monkeypatch):
    """A new run records the resolved --physics-impl; a later stage, and a new run on its
    data set (--data), keep it under auto and refuse another (one line, exit 2)."""
    no_stages(monkeypatch)
    run = tmp_path / "run"
    assert cli_gam.main(["--hooks", "2C", "--out", str(run), "--stage", "data", "--quiet"]) == 0
    tiny_data_set(run)
    recorded = json.loads((run / "config.json").read_text())["physics"]["impl"]
    assert recorded == scene.resolve_impl("auto")
    other = "warp" if recorded == "jax" else "jax"
    policy = ["--hooks", "2C", "--stage", "policy", "--out", str(run)]
    args = cli_gam.build_parser().parse_args(policy)
    assert cli_gam.validate(args)["physics"] == {"impl": recorded}
    refused(capsys, policy + ["--physics-impl", other],
            f"{run} ran on --physics-impl {recorded} (its config.json), not {other}; "
            f"valid here: {recorded}, auto")
    on_data = ["--hooks", "2C", "--stage", "policy", "--data", str(run),
               "--out", str(tmp_path / "hm"), "--actions", "hm"]
    refused(capsys, on_data + ["--physics-impl", other], f"{run} ran on --physics-impl {recorded}")
    assert cli_gam.validate(cli_gam.build_parser().parse_args(on_data))["physics"]["impl"] \
        == recorded
    # a run from before the option (no physics entry) ran on MJX-JAX
    (run / "config.json").write_text(json.dumps({"hooks": "2C"}))
    assert cli_gam.validate(args)["physics"] == {"impl": "jax"}
    refused(capsys, policy + ["--physics-impl", "warp"], "ran on --physics-impl jax")
    # a recorded warp run goes on on warp (without warp-lang: refused, one line)
    (run / "config.json").write_text(json.dumps({"hooks": "2C", "physics": {"impl": "warp"}}))
    if scene.warp_available():
        assert cli_gam.validate(args)["physics"] == {"impl": "warp"}
    else:
        refused(capsys, policy, "needs warp-lang")
    refused(capsys, policy + ["--physics-impl", "jax"], "valid here: warp, auto")
    (run / "config.json").write_text(json.dumps({"hooks": "2C", "physics": {"impl": "cuda"}}))
    refused(capsys, policy, "physics.impl 'cuda' is not jax or warp")
    assert not (tmp_path / "hm").exists()


# --- physics overflows in the policy and gap stages, on a stand-in task --------------------------
class _Overflowing:
    """A 3-step bandit (reward 1 for action 1) whose episodes from grasps of hook 1 overflow."""

    episode_steps, obs_size, num_actions = 3, 2, 2
    cfg = hm.ManipConfig()

    def rollout(self, grasp, policy, key):
        obs = jnp.stack([grasp.data, 1.0])
        a = jax.vmap(lambda k: jnp.asarray(policy(obs, k), jnp.int32))(jax.random.split(key, 3))
        r = (a == 1).astype(jnp.float32)
        o = jnp.tile(obs, (3, 1))
        ep = hm.Episode(o, a, r, o, jnp.array([1.0, 1.0, 0.0]), jnp.ones(3, bool))
        z = jnp.zeros((), bool)
        return ep, hm.Outcome(r[-1] > 0, z, jnp.zeros(()), z, z, jnp.sum(r),
                              overflow=grasp.hook == 1)

    label_grasps = hm.HookManip.label_grasps


def test_policy_and_gap_stages_drop_and_count_overflowed_episodes(tmp_path, monkeypatch,
                                                                  capsys):
    arrays = tiny_data_set(tmp_path, n=4)
    arrays["hook"] = np.array([0, 1, 0, 0], np.int32)
    arrays["value"] = np.array([0.5, -0.5, 0.2, 0.1], np.float32)
    toy = _Overflowing()
    monkeypatch.setattr(cli_gam, "_task", lambda *a, **k: (None, toy, arrays, None))
    monkeypatch.setattr(gam_data, "FromRestart", lambda manip: manip)
    monkeypatch.setattr(gam_data, "restart_grasps", lambda a, index=None: hm.Grasp(
        data=jnp.asarray(a["value"]), hook=jnp.asarray(a["hook"])))
    args = cli_gam.build_parser().parse_args(
        ["--out", str(tmp_path), "--seeds", "2", "--steps", "48", "--envs", "4",
         "--iterations", "2", "--buffer", "64", "--warmup", "0", "--dqn-hidden", "8",
         "--label-batch", "2", "--gap-steps", "2", "--gap-batch", "2", "--gap-hidden", "8"])
    config = cli_gam.run_config(args, ["policy", "gap"], "jax")
    log = cli_gam._logger(quiet=True)
    res = cli_gam.stage_policy(tmp_path, config, log)
    out = capsys.readouterr().out
    rows = [json.loads(r) for r in (tmp_path / cli_gam.POLICY_METRICS).read_text().splitlines()]
    assert len(rows) == 2                                     # 48 steps / (4 envs × 3 × 2)
    over = np.sum([r["physics_overflows"] for r in rows], axis=0)     # per seed
    assert over.sum() > 0 and res["physics_overflows"] == over.sum()
    # an overflowed episode's steps are not env steps (nor transitions: the buffer)
    np.testing.assert_array_equal(rows[-1]["env_steps"], 3 * (2 * 2 * 4 - over))
    assert "WARNING: the physics ran out of contact room" in out     # printed under --quiet
    assert "training episodes of policy epoch" in out
    rec = res["recorded"]
    assert rec["physics_overflows"] == [1, 1]                 # grasp 1, each seed
    with np.load(tmp_path / cli_gam.LABELS) as z:
        np.testing.assert_array_equal(z["overflow"], [False, True, False, False])
    assert "evaluation episodes" in out
    # GAP neither trains nor tests on the grasp whose label is unsound
    (tmp_path / "config.json").write_text(json.dumps({"hooks": "2C", "policy": config["policy"]}))
    gap = cli_gam.stage_gap(tmp_path, config, log)
    assert gap["physics_overflows"] == 1 and gap["train"] + gap["test"] == 3
    assert "labelling episodes" in capsys.readouterr().out


def test_no_overflow_by_default_and_under_mjx_jax():
    """Outcome / GraspLabels default to no overflow (MJX-JAX's HookScene.physics_overflow is
    a constant False): the loop's physics_overflows is 0 and every episode is kept."""
    assert hm.Outcome(*(jnp.zeros(()),) * 6).overflow is False
    assert hm.GraspLabels(*(jnp.zeros(()),) * 3).overflow is False
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    assert s.impl == "jax" and not bool(s.physics_overflow(None))


def test_quiet_prints_only_warnings(capsys):
    log = cli_gam._logger(quiet=True)
    log("chunk 1/1")
    log("WARNING: loud")
    assert capsys.readouterr().out == "WARNING: loud\n"


def test_eval_gam_warns_of_overflows_and_mixed_physics(tmp_path):
    from mjxa2.gam import report
    runs = []
    for name, impl, over in (("a", "jax", 0), ("b", "warp", 3)):
        run = tmp_path / name
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"hooks": "2C", "physics": {"impl": impl},
                                                     "policy": {"actions": "cm"}}))
        (run / "metrics.json").write_text(json.dumps({"policy": {"physics_overflows": over,
            "recorded": {"separated": [0.5], "dropped": [0.1], "movement": [0.01],
                         "grasps": 10, "physics_overflows": [over]}}}))
        runs.append(report.load(run))
    text = report.fig_6_6_table(runs)
    assert "WARNING: the physics ran out of contact room (episodes left out) in b (policy 3, " \
        "evaluation 3)" in text
    assert "WARNING: these runs ran on different physics: jax: a; warp: b" in text
    assert "WARNING" not in report.fig_6_6_table(runs[:1])

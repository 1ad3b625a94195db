"""``train.py gam --stage policy`` on the real "2C" scene (CPU) under MJX-JAX and, with warp-lang,
MuJoCo Warp (its CPU kernels): the run keeps its recorded physics, and the overflow counters
exist and are 0 — in the DQN epochs' ``policy_metrics.jsonl``, the stage's and its evaluation's
``metrics.json`` entries and the saved labels; MJX-JAX has no contact pool to run out of, and
MuJoCo Warp's is sized for the stage (:func:`mjxa2.gam.data.stage_worlds`). Two grasps made by
MuJoCo C (the data stage is not run: its five programs are tested elsewhere); one epoch of two
episodes, short actions: two compiled programs (the epoch, the evaluation)."""

import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import train
from envs_mjx.gripper import scene
from envs_mjx.hooks import hook_scene as hooks
from mjxa2.cli import gam as cli_gam
from mjxa2.gam import data as gam_data

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_hook_manip import CENTRE, FLAT, INVERTED, c_grasp  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("impl", ["jax", pytest.param("warp", marks=pytest.mark.skipif(
    not scene.warp_available(), reason="needs warp-lang"))])
def test_policy_stage_counts_zero_overflows(tmp_path, capsys, impl):
    rc = gam_data.RecordConfig(move_steps=4, action_settle_steps=2, fast_compile=True)
    s = hooks.HookScene(hooks.HookConfig(task="2C"))
    q0 = jnp.asarray(s.mj_model.qpos0)
    a = CENTRE + [0.0, 0.0, 0.007]
    free = s.set_hooks(q0, jnp.array([a, CENTRE + [0.12, 0.12, 0.007]]), jnp.array([FLAT, FLAT]))
    lock = s.set_hooks(q0, jnp.array([a, CENTRE + [0.068, 0.025, 0.0435]]),
                       jnp.array([FLAT, INVERTED]))
    states = [gam_data.restart_state(c_grasp(s, q, a)) for q in (free, lock)]
    arrays = {f: np.stack([np.asarray(st[f]) for st in states]) for f in gam_data.STATE_FIELDS}
    arrays.update(hook=np.zeros(2, np.int32), scene=np.arange(2))
    gam_data.save(tmp_path / cli_gam.GRASPS, arrays,
                  gam_data.dataset_config("2C", 2, rc, 0), {})
    (tmp_path / "config.json").write_text(json.dumps({"hooks": "2C", "physics": {"impl": impl}}))
    assert train.main(["gam", "--hooks", "2C", "--stage", "policy", "--out", str(tmp_path),
                       "--steps", "6", "--envs", "2", "--iterations", "1", "--buffer", "6",
                       "--warmup", "0", "--dqn-hidden", "8", "--label-batch", "2",
                       "--quiet"]) == 0
    assert "WARNING" not in capsys.readouterr().out
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["physics"] == {"impl": impl}          # auto: the recorded one
    rows = [json.loads(r) for r in (tmp_path / cli_gam.POLICY_METRICS).read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["physics_overflows"] == [0]
    assert 0 < rows[0]["env_steps"][0] <= 6                 # 2 episodes of at most 3 steps
    policy = json.loads((tmp_path / cli_gam.METRICS).read_text())["policy"]
    assert policy["physics_overflows"] == 0
    assert policy["recorded"]["physics_overflows"] == [0] and policy["recorded"]["grasps"] == 2
    with np.load(tmp_path / cli_gam.LABELS) as z:
        np.testing.assert_array_equal(z["overflow"], [False, False])

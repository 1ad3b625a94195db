"""Rendering (CPU, headless EGL): frames of a scripted BlockStack rollout, the goal markers, the
GIF; ``eval.py RUN --video`` on a tiny trained BlockStack run, and its one-line refusals."""

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mjxa2.core import render  # noqa: I001  (before envs_mjx: MUJOCO_GL / EGL_PLATFORM defaults)
import envs_mjx

ROOT = Path(__file__).resolve().parents[1]
T, E = 6, 2


@pytest.fixture(scope="module")
def env():
    return envs_mjx.make("block_stack", episode_length=T)


@pytest.fixture(scope="module")
def episodes(env):
    return render.rollout_states(env, n_episodes=E, policy="scripted")


@pytest.mark.slow
def test_scripted_rollout_states(env, episodes):
    m = env.mj_model
    assert episodes.qpos.shape == (T + 1, E, m.nq)
    assert episodes.mocap_pos.shape == (T + 1, E, m.nmocap, 3)
    assert episodes.goal.shape == (E, env.goal_size)
    assert episodes.success.shape == (T + 1, E) and episodes.success.dtype == bool
    assert np.all(np.isfinite(episodes.qpos))
    tip = episodes.qpos[:, 0, :3]                      # the gripper's free joint comes first
    assert np.linalg.norm(tip[-1] - tip[0]) > 0.02     # the scripted gripper moved
    with pytest.raises(ValueError, match="valid: agent, scripted"):
        render.rollout_states(env, policy="random")


@pytest.mark.slow
def test_render_frames_and_gif(env, episodes, tmp_path):
    m = env.mj_model
    markers = render.goal_markers(env, episodes.goal[0])
    assert len(markers) == env.n + 1                   # a box per block target, the tip target
    np.testing.assert_allclose(markers[0][2], episodes.goal[0][:3])
    chest = envs_mjx.make("chest_pick_and_place")     # block target at goal[1:4], tip at [4:7]
    goal = np.arange(8, dtype=float)
    (box, tip) = render.goal_markers(chest, goal)
    np.testing.assert_allclose(box[2], goal[1:4]); np.testing.assert_allclose(tip[2], goal[4:7])
    frames = render.render_frames(m, episodes.qpos[:, 0], episodes.mocap_pos[:, 0],
                                  markers=markers)
    assert frames.shape == (T + 1, 240, 320, 3) and frames.dtype == np.uint8
    assert frames.std() > 5                            # not a blank image
    moved = np.abs(frames[-1].astype(int) - frames[0].astype(int)).max(-1) > 10
    assert moved.sum() > 100                           # the gripper moves between frames
    bare = render.render_frames(m, episodes.qpos[:1, 0], episodes.mocap_pos[:1, 0])
    assert np.abs(bare[0].astype(int) - frames[0].astype(int)).max(-1).sum() > 0  # markers drawn
    side = render.render_frames(m, episodes.qpos[:1, 0], camera="side", width=160, height=120)
    assert side.shape == (1, 120, 160, 3)

    labelled = render.label_frames(frames, [f"t={t}" for t in range(len(frames))])
    path = render.write_gif(labelled, tmp_path / "v" / "scripted.gif", fps=25)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (320, 240) and im.n_frames == T + 1
        assert im.info["duration"] == 40


def _eval(capsys, argv):
    import eval as eval_cli

    with pytest.raises(SystemExit) as e:
        eval_cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1, err
    return err[0]


def test_video_refuses_non_mjx_runs_before_compiling(capsys):
    t = time.time()
    line = _eval(capsys, [str(ROOT / "bench" / "results" / "gdk25_fig4_9b"), "--video"])
    assert "needs a run of an MJX task (" in line and "block_stack" in line.split(";")[0]
    assert "grid_door_key_25 run" in line
    assert time.time() - t < 30


@pytest.mark.slow
@pytest.mark.xdist_group("render_video")   # no shared fixture: a group of its own
def test_video_of_a_trained_run(tmp_path, capsys):
    run = tmp_path / "run"
    train = subprocess.run(
        [sys.executable, "train.py", "--task", "block_stack", "--agent", "ddpg", "--seeds", "1",
         "--epochs", "1", "--cycles", "1", "--episodes", "2", "--updates-per-cycle", "2",
         "--test-episodes", "2", "--buffer", "2000", "--checkpoint-every", "1", "--quiet",
         "--out", str(run)], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert train.returncode == 0, train.stderr[-2000:]
    r = subprocess.run([sys.executable, "eval.py", str(run), "--video", "--video-episodes", "1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "epoch 1" in r.stdout and "per-episode success: [" in r.stdout
    assert "EGL" not in r.stderr, r.stderr[-2000:]      # the renderer was closed cleanly
    gif = run / "video.gif"
    assert f"video: {gif}" in r.stdout
    with Image.open(gif) as im:
        assert im.size == (320, 240) and im.n_frames == envs_mjx.default_config("block_stack").episode_length + 1

    # refusals: a bad camera, a run without a checkpoint
    assert "valid: front, side" in _eval(capsys, [str(run), "--video", "--camera", "top"])
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(run / "config.json", bare / "config.json")
    assert "has no checkpoint" in _eval(capsys, [str(bare), "--video"])

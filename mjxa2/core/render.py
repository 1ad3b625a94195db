"""Videos of MJX tasks: greedy test episodes rolled out in MJX, replayed and drawn with MuJoCo's
offscreen :class:`mujoco.Renderer`, written as a GIF (Pillow).

* :func:`rollout_states` — E greedy test episodes (final goal, no demonstrations, as the test
  episodes of :func:`mjxa2.a2.loop.make_rollout`) of a trained agent, or of the env's
  ``scripted_action``; returns per-step ``qpos`` / ``mocap_pos`` and success flags (numpy).
* :func:`render_frames` — one episode's ``qpos`` → RGB frames (``mj_forward`` + render), with
  the desired goal drawn as translucent markers (:func:`goal_markers`).
* :func:`write_gif` — frames → an animated GIF.

Headless: ``MUJOCO_GL=egl`` with ``EGL_PLATFORM=surfaceless`` renders on a CPU-only machine
(Mesa's software EGL; osmesa is not needed). Both are set with ``setdefault`` before mujoco is
imported, so a caller's choice (e.g. ``MUJOCO_GL=glfw``) wins; on a GPU machine MuJoCo's EGL
backend picks an EGL *device* explicitly, which the platform variable does not affect.
mujoco reads ``MUJOCO_GL`` once, when first imported (``envs_mjx`` imports it); if that happened
before this module with ``MUJOCO_GL`` unset, :func:`render_frames` switches MuJoCo's choice from
GLFW (which needs a display) to EGL (:func:`_use_egl_if_unchosen`).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")

from pathlib import Path  # noqa: E402
from typing import NamedTuple  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

POLICIES = ("agent", "scripted")


class Episodes(NamedTuple):
    qpos: np.ndarray       # (T+1, E, nq) per step, the reset state first
    mocap_pos: np.ndarray  # (T+1, E, nmocap, 3)
    goal: np.ndarray       # (E, goal_size) the final goal of each episode (at reset)
    success: np.ndarray    # (T+1, E) the final goal is achieved at that step (step 0: reset)

    @property
    def solved(self) -> np.ndarray:
        """(E,) the final goal was achieved at some step after the reset (the test success)."""
        return self.success[1:].any(axis=0)


def rollout_states(env, agent=None, agent_state=None, key=None, n_episodes: int = 3,
                   policy: str = "agent") -> Episodes:
    """``n_episodes`` parallel greedy test episodes of ``env.episode_length`` steps.

    ``policy="agent"``: ``agent.act(agent_state, obs, final_goal, key, None)`` (the
    deterministic test policy, as ``make_rollout`` without demonstrations);
    ``policy="scripted"``: ``env.scripted_action(state)`` (``agent`` is not used). An env that
    terminates or hits a physics fault is frozen at its last good state, as in the loop.
    Compiles one program (MJX on the CPU: seconds to a minute, depending on T).
    """
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; valid: {', '.join(POLICIES)}")
    key = jax.random.PRNGKey(0) if key is None else key
    E, I = n_episodes, env.num_subgoals

    final_goal = jax.vmap(lambda s: env.subgoals(s)[I - 1])  # the loop's test-mode goal

    @jax.jit
    def run(agent_state, key):  # the params as an argument, not as constants of the program
        k_reset, k_act = jax.random.split(key)
        s0 = jax.vmap(env.reset)(jax.random.split(k_reset, E))

        def body(carry, k):
            state, active = carry
            goal = final_goal(state)
            if policy == "scripted":
                action = jax.vmap(env.scripted_action)(state)
            else:
                action = agent.act(agent_state, state.obs["observation"], goal, k, None)
            nxt = jax.vmap(env.step)(state, action)
            ok = active & ~jax.vmap(env.physics_fault)(nxt)
            nxt = jax.tree.map(
                lambda n, o: jnp.where(ok.reshape(ok.shape + (1,) * (n.ndim - 1)), n, o),
                nxt, state)
            hit = env.goal_achieved(nxt.obs["achieved_goal"], goal) & ok
            d = nxt.pipeline_state
            return (nxt, ok & ~(nxt.done > 0)), (d.qpos, d.mocap_pos, hit)

        _, (qpos, mocap, hit) = jax.lax.scan(body, (s0, jnp.ones(E, bool)),
                                             jax.random.split(k_act, env.episode_length))
        d0, goal0 = s0.pipeline_state, final_goal(s0)
        hit0 = env.goal_achieved(s0.obs["achieved_goal"], goal0)
        return (jnp.concatenate([d0.qpos[None], qpos]),
                jnp.concatenate([d0.mocap_pos[None], mocap]), goal0,
                jnp.concatenate([hit0[None], hit]))

    return Episodes(*(np.asarray(x) for x in jax.device_get(run(agent_state, key))))


def goal_markers(env, goal) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Translucent markers ``(mjtGeom type, size, pos, rgba)`` for one desired goal, from the
    task's ``goal_parts()`` (block geom name or ``"tip"`` → offset of its xyz in the goal): a
    box per block target in the block's colour, a small grey sphere at the tip target."""
    parts = env.goal_parts() if hasattr(env, "goal_parts") else {}
    m, goal = env.mj_model, np.asarray(goal, np.float64)
    out = []
    for name, off in parts.items():
        if name == "tip":
            out.append((mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.006, 0, 0]),
                        goal[off:off + 3], np.array([0.1, 0.1, 0.1, 0.35], np.float32)))
        else:
            g = m.geom(name)
            out.append((mujoco.mjtGeom.mjGEOM_BOX, np.array(g.size, np.float64) * 1.02,
                        goal[off:off + 3], np.array([*g.rgba[:3], 0.3], np.float32)))
    return out


def _use_egl_if_unchosen() -> None:
    """mujoco was imported before this module with no ``MUJOCO_GL``: it picked GLFW, which needs
    a display. Switch its context class to EGL (``MUJOCO_GL`` is now ``egl``, by our default);
    an explicit ``MUJOCO_GL`` at mujoco's import is left alone. The EGL display is made
    lazily, and the GLFW path never imports PyOpenGL, so switching late is safe."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # another mujoco layout: leave its choice alone
        return
    if (getattr(gl_context, "_MUJOCO_GL", None) == "" and os.environ.get("MUJOCO_GL") == "egl"
            and "glfw" in getattr(gl_context.GLContext, "__module__", "")):
        from mujoco.egl import GLContext
        gl_context.GLContext = GLContext


def render_frames(mj_model, qpos, mocap_pos=None, camera: str = "front", width: int = 320,
                  height: int = 240, markers=()) -> np.ndarray:
    """Frames ``(N, height, width, 3)`` uint8 of the states ``qpos[N, nq]`` (and
    ``mocap_pos[N, nmocap, 3]``) seen from ``camera`` (a camera name of the model, or -1 for
    the free camera), with ``markers`` (see :func:`goal_markers`) added to every frame.
    ``width``/``height`` must fit the model's offscreen buffer (``<visual><global>``)."""
    _use_egl_if_unchosen()
    data = mujoco.MjData(mj_model)
    renderer = mujoco.Renderer(mj_model, height=height, width=width)
    frames = np.empty((len(qpos), height, width, 3), np.uint8)
    try:
        for t in range(len(qpos)):
            data.qpos[:] = qpos[t]
            if mocap_pos is not None and mj_model.nmocap:
                data.mocap_pos[:] = mocap_pos[t]
            mujoco.mj_forward(mj_model, data)
            renderer.update_scene(data, camera=camera)
            scene = renderer.scene
            for kind, size, pos, rgba in markers:
                if scene.ngeom >= scene.maxgeom:
                    break
                mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, size, pos,
                                    np.eye(3).reshape(-1), rgba)
                scene.ngeom += 1
            frames[t] = renderer.render()
    finally:
        renderer.close()  # else EGL complains at interpreter exit
    return frames


def label_frames(frames: np.ndarray, labels: list[str]) -> np.ndarray:
    """Copies of ``frames`` with ``labels[i]`` written in the top-left corner of frame i."""
    from PIL import Image, ImageDraw

    out = np.empty_like(frames)
    for i, (f, text) in enumerate(zip(frames, labels)):
        img = Image.fromarray(f)
        draw = ImageDraw.Draw(img)
        draw.rectangle((0, 0, 7 * len(text) + 6, 14), fill=(0, 0, 0))
        draw.text((3, 1), text, fill=(255, 255, 255))
        out[i] = np.asarray(img)
    return out


def write_gif(frames: np.ndarray, path, fps: float = 25) -> Path:
    """An animated GIF of ``frames`` (N, H, W, 3) uint8 at ``fps``, looping; returns the path."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=max(int(round(1000 / fps)), 20), optimize=False)
    return path

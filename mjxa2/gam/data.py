"""The recorded GAM grasp data set (thesis 6.4.1; original-code-notes.md, "GAM (chapter 6)").

:func:`record` runs the recording pipeline of 6.4.1 on a hook task:

1. ``n_scenes`` dropped hook piles (:meth:`envs_mjx.hooks.hook_scene.HookScene.generate`, vmapped over
   ``chunk`` scenes per program); the scenes still moving after the settle time are dropped;
2. each scene's point cloud (:func:`mjxa2.gam.camera.point_cloud`) and its ``grasps_per_scene``
   = 10 best antipodal grasps (:func:`mjxa2.gam.grasp_sampler.antipodal_grasps`);
3. each valid grasp executed (:meth:`HookScene.grasp`); it is *held* when both fingers touch one
   hook (:meth:`envs_mjx.hooks.hook_manip.HookManip.held`), and that hook is the grasped one (read from
   the simulation, not from the generator, which knows nothing of hooks);
   a scene or grasp whose physics overflowed (MuJoCo Warp:
   :meth:`envs_mjx.hooks.hook_scene.HookScene.physics_overflow`) counts as not settled / not held,
   and a stability rollout that overflowed as failed;
4. the held grasps' restart states gathered on the host and run through the stability test
   (:meth:`HookManip.stable`: each of the 12 CM actions once from the grasp state), in fixed-size
   padded batches of ``stab_chunk`` (one compiled program); the stable ones are kept;
5. the 256-d feature of every kept grasp (:func:`mjxa2.gam.pointnet.features`) from a PointNet
   trained self-supervised (:func:`mjxa2.gam.pointnet.train_encoder`, ``encoder_steps``) on the
   clouds of the first chunk (its first ``encoder_scenes``, settled or not: one compiled shape):
   clouds of the data set itself, but not all of them (16384 points per scene are not kept
   across chunks).

Per kept grasp the data set holds the restart state (``qpos``, ``qvel``, ``mocap_pos``,
``mocap_quat``, ``ctrl``, ``qacc_warmstart``: :func:`grasp_states` rebuilds the
:class:`envs_mjx.hooks.hook_manip.Grasp` with ``mjx.forward``; the stability test ran on exactly this
rebuilt state), the grasp pose (``tip``, ``rot``, ``quat``), ``hook``, ``width``, ``score``,
``feature`` and ``scene`` (its scene's index). :func:`save` writes a compressed ``.npz`` whose
``config`` entry is the generation config as a JSON string, ``counts`` likewise;
:func:`load` reads it back with numpy alone (this module imports JAX and MuJoCo lazily).

Deviations: the encoder is trained on the first chunk's clouds only (above); the grasped hook
is the one both fingers touch after closing (GraspNet's grasps carry no object label either).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

STATE_FIELDS = ("qpos", "qvel", "mocap_pos", "mocap_quat", "ctrl", "qacc_warmstart")
GRASP_FIELDS = ("tip", "rot", "quat", "hook", "width", "score", "feature", "scene")


@dataclasses.dataclass(frozen=True)
class RecordConfig:
    """Recording settings; 0 / empty means the default of the owning module's config."""

    chunk: int = 64
    """scenes per compiled program (generation, perception, grasp execution)"""
    stab_chunk: int = 256
    """held grasps per stability-test program (padded)"""
    grasps_per_scene: int = 10
    """TAGs proposed per scene (thesis 6.4.1: 10)"""
    settle_steps: int = 0
    """physics steps after the drop (0: HookConfig's 500)"""
    close_steps: int = 0
    """physics steps closing the fingers (0: HookConfig's 50)"""
    move_steps: int = 0
    """physics steps of each action (the stability test's, and those of every later stage's
    episodes on the data set; 0: ManipConfig's 40)"""
    action_settle_steps: int = 0
    """physics steps holding after each action (as ``move_steps``; 0: ManipConfig's 20)"""
    resolution: int = 0
    """rays per side of each camera view (0: CameraConfig's 64)"""
    n_points: int = 0
    """cloud points the candidates are tested against (0: GraspConfig's 2048)"""
    n_seeds: int = 0
    """grasp seeds per cloud (0: GraspConfig's 128)"""
    n_angles: int = 0
    """approach directions per seed (0: GraspConfig's 8)"""
    encoder_steps: int = 200
    """self-supervised encoder training steps"""
    encoder_batch: int = 64
    """grasps per encoder step"""
    encoder_hidden: tuple[int, ...] = (64, 128)
    """encoder shared-MLP layers before the 256-d output"""
    encoder_scenes: int = 64
    """the encoder trains on the clouds of the first chunk's first this many scenes"""
    fast_compile: bool = False
    """XLA backend optimisation level 0 (less compile time, slower programs: tests, smoke runs)"""


def resolved(cfg: RecordConfig) -> RecordConfig:
    """``cfg`` with each 0 field ("the owning module's default") replaced by that default —
    ``HookConfig``'s settle / close steps, ``ManipConfig``'s move / settle steps,
    ``CameraConfig``'s resolution, ``GraspConfig``'s points, seeds and angles: the settings a
    recording under ``cfg`` uses (:func:`task_configs`), as ``train.py gam`` records them."""
    from envs_mjx.hooks import hook_manip, hook_scene as hooks
    from mjxa2.gam import camera, grasp_sampler

    hc, mc = hooks.HookConfig(), hook_manip.ManipConfig()
    cc, gc = camera.CameraConfig(), grasp_sampler.GraspConfig()
    owners = {"settle_steps": hc.settle_steps, "close_steps": hc.close_steps,
              "move_steps": mc.move_steps, "action_settle_steps": mc.settle_steps,
              "resolution": cc.resolution, "n_points": gc.n_points, "n_seeds": gc.n_seeds,
              "n_angles": gc.n_angles}
    return dataclasses.replace(cfg, **{k: getattr(cfg, k) or v for k, v in owners.items()})


def physics_worlds(cfg: RecordConfig, *batches: int) -> int:
    """The largest batch one physics call of :func:`record` steps under ``cfg`` — a chunk's
    scenes × the placement candidates of a drop (:meth:`HookScene.drop_qpos`) or × its grasps,
    the stability chunk × the 12 CM actions — or of ``batches``: MuJoCo Warp's
    ``HookConfig.worlds`` (the bound for ``cfg.chunk`` scenes; :func:`stage_worlds` is the
    exact one of each stage)."""
    from envs_mjx.hooks import hook_manip, hook_scene as hooks

    cm = len(hook_manip.action_table(hook_manip.ManipConfig(action_set="CM")))
    return max(cfg.chunk * max(hooks.HookConfig().place_candidates, cfg.grasps_per_scene),
               cfg.stab_chunk * cm, *batches)


#: the ``train.py gam`` stages whose physics :func:`stage_worlds` sizes
STAGES = ("data", "policy", "evaluate", "gap", "filter")


def stage_worlds(stage: str, cfg: RecordConfig, n: int, *, seeds: int = 1, envs: int = 1,
                 label_batch: int = 4096, actions: str = "cm") -> int:
    """MuJoCo Warp's ``HookConfig.worlds`` for ``train.py gam`` stage ``stage``: the most
    worlds one physics call of that stage steps, every vmapped axis flattened (MuJoCo Warp's
    contact pool holds this × :func:`envs_mjx.gripper.scene.physics_capacity` contacts).

    * ``data`` (:func:`record` of ``n`` scenes under ``cfg``): a chunk's ``min(chunk, n)``
      scenes × the larger of a drop's placement candidates (32) and its ``grasps_per_scene``
      grasps, or the stability batch's ``min(stab_chunk, n · grasps_per_scene)`` grasps × the
      12 CM actions (:func:`physics_worlds` of those sizes);
    * ``policy`` (``n`` recorded grasps): the DQN's ``seeds`` × ``envs`` episodes of one
      iteration (the seeds' epochs are one vmapped program; none for ``actions`` ``slm``), or
      the evaluation after it, which labels ``min(label_batch, n)`` grasps at a time, one seed
      after the other;
    * ``evaluate``, ``gap``, ``filter``: ``min(label_batch, n)`` grasps at a time
      (:meth:`envs_mjx.hooks.hook_manip.HookManip.label_grasps`' batch; the filter runs the
      held-out grasps alone, at most as many)."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; valid: {', '.join(STAGES)}")
    if stage == "data":
        n = max(1, n)
        return physics_worlds(dataclasses.replace(
            cfg, chunk=max(1, min(cfg.chunk, n)),
            stab_chunk=max(1, min(cfg.stab_chunk, n * cfg.grasps_per_scene))))
    label = max(1, min(label_batch, n))
    if stage == "policy" and actions.upper() != "SLM":
        return max(seeds * envs, label)
    return label


def task_configs(task: str, cfg: RecordConfig, impl: str = "jax", worlds: int = 0):
    """The hook scene, camera, grasp, encoder and manipulation configs of hook task ``task``
    under ``cfg``'s overrides (its zero fields keep the defaults: :func:`resolved`). ``impl``:
    the scenes' physics (``HookConfig.impl``); ``worlds``: its MuJoCo Warp batch
    (``HookConfig.worlds``; :func:`stage_worlds`), 0: :func:`physics_worlds` (what
    :func:`record` under ``cfg`` steps at most)."""
    from envs_mjx.hooks import hook_manip, hook_scene as hooks
    from mjxa2.gam import camera, grasp_sampler, pointnet

    r = resolved(cfg)
    hook = dataclasses.replace(hooks.HookConfig(), task=task, settle_steps=r.settle_steps,
                               close_steps=r.close_steps, impl=impl,
                               worlds=worlds or physics_worlds(cfg))
    cam = dataclasses.replace(camera.CameraConfig(), resolution=r.resolution)
    grasp = dataclasses.replace(grasp_sampler.GraspConfig(), n_points=r.n_points,
                                n_seeds=r.n_seeds, n_angles=r.n_angles)
    enc = pointnet.EncoderConfig(hidden=tuple(cfg.encoder_hidden), steps=cfg.encoder_steps,
                                 batch=cfg.encoder_batch, grasp_cfg=grasp)
    manip = dataclasses.replace(hook_manip.ManipConfig(), move_steps=r.move_steps,
                                settle_steps=r.action_settle_steps)
    return hook, cam, grasp, enc, manip


def restart_state(data) -> dict:
    """The fields of an ``mjx.Data`` that :func:`restore` needs (any batch shape)."""
    return {f: getattr(data, f) for f in STATE_FIELDS}


def restore(scene, state: dict):
    """An ``mjx.Data`` of ``scene`` (unbatched) from :func:`restart_state`'s fields, forwarded."""
    from mujoco import mjx
    import jax.numpy as jnp

    d = scene.make_data().replace(**{f: jnp.asarray(state[f]) for f in STATE_FIELDS})
    return mjx.forward(scene.sys, d)


def grasp_states(scene, data: dict, index=None):
    """The batched :class:`envs_mjx.hooks.hook_manip.Grasp` of a loaded data set (rows ``index``)."""
    import jax
    import jax.numpy as jnp
    from envs_mjx.hooks.hook_manip import Grasp

    pick = (lambda a: a) if index is None else (lambda a: a[index])
    state = {f: jnp.asarray(pick(data[f])) for f in STATE_FIELDS}
    d = jax.jit(jax.vmap(lambda s: restore(scene, s)))(state)
    return Grasp(data=d, hook=jnp.asarray(pick(data["hook"]), jnp.int32))


def restart_grasps(data: dict, index=None):
    """The grasps of a loaded data set as a :class:`envs_mjx.hooks.hook_manip.Grasp` whose ``data`` is
    the restart-state dict (72 floats per "2C" grasp, not a full ``mjx.Data``), for
    :class:`FromRestart`."""
    import jax.numpy as jnp
    from envs_mjx.hooks.hook_manip import Grasp

    pick = (lambda a: a) if index is None else (lambda a: a[index])
    return Grasp(data={f: jnp.asarray(pick(data[f])) for f in STATE_FIELDS},
                 hook=jnp.asarray(pick(data["hook"]), jnp.int32))


class FromRestart:
    """A :class:`envs_mjx.hooks.hook_manip.HookManip` taking :func:`restart_grasps`' grasps: each
    episode first rebuilds its ``mjx.Data`` (:func:`restore`), so that a data set of 250000
    grasps fits in memory. Has what :func:`mjxa2.gam.policy.make_train` and ``label_grasps`` use."""

    def __init__(self, manip):
        self.manip = manip
        self.episode_steps, self.obs_size = manip.episode_steps, manip.obs_size
        self.num_actions = manip.num_actions

    def rollout(self, grasp, policy, key):
        from envs_mjx.hooks.hook_manip import Grasp
        g = Grasp(data=restore(self.manip.scene, grasp.data), hook=grasp.hook)
        return self.manip.rollout(g, policy, key)

    def label_grasps(self, policy_fn, states, batch_size=None):
        from envs_mjx.hooks.hook_manip import HookManip
        return HookManip.label_grasps(self, policy_fn, states, batch_size)


def task_programs(task: str, cfg: RecordConfig, impl: str = "jax", worlds: int = 0):
    """The scene, manipulation task and the jitted pieces of :func:`record` (``impl``,
    ``worlds``: :func:`task_configs`')."""
    import jax
    import jax.numpy as jnp

    from envs_mjx.hooks import hook_manip, hook_scene as hooks
    from mjxa2.gam import camera, grasp_sampler, pointnet

    hook_cfg, cam, gcfg, enc, manip_cfg = task_configs(task, cfg, impl, worlds)
    scene = hooks.HookScene(hook_cfg)
    manip = hook_manip.HookManip(scene, manip_cfg)
    keep, exclude = camera.hook_geoms(scene), camera.gripper_bodies(scene)
    jit = (lambda f: jax.jit(f, compiler_options={"xla_backend_optimization_level": 0})) \
        if cfg.fast_compile else jax.jit
    n_hooks, k = scene.n_hooks, cfg.grasps_per_scene

    def one_scene(key):
        k_gen, k_grasp = jax.random.split(key)
        d = scene.generate(k_gen)
        cloud = camera.point_cloud(scene.sys, d, keep, exclude, cam)
        g = grasp_sampler.antipodal_grasps(k_grasp, cloud.points, cloud.normals, cloud.valid, k, gcfg)

        def execute(tip, quat):
            gd = scene.grasp(d, tip, quat)
            on = jax.vmap(lambda h: manip.held(gd, h))(jnp.arange(n_hooks))
            held = jnp.any(on) & ~scene.physics_overflow(gd)
            return restart_state(gd), jnp.argmax(on).astype(jnp.int32), held

        state, hook, held = jax.vmap(execute)(g.tip, g.quat)
        return scene.settled(d) & ~scene.physics_overflow(d), cloud, g, state, hook, held & g.valid

    perceive = jit(jax.vmap(one_scene))

    def train(key, clouds):
        return pointnet.train_encoder(key, clouds, cfg=enc)

    train = jit(train)

    def feats(params, clouds, grasps):
        return jax.vmap(lambda c, g: pointnet.features(params, c.points, c.valid, g, enc))(
            clouds, grasps)

    feats = jit(feats)

    def stability(state, hook):
        return jax.vmap(lambda s, h: manip.stable(hook_manip.Grasp(restore(scene, s), h)))(
            state, hook)

    stability = jit(stability)
    return scene, manip, perceive, train, feats, stability, enc


def record(key, task: str, n_scenes: int, cfg: RecordConfig = RecordConfig(),
           log=None, programs=None, max_grasps: int = 0,
           impl: str = "jax") -> tuple[dict, dict]:
    """Record the grasp data set of ``task`` from ``n_scenes`` dropped scenes (module docstring):
    ``→ (arrays, counts)``, numpy arrays with one row per kept (held and stable) grasp, and the
    counts ``scenes``, ``settled``, ``proposed`` (valid TAGs of settled scenes), ``held``,
    ``stable``, ``kept`` and the wall times. ``max_grasps`` > 0: stop after the chunk that brings
    the stable grasps to it and keep the first ``max_grasps`` (the thesis' 250000 per task).
    ``programs``: ``(perceive, train, feats, stability)`` in place of :func:`task_programs`' (tests);
    ``impl``: the physics (``HookConfig.impl``), MuJoCo Warp's batch :func:`stage_worlds`'."""
    import jax

    log = log or (lambda *_: None)
    perceive, train, feats, stability = programs or task_programs(
        task, cfg, impl, stage_worlds("data", cfg, n_scenes))[2:6]
    t0 = time.time()
    chunk = max(1, min(cfg.chunk, n_scenes))
    n_chunks = -(-n_scenes // chunk)
    k_scenes, k_enc = jax.random.split(key)
    scene_keys = jax.random.split(k_scenes, n_chunks * chunk)
    n_enc = max(1, min(chunk, cfg.encoder_scenes, n_scenes))
    b = max(1, min(cfg.stab_chunk, n_scenes * cfg.grasps_per_scene))  # one compiled size
    params = None
    counts = {"scenes": 0, "settled": 0, "proposed": 0, "held": 0, "stable": 0}
    rows: dict[str, list] = {f: [] for f in STATE_FIELDS + GRASP_FIELDS}
    pending: dict[str, list] = {f: [] for f in STATE_FIELDS + GRASP_FIELDS}
    t_perceive = t_stab = 0.0

    def flush(final: bool):
        """Stability test of the pending held grasps, ``b`` at a time (the last batch padded)."""
        nonlocal t_stab
        n = sum(len(x) for x in pending["hook"])
        take = n if final else (n // b) * b
        if take == 0:
            return
        cat = {f: np.concatenate(pending[f]) for f in pending}
        for f in pending:                                  # the remainder waits
            pending[f][:] = [cat[f][take:]] if take < n else []
        t = time.time()
        for s in range(0, take, b):
            idx = np.arange(s, min(s + b, take))
            pad = np.concatenate([idx, np.full(b - len(idx), idx[0])])
            ok = np.asarray(stability({f: cat[f][pad] for f in STATE_FIELDS},
                                      cat["hook"][pad]))[:len(idx)]
            for f in cat:
                rows[f].append(cat[f][idx][ok])
            counts["stable"] += int(ok.sum())
        t_stab += time.time() - t

    for c in range(n_chunks):
        t = time.time()
        keys = scene_keys[c * chunk:(c + 1) * chunk]
        settled, clouds, g, state, hook, held = jax.device_get(perceive(keys))
        live = np.arange(c * chunk, (c + 1) * chunk) < n_scenes
        settled = np.asarray(settled) & live
        if params is None:
            params, losses = train(k_enc, jax.tree.map(lambda x: x[:n_enc], clouds))
            counts["encoder_loss_first"] = float(np.asarray(losses)[0, 0])
            counts["encoder_loss_last"] = float(np.asarray(losses)[-1, 0])
            counts["encoder_scenes"] = n_enc
        f = np.asarray(feats(params, clouds, g))
        t_perceive += time.time() - t
        prop = settled[:, None] & np.asarray(g.valid)
        ok = settled[:, None] & np.asarray(held)
        counts["scenes"] += int(live.sum())
        counts["settled"] += int(settled.sum())
        counts["proposed"] += int(prop.sum())
        counts["held"] += int(ok.sum())
        si, gi = np.nonzero(ok)
        for name in STATE_FIELDS:
            pending[name].append(np.asarray(state[name])[si, gi])
        pending["tip"].append(np.asarray(g.tip)[si, gi])
        pending["rot"].append(np.asarray(g.rot)[si, gi])
        pending["quat"].append(np.asarray(g.quat)[si, gi])
        pending["width"].append(np.asarray(g.width)[si, gi])
        pending["score"].append(np.asarray(g.score)[si, gi])
        pending["hook"].append(np.asarray(hook)[si, gi].astype(np.int32))
        pending["feature"].append(f[si, gi])
        pending["scene"].append((si + c * chunk).astype(np.int32))
        shapes = {f: pending[f][-1].shape[1:] for f in pending}
        flush(final=False)
        log(f"chunk {c + 1}/{n_chunks}: {counts}")
        if max_grasps and counts["stable"] >= max_grasps:
            break
    flush(final=True)
    arrays = {}
    for name in rows:
        parts = [np.asarray(x) for x in rows[name]]
        arrays[name] = np.concatenate(parts) if parts else np.zeros((0,) + shapes[name])
        arrays[name] = arrays[name][:max_grasps] if max_grasps else arrays[name]
    counts["kept"] = int(len(arrays["hook"]))
    counts["wall_perceive_s"] = round(t_perceive, 2)
    counts["wall_stability_s"] = round(t_stab, 2)
    counts["wall_s"] = round(time.time() - t0, 2)
    return arrays, counts


def dataset_config(task: str, n_scenes: int, cfg: RecordConfig, seed: int) -> dict:
    """The generation config stored with a data set."""
    return {"task": task, "n_scenes": n_scenes, "seed": seed, "record": dataclasses.asdict(cfg)}


def save(path, arrays: dict, config: dict, counts: dict) -> None:
    """A compressed ``.npz``: the arrays, ``config`` and ``counts`` as JSON strings."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, config=np.array(json.dumps(config)),
                        counts=np.array(json.dumps(counts)), **arrays)
    tmp.replace(path)


def load(path) -> tuple[dict, dict, dict]:
    """``→ (arrays, config, counts)`` of a :func:`save`\\ d data set (numpy only)."""
    with np.load(Path(path)) as z:
        arrays = {k: z[k] for k in z.files if k not in ("config", "counts")}
        config = json.loads(str(z["config"]))
        counts = json.loads(str(z["counts"])) if "counts" in z.files else {}
    return arrays, config, counts

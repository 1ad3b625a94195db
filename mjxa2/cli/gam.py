r"""``python train.py gam --hooks 2C|3C|4C|3C+|3S --stage data|policy|gap|filter|all --out DIR``:
the GAM pipeline of thesis ch. 6 (Algorithm 3), one stage at a time or all four in order.

* ``data``: record the grasp data set (:func:`mjxa2.gam.data.record`) → ``grasps.npz``;
* ``policy``: the manipulation DQN (:mod:`mjxa2.gam.policy`; ``--actions cm|hm|slm``, SLM has nothing
  to train) on the recorded grasps, ``--seeds`` seeds in one program → ``policy.npys``,
  ``policy_metrics.jsonl``; a run stopped mid-way resumes from its last finished epoch
  (``policy_partial.npys``, kept until the policy is saved) when run again with the same options
  (both :func:`mjxa2.core.checkpoint.save_checkpoint` files: tree paths checked on restore);
* ``gap``: every recorded grasp labelled by the greedy policy of the first seed
  (:meth:`envs_mjx.hooks.hook_manip.HookManip.label_grasps`) → ``labels.npz`` (the policy stage's
  evaluation saves them; a policy trained before that is run again here); GAP
  (:func:`mjxa2.gam.gap.train`) fitted on the grasps of ``1 − --test-split`` of the scenes →
  ``gap.msgpack``; held-out AUCs of the separation / drop heads and the movement MAE;
* ``evaluate`` (not part of ``all``): the trained policy's seeds run again from every recorded
  grasp (the Fig. 6.6 numbers the policy stage records; for policies trained before it did);
* ``filter``: Algorithm 3 on the held-out grasps (:mod:`mjxa2.gam.magf`, one program): GAP's
  predictions, MAGF strategies I, II, III (``--y1-min``, ``--y3-max``), the first seed's greedy
  policy run from every held-out grasp, and its separation / drop / movement on the kept grasps
  against all of them, and the share discarded.

``--data DIR`` takes DIR's recorded grasps (linked) in place of the data stage, so that SLM, HM
and CM are trained and compared on one data set (``experiments/gam_tables.sh``; ``eval.py --gam``
prints and draws Fig. 6.6 / 6.7). Every stage adds its section to ``metrics.json`` and its
settings to ``config.json`` in ``--out``. Defaults are the thesis scale (250000 recorded grasps,
from at most 40000 scenes; DQN 2e6 env steps; GAP 10000 steps); every number can be lowered for
a smoke run; the options are the fields of the stages' config dataclasses (their defaults, their
docstrings as help; :func:`record_preset`). Bad input exits with code 2 and one line, before any
compilation.

``--physics-impl jax|warp|auto`` (default auto: warp on an NVIDIA GPU when warp-lang imports, else
jax): the hook scenes' physics, recorded in ``config.json`` (``physics.impl``) and used by every
later stage in ``--out`` and by a run on its ``--data`` (auto keeps it, another choice exits 2);
MuJoCo Warp's batch is each stage's own (:func:`mjxa2.gam.data.stage_worlds`). An episode whose
physics ran out of contact room (MuJoCo Warp) is left out and counted (``physics_overflows``), with
a WARNING line, also under ``--quiet``.

CPU smoke run (2C, 8 scenes; about 3 minutes cold on 2 cores, most of it compiling)::

    python train.py gam --hooks 2C --out runs/gam-smoke --scenes 8 --chunk 8 --stab-chunk 32 \
        --settle-steps 300 --resolution 32 --n-points 512 --n-seeds 64 --encoder-steps 20 \
        --encoder-hidden 32 --steps 960 --envs 8 --iterations 20 --buffer 2000 --warmup 100 \
        --epsilon-steps 500 --target-period 50 --dqn-hidden 64,64 --gap-steps 200 \
        --gap-batch 64 --gap-hidden 64,64 --label-batch 64 --test-split 0.5 --fast-compile
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from mjxa2.cli import common as cli, flags, runner

HOOKS = ("2C", "3C", "4C", "3C+", "3S")         # envs_mjx.hooks.hook_scene.TASKS (tested to agree)
STAGES = ("data", "policy", "gap", "filter")
EXTRA_STAGES = ("evaluate",)                    # not part of "all"
ACTIONS = ("cm", "hm", "slm")
GRASPS, POLICY, LABELS, GAP, METRICS = ("grasps.npz", "policy.npys", "labels.npz",
                                        "gap.msgpack", "metrics.json")
PARTIAL = "policy_partial.npys"         # the policy stage's last finished epoch (resume)
POLICY_METRICS = "policy_metrics.jsonl"
NEEDS = {"data": (), "policy": (GRASPS,), "gap": (GRASPS, POLICY),
         "filter": (GRASPS, POLICY, LABELS, GAP), "evaluate": (GRASPS, POLICY)}


@dataclasses.dataclass(frozen=True)
class GamRunConfig:
    """The pipeline's own settings (those of no module's config), at the thesis scale."""

    seed: int = 0
    """random seed of the data and GAP"""
    grasps: int = 250_000
    """recorded grasps wanted (0: all of --scenes); stops early"""
    scenes: int = 40_000
    """most dropped scenes (10 TAGs each)"""
    seeds: int = 1
    """DQN seeds, one vmapped program"""
    steps: int = 2_000_000
    """DQN env-step budget per seed"""
    label_batch: int = 4096
    """grasps labelled at a time (the evaluation, GAP labels and the filter's episodes)"""
    test_split: float = 0.2
    """share of scenes held out"""
    y1_min: float = 0.5
    """MAGF intent: separation ≥ y1-min"""
    y3_max: float = 0.01
    """MAGF intent: movement ≤ y3-max, m"""


#: the options of each config dataclass (``--kebab-name`` unless ``*_FLAGS`` names another),
#: in the sections of ``config.json`` they are recorded in
RECORD_FIELDS = ("chunk", "stab_chunk", "settle_steps", "close_steps", "move_steps",
                 "action_settle_steps", "resolution", "n_points", "n_seeds", "n_angles",
                 "encoder_steps", "encoder_hidden", "fast_compile")
TRAIN_FIELDS, TRAIN_FLAGS = ("num_envs", "iterations"), {"num_envs": "--envs"}
DQN_FIELDS = ("buffer_size", "warmup_steps", "epsilon_steps", "target_period", "hidden")
DQN_FLAGS = {"buffer_size": "--buffer", "warmup_steps": "--warmup",
             "epsilon_steps": "--epsilon-steps", "target_period": "--target-period"}
GAP_FIELDS, GAP_FLAGS = ("steps", "batch_size", "hidden"), {"batch_size": "--gap-batch"}
#: the RecordConfig fields whose 0 stands for another module's default (resolved on the CLI)
RESOLVED_FIELDS = ("settle_steps", "close_steps", "move_steps", "action_settle_steps",
                   "resolution", "n_points", "n_seeds", "n_angles")


def record_preset():
    """The command line's :class:`mjxa2.gam.data.RecordConfig`: the dataclass's defaults, each
    0 field (which stands for the owning module's default: ``HookConfig``'s 500 settle steps,
    ``CameraConfig``'s 64 rays, …) resolved to that default (:func:`mjxa2.gam.data.resolved`),
    so that ``config.json`` records the values a run used. The only place where the command
    line's defaults differ from the dataclasses' (every other option's default is its field's),
    and not in effect: the same recording."""
    from mjxa2.gam import data as gam_data
    return gam_data.resolved(gam_data.RecordConfig())


def fail(message: str):
    cli.fail("train.py gam", message)


def build_parser():
    """The command line: the stage options, then one option per field of the config
    dataclasses (:mod:`mjxa2.cli.flags`: typed, defaulted and helped by the field)."""
    from envs_mjx.gripper import scene
    from mjxa2.agents.gam_dqn import GamDQNConfig
    from mjxa2.gam.data import RecordConfig
    from mjxa2.gam.gap import GAPConfig
    from mjxa2.gam.policy import GamTrainConfig

    p = cli.Parser(prog="train.py gam", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hooks", default="3C", help=" | ".join(HOOKS))
    p.add_argument("--stage", default="all", help=" | ".join(STAGES + ("all",) + EXTRA_STAGES))
    p.add_argument("--out", default=None, help="run directory (required)")
    p.add_argument("--actions", default="cm", help="manipulation action set: cm | hm | slm")
    p.add_argument("--data", default=None,
                   help="a run directory whose recorded grasps to use (linked into --out; "
                        "replaces the data stage: one data set, several action sets)")
    p.add_argument("--physics-impl", default="auto", metavar="IMPL",
                   help=f"{' | '.join(scene.IMPLS)}: the hook scenes' physics, MJX-JAX or MuJoCo "
                        "Warp (auto, the default: warp on an NVIDIA GPU when warp-lang is "
                        "installed, else jax); the run records the resolved one and every "
                        "later stage, and a run on its --data, uses it")
    flags.add_fields(p, GamRunConfig, ("seed",))
    p.add_argument("--quiet", action="store_true", help="less output (warnings still printed)")
    g = p.add_argument_group("data stage (mjxa2.gam.data.RecordConfig; 0: the owning "
                             "module's default, recorded resolved)")
    flags.add_fields(g, GamRunConfig, ("grasps", "scenes"))
    flags.add_fields(g, RecordConfig, RECORD_FIELDS, defaults=record_preset())
    g = p.add_argument_group("policy stage (mjxa2.gam.policy.GamTrainConfig, "
                             "mjxa2.agents.gam_dqn.GamDQNConfig)")
    flags.add_fields(g, GamRunConfig, ("seeds", "steps"))
    flags.add_fields(g, GamTrainConfig, TRAIN_FIELDS, TRAIN_FLAGS)
    flags.add_fields(g, GamDQNConfig, DQN_FIELDS, DQN_FLAGS, prefix="dqn_")
    g = p.add_argument_group("gap and filter stages (mjxa2.gam.gap.GAPConfig)")
    flags.add_fields(g, GamRunConfig, ("label_batch",))
    flags.add_fields(g, GAPConfig, GAP_FIELDS, GAP_FLAGS, prefix="gap_")
    flags.add_fields(g, GamRunConfig, ("test_split", "y1_min", "y3_max"))
    return p


def validate(args) -> dict:
    if args.hooks not in HOOKS:
        fail(f"unknown --hooks {args.hooks!r}; valid: {', '.join(HOOKS)}")
    if args.stage not in STAGES + ("all",) + EXTRA_STAGES:
        fail(f"unknown --stage {args.stage!r}; valid: "
             f"{', '.join(STAGES + ('all',) + EXTRA_STAGES)}")
    if args.actions not in ACTIONS:
        fail(f"unknown --actions {args.actions!r}; valid: {', '.join(ACTIONS)}")
    from envs_mjx.gripper import scene
    if args.physics_impl not in scene.IMPLS:
        fail(f"unknown --physics-impl {args.physics_impl!r}; valid: {', '.join(scene.IMPLS)}")
    if args.out is None:
        fail("--out DIR is required")
    if not 0.0 <= args.y1_min <= 1.0:
        fail(f"--y1-min must lie in [0, 1], got {args.y1_min}")
    if not args.y3_max >= 0.0:
        fail(f"--y3-max must be >= 0 (m), got {args.y3_max}")
    if not 0.0 <= args.test_split < 1.0:
        fail(f"--test-split must lie in [0, 1), got {args.test_split}")
    for name, value, low in (("--scenes", args.scenes, 1), ("--grasps", args.grasps, 0),
                             ("--chunk", args.chunk, 1), ("--stab-chunk", args.stab_chunk, 1),
                             ("--settle-steps", args.settle_steps, 1),
                             ("--close-steps", args.close_steps, 1),
                             ("--move-steps", args.move_steps, 1),
                             ("--action-settle-steps", args.action_settle_steps, 1),
                             ("--resolution", args.resolution, 2),
                             ("--n-points", args.n_points, 16), ("--n-seeds", args.n_seeds, 1),
                             ("--n-angles", args.n_angles, 1),
                             ("--encoder-steps", args.encoder_steps, 1),
                             ("--seeds", args.seeds, 1), ("--steps", args.steps, 1),
                             ("--envs", args.num_envs, 1),
                             ("--iterations", args.iterations, 1),
                             ("--buffer", args.dqn_buffer_size, 1),
                             ("--warmup", args.dqn_warmup_steps, 0),
                             ("--epsilon-steps", args.dqn_epsilon_steps, 1),
                             ("--target-period", args.dqn_target_period, 1),
                             ("--label-batch", args.label_batch, 1),
                             ("--gap-steps", args.gap_steps, 1),
                             ("--gap-batch", args.gap_batch_size, 1), ("--seed", args.seed, 0)):
        if value < low and not (value == 0 and name[2:].replace("-", "_") in RESOLVED_FIELDS):
            fail(f"{name} must be >= {low}, got {value:g}")
    for name, layers in (("--encoder-hidden", args.encoder_hidden),
                         ("--dqn-hidden", args.dqn_hidden), ("--gap-hidden", args.gap_hidden)):
        if not layers or min(layers) < 1:
            fail(f"{name} must be positive layer sizes like 64,64, got "
                 f"{','.join(map(str, layers))!r}")
    out = Path(args.out)
    runner.check_out("train.py gam", out)
    stages = STAGES if args.stage == "all" else (args.stage,)
    src = None
    if args.data is not None:
        data = Path(args.data)
        if args.stage == "data":
            fail("--data replaces the data stage; choose --stage policy, gap, filter or all")
        if not (data / GRASPS).exists():
            fail(f"--data {data} holds no {GRASPS}; run --stage data there first")
        if (out / GRASPS).exists() and (out / GRASPS).resolve() != (data / GRASPS).resolve():
            fail(f"{out / GRASPS} already exists and is not {data / GRASPS}")
        stages = tuple(s for s in stages if s != "data")
        src = _json(data / "config.json")
        if src.get("hooks", args.hooks) != args.hooks:
            fail(f"--data {data} holds a {src['hooks']} data set, not {args.hooks}")
    if stages[0] == "data" and (out / GRASPS).exists():
        fail(f"{out / GRASPS} already exists; choose another --out or run a later --stage")
    for f in NEEDS[stages[0]]:
        if not (out / f).exists() and not (f == GRASPS and args.data is not None):
            fail(f"--stage {stages[0]} needs {out / f}; run the earlier stages first")
    old = {}
    if stages[0] != "data":
        old = _json(out / "config.json")
        _json(out / METRICS)
        _rows(out)
        if old.get("hooks", args.hooks) != args.hooks:
            fail(f"{out} holds a {old['hooks']} run, not {args.hooks}")
    recorded = (out, old) if old else (Path(args.data), src) if src else None
    return run_config(args, stages, physics_impl(args.physics_impl, recorded))


def physics_impl(requested: str, recorded) -> str:
    """The run's physics implementation: ``requested`` (``--physics-impl``) resolved
    (:func:`envs_mjx.gripper.scene.resolve_impl`) for a run that records none; else the one
    ``recorded`` — ``(directory, its config.json)``: the run's own where a later stage goes on
    in ``--out``, a new run's on ``--data`` the data set's; a config without ``physics`` ran on
    MJX-JAX — which ``auto`` keeps and any other choice must equal: one data set, one physics.
    Exits 2 with one line otherwise (before anything is compiled)."""
    from envs_mjx.gripper import scene
    if recorded is not None:
        where, config = recorded
        impl = (config.get("physics") or {}).get("impl", "jax")
        if impl not in ("jax", "warp"):
            fail(f"{where / 'config.json'}: physics.impl {impl!r} is not jax or warp")
        if requested not in ("auto", impl):
            fail(f"{where} ran on --physics-impl {impl} (its config.json), not {requested}; "
                 f"valid here: {impl}, auto (one data set, one physics: record another in "
                 f"another --out)")
        requested = impl
    try:
        return scene.resolve_impl(requested)
    except ValueError as e:
        fail(str(e))


def run_config(args, stages, impl: str) -> dict:
    """The run config of validated ``args`` (its sections as ``config.json`` records them)."""
    from mjxa2.agents.gam_dqn import GamDQNConfig
    from mjxa2.gam import data as gam_data
    from mjxa2.gam.gap import GAPConfig
    from mjxa2.gam.policy import GamTrainConfig

    run = GamRunConfig(**flags.values(args, GamRunConfig,
                                      [f.name for f in dataclasses.fields(GamRunConfig)]))
    rec = gam_data.resolved(gam_data.RecordConfig(**flags.values(args, gam_data.RecordConfig,
                                                                 RECORD_FIELDS)))
    train = GamTrainConfig(**flags.values(args, GamTrainConfig, TRAIN_FIELDS))
    dqn = GamDQNConfig(**flags.values(args, GamDQNConfig, DQN_FIELDS, prefix="dqn_"))
    gap = GAPConfig(**flags.values(args, GAPConfig, GAP_FIELDS, prefix="gap_"))
    record = {k: getattr(rec, k) for k in RECORD_FIELDS}
    record["encoder_hidden"] = list(rec.encoder_hidden)
    return {"hooks": args.hooks, "stages": list(stages), "actions": args.actions,
            "seed": run.seed, "data": None if args.data is None else str(Path(args.data)),
            "physics": {"impl": impl}, "record": record,
            "scenes": run.scenes, "grasps": run.grasps,
            "policy": {"actions": args.actions, "seeds": run.seeds, "steps": run.steps,
                       "envs": train.num_envs, "iterations": train.iterations,
                       "buffer": dqn.buffer_size, "warmup": dqn.warmup_steps,
                       "epsilon_steps": dqn.epsilon_steps, "target_period": dqn.target_period,
                       "hidden": list(dqn.hidden)},
            "gap": {"steps": gap.steps, "batch": gap.batch_size, "hidden": list(gap.hidden),
                    "test_split": run.test_split, "label_batch": run.label_batch},
            "filter": {"y1_min": run.y1_min, "y3_max": run.y3_max}}


# --- run-directory helpers -----------------------------------------------------------------------
def _json(path: Path) -> dict:
    """The JSON object in ``path`` ({} where there is none); exit 2 naming a damaged file."""
    from mjxa2.core import runfiles
    if not path.exists():
        return {}
    try:
        value = runfiles.read_json(path)
        if not isinstance(value, dict):
            raise runfiles.RunFileError(f"{path}: not a JSON object")
    except runfiles.RunFileError as e:
        fail(str(e))
    return value


def _rows(out: Path) -> list[dict]:
    """The policy stage's metrics rows; exit 2 naming a damaged line."""
    from mjxa2.core import metrics, runfiles
    try:
        return metrics.load_metrics(out, POLICY_METRICS)
    except runfiles.RunFileError as e:
        fail(str(e))


def _update_json(path: Path, section: str, value) -> None:
    from mjxa2.core import runfiles
    old = _json(path)
    old[section] = _finite(runfiles.to_jsonable(value))
    runfiles.write_text(path, json.dumps(old, indent=2) + "\n")


def _finite(x):
    """NaN (an AUC of one class) → null, so that metrics.json stays standard JSON."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return None if isinstance(x, float) and x != x else x


def _save_config(out: Path, config: dict, stage: str) -> None:
    path = out / "config.json"
    old = _json(path)
    old["hooks"] = config["hooks"]
    old["physics"] = config["physics"]
    if config.get("data"):
        old["data"] = config["data"]
    if stage == "data":
        old[stage] = config["record"] | {"scenes": config["scenes"], "grasps": config["grasps"],
                                         "seed": config["seed"]}
    elif stage in STAGES:                       # evaluate uses the saved policy settings
        old[stage] = config[stage]
    from mjxa2.core import runfiles
    runfiles.write_text(path, json.dumps(runfiles.to_jsonable(old), indent=2) + "\n")


def _task(out: Path, actions: str, config: dict, stage: str, **batches):
    """The scene and manipulation task of the recorded data set, with action set ``actions``,
    on the run's physics (``config["physics"]["impl"]``), MuJoCo Warp's batch sized for
    ``stage`` (:func:`mjxa2.gam.data.stage_worlds` with ``batches``: ``seeds``, ``envs``,
    ``label_batch``)."""
    from envs_mjx.hooks import hook_manip, hook_scene as hooks
    from mjxa2.gam import data as gam_data

    arrays, dcfg, _ = gam_data.load(out / GRASPS)
    rc = gam_data.RecordConfig(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in dcfg["record"].items()})
    worlds = gam_data.stage_worlds(stage, rc, len(arrays["hook"]), actions=actions, **batches)
    hook_cfg, _, _, _, manip_cfg = gam_data.task_configs(
        dcfg["task"], rc, _impl(config), worlds)
    scene = hooks.HookScene(hook_cfg)
    manip = hook_manip.HookManip(scene, dataclasses.replace(manip_cfg,
                                                            action_set=actions.upper()))
    return scene, manip, arrays, dcfg


def _impl(config: dict) -> str:
    """The run's physics implementation (a config without one: MJX-JAX)."""
    return (config.get("physics") or {}).get("impl", "jax")


def _warn_overflows(log, n: int, total: int, what: str) -> None:
    """The loud line for ``n`` of ``total`` episodes whose physics ran out of room."""
    if n:
        log(f"WARNING: the physics ran out of contact room in {n} of {total} {what} (MuJoCo "
            f"Warp dropped contacts; those episodes were left out and counted in "
            f"physics_overflows): envs_mjx.gripper.scene.physics_capacity underestimates this "
            f"scene, or mjxa2.gam.data.stage_worlds this stage's batch")


def _jit(config: dict, f):
    """``jax.jit``, at XLA optimisation level 0 under ``--fast-compile`` (smoke runs)."""
    import jax
    fast = config["record"]["fast_compile"]
    return jax.jit(f, compiler_options={"xla_backend_optimization_level": 0} if fast else None)


def _agent(manip, pcfg: dict):
    from mjxa2.agents import gam_dqn
    cfg = gam_dqn.GamDQNConfig(hidden=tuple(pcfg["hidden"]), buffer_size=pcfg["buffer"],
                               warmup_steps=pcfg["warmup"], epsilon_steps=pcfg["epsilon_steps"],
                               target_period=pcfg["target_period"])
    return gam_dqn.make_gam_dqn(manip.obs_size, manip.num_actions, cfg)


def _split(scenes, test_split: float, seed: int):
    """(train, test) masks over grasps, whole scenes held out; all grasps in both if 1 scene."""
    import numpy as np
    ids = np.unique(scenes)
    rng = np.random.default_rng(seed)
    n_test = int(round(test_split * len(ids)))
    n_test = min(max(n_test, 1 if test_split > 0 else 0), len(ids) - 1)
    if n_test <= 0:
        every = np.ones(len(scenes), bool)
        return every, every
    test = np.isin(scenes, rng.permutation(ids)[:n_test])
    return ~test, test


# --- stages --------------------------------------------------------------------------------------
def stage_data(out: Path, config: dict, log) -> dict:
    import jax

    from mjxa2.gam import data as gam_data
    r = config["record"]
    cfg = gam_data.RecordConfig(**{k: tuple(v) if isinstance(v, list) else v
                                   for k, v in r.items()})
    arrays, counts = gam_data.record(jax.random.PRNGKey(config["seed"]), config["hooks"],
                                     config["scenes"], cfg, log=log,
                                     max_grasps=config["grasps"], impl=_impl(config))
    gam_data.save(out / GRASPS, arrays,
                  gam_data.dataset_config(config["hooks"], config["scenes"], cfg, config["seed"]),
                  counts)
    if counts["stable"] == 0:
        log("warning: no grasp was held and stable; later stages need at least one")
    return counts


def stage_policy(out: Path, config: dict, log) -> dict:
    import jax
    import numpy as np

    from mjxa2.gam import policy as gam, data as gam_data
    from mjxa2.core import checkpoint, metrics, runfiles
    pcfg = config["policy"]
    scene, manip, arrays, _ = _task(out, pcfg["actions"], config, "policy", seeds=pcfg["seeds"],
                                    envs=pcfg["envs"],
                                    label_batch=config["gap"]["label_batch"])
    t0 = time.time()
    if manip.num_actions == 0:                              # SLM: the lift alone
        result = {"actions": "slm", "trained": False,
                  "recorded": _evaluate(config, manip, arrays, None, None, log, out)}
        _update_json(out / METRICS, "policy", result)
        checkpoint.save_checkpoint(out, {}, {"actions": "slm"}, POLICY)   # last: the "done" mark
        return result
    if len(arrays["hook"]) == 0:
        fail(f"{out / GRASPS} holds no grasp to train on")
    if pcfg["buffer"] < pcfg["envs"] * manip.episode_steps:   # one iteration's transitions
        fail(f"--buffer must hold one iteration's transitions: >= --envs × episode steps = "
             f"{pcfg['envs']} × {manip.episode_steps} = {pcfg['envs'] * manip.episode_steps}, "
             f"got {pcfg['buffer']}")
    grasps = gam_data.restart_grasps(arrays)
    agent = _agent(manip, pcfg)
    tcfg = gam.GamTrainConfig(num_envs=pcfg["envs"], iterations=pcfg["iterations"])
    init, epoch = gam.make_train(gam_data.FromRestart(manip), agent, tcfg)
    per_epoch = pcfg["envs"] * manip.episode_steps * pcfg["iterations"]
    n_epochs = max(1, -(-pcfg["steps"] // per_epoch))
    keys = jax.random.split(jax.random.PRNGKey(config["seed"] + 1), pcfg["seeds"])
    shapes = jax.eval_shape(jax.vmap(init), keys)     # the partial state checked, not compiled
    path = out / POLICY_METRICS
    options = {"policy": pcfg, "seed": config["seed"]}
    try:
        done, ts, wall0 = load_partial(out, options, shapes)
    except runfiles.RunFileError as e:
        fail(str(e))
    if done:
        log(f"policy: resumed after epoch {done}/{n_epochs} ({out / PARTIAL})")
    else:
        ts = jax.jit(jax.vmap(init))(keys)
        path.unlink(missing_ok=True)
    t0 -= wall0
    ts = jax.device_put(ts, jax.devices()[0])
    run = jax.jit(jax.vmap(epoch, in_axes=(0, None)))     # long-running: always optimised

    def one_epoch(ts, e):
        ts, m = run(ts, grasps)
        m = {k: np.asarray(v).sum(axis=-1) if k == "physics_overflows"
             else np.asarray(v).mean(axis=-1) for k, v in jax.device_get(m).items()}
        return ts, {"env_steps": np.asarray(ts.env_steps), **m}

    def report(e, m):
        lines = [f"policy epoch {e + 1}/{n_epochs}: env steps {int(np.mean(m['env_steps']))}, "
                 f"separated {np.mean(m['separated']):.3f}, dropped {np.mean(m['dropped']):.3f}, "
                 f"return {np.mean(m['return']):.2f}"]
        _warn_overflows(lines.append, int(np.sum(m["physics_overflows"])),
                        pcfg["seeds"] * tcfg.num_envs * tcfg.iterations,
                        f"training episodes of policy epoch {e + 1}")
        return lines

    ts, stopped = runner.run_epochs(
        out, ts, done, n_epochs, one_epoch, report, progress=False, say=log, wall0=wall0,
        meta={"options": runfiles.to_jsonable(options)}, metrics=POLICY_METRICS, checkpoint=PARTIAL,
        again="the same command (the policy stage resumes)")
    if stopped:
        return None
    last = metrics.load_metrics(out, POLICY_METRICS)[-1]       # the final epoch's metrics
    m = {k: np.asarray(v) for k, v in last.items() if k not in ("epoch", "env_steps", "wall_s")}
    overflows = int(sum(np.sum(r.get("physics_overflows", 0))       # every epoch, every seed
                        for r in metrics.load_metrics(out, POLICY_METRICS)))
    result = {"actions": pcfg["actions"], "trained": True, "epochs": n_epochs,
              "physics_overflows": overflows,
              "env_steps": np.asarray(ts.env_steps), "updates": np.asarray(ts.agent.updates),
              "final": {k: v for k, v in m.items()}, "wall_train_s": round(time.time() - t0, 2),
              "recorded": _evaluate(config, manip, arrays, agent, ts.agent, log, out)}
    result["wall_s"] = round(time.time() - t0, 2)
    _update_json(out / METRICS, "policy", result)
    checkpoint.save_checkpoint(out, ts.agent, {"actions": pcfg["actions"]}, POLICY)   # "done" mark
    (out / PARTIAL).unlink(missing_ok=True)
    return result


def save_partial(out: Path, options: dict, epochs: int, ts, wall_s: float) -> None:
    """The policy stage's whole training state (networks, optimiser, buffer, RNG) after
    ``epochs`` epochs, with the options it was trained under (policy options, seed) in its
    header (as :func:`mjxa2.cli.runner.run_epochs` writes it): :func:`mjxa2.core.checkpoint.save_checkpoint`,
    atomic, so a run killed at any moment (a GPU call's limit) resumes from its last epoch."""
    from mjxa2.core import checkpoint, runfiles
    checkpoint.save_checkpoint(out, ts, {"epoch": epochs, "wall_s": round(wall_s, 2),
                                 "options": runfiles.to_jsonable(options)}, PARTIAL)


def load_partial(out: Path, options: dict, template):
    """``(epochs done, state, wall s)`` from :func:`save_partial`'s file when it was written
    under the same ``options``; else ``(0, template, 0.0)`` (a fresh start). The metrics
    file keeps the rows of the epochs done. A damaged file, or one whose tree paths, shapes
    or dtypes differ from ``template``'s, raises :class:`mjxa2.core.runfiles.RunFileError`."""
    from mjxa2.core import checkpoint, metrics, runfiles
    if not (out / PARTIAL).exists():
        return 0, template, 0.0
    meta = checkpoint.check_checkpoint(out, template, PARTIAL)
    if meta.get("options") != json.loads(json.dumps(runfiles.to_jsonable(options))):
        return 0, template, 0.0
    done = meta.get("epoch")
    if type(done) is not int or done < 1:
        raise runfiles.RunFileError(f"{out / PARTIAL}: its header has no epoch count")
    metrics.check_epochs(out, metrics.load_metrics(out, POLICY_METRICS), done, POLICY_METRICS)
    state = checkpoint.load_checkpoint(out, template, PARTIAL)
    metrics.truncate_metrics(out, done, POLICY_METRICS)
    return done, state, meta.get("wall_s", 0.0)


def _evaluate(config: dict, manip, arrays: dict, agent, states, log, out: Path | None) -> dict:
    """Thesis Fig. 6.6's numbers: each seed's greedy policy (SLM: the lift alone) run once from
    every recorded grasp → per-seed separation (success) rate, drop rate and mean movement of
    the other hooks (m), over the grasps whose episode's physics did not overflow (MuJoCo Warp;
    ``physics_overflows``: per seed, the others). With ``out``, the first seed's per-grasp
    outcomes (and ``overflow``) are saved there as the GAP labels (``labels.npz``), so the gap
    stage need not simulate them again."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mjxa2.gam import policy as gam, data as gam_data
    from mjxa2.core import runfiles
    t = time.time()
    task = gam_data.FromRestart(manip)
    grasps = gam_data.restart_grasps(arrays)
    batch = min(config["gap"]["label_batch"], len(arrays["hook"]))
    if agent is None:
        run = jax.jit(lambda g: task.label_grasps(lambda obs: jnp.zeros((), jnp.int32), g, batch))
        labels = [run(grasps)]
    else:
        run = jax.jit(lambda st, g: task.label_grasps(gam.greedy_policy(agent, st), g, batch))
        n = jax.tree.leaves(states)[0].shape[0]
        labels = [run(jax.tree.map(lambda x: x[i], states), grasps) for i in range(n)]
    labels = [_label_arrays(lab) for lab in labels]
    sound = [~lab["overflow"] for lab in labels]
    res = {k: [float(np.mean(lab[k][ok])) if ok.any() else None
               for lab, ok in zip(labels, sound)] for k in ("separated", "dropped", "movement")}
    res["grasps"] = int(len(arrays["hook"]))
    res["physics_overflows"] = [int(np.sum(~ok)) for ok in sound]
    if out is not None:                     # the first seed's outcomes are GAP's labels
        runfiles.atomic_write(out / LABELS, lambda f: np.savez_compressed(f, **labels[0]))
        res["labels"] = LABELS
    res["wall_s"] = round(time.time() - t, 2)
    _warn_overflows(log, sum(res["physics_overflows"]), len(labels) * res["grasps"],
                    "evaluation episodes (the recorded grasps)")
    rate = lambda k: np.mean([v for v in res[k] if v is not None] or [np.nan])
    log(f"greedy {manip.cfg.action_set} on {res['grasps']} recorded grasps: separated "
        f"{rate('separated'):.3f}, dropped {rate('dropped'):.3f}, movement "
        f"{rate('movement'):.4f} m")
    return res


def _label_arrays(labels) -> dict:
    """Per-grasp labels (:class:`envs_mjx.hooks.hook_manip.GraspLabels` or ``labels.npz``'s
    arrays) as numpy arrays, ``overflow`` (False where a file from before it lacks it) too."""
    import numpy as np
    lab = dict(labels._asdict() if hasattr(labels, "_asdict") else labels)
    lab = {k: np.asarray(v) for k, v in lab.items()}
    lab["overflow"] = np.broadcast_to(np.asarray(lab.get("overflow", False), bool),
                                      lab["separated"].shape).copy()
    return lab


def _saved_policy(out: Path, manip, pcfg: dict):
    """``(agent, states)``: the policy stage's agent and its seeds' saved states."""
    import jax

    from mjxa2.core import checkpoint, runfiles
    agent = _agent(manip, pcfg)
    template = jax.eval_shape(lambda: jax.vmap(agent.init)(
        jax.random.split(jax.random.PRNGKey(0), pcfg["seeds"])))
    try:
        return agent, checkpoint.load_checkpoint(out, template, POLICY)
    except runfiles.RunFileError as e:
        fail(str(e))


def stage_evaluate(out: Path, config: dict, log) -> dict:
    """The trained policy's seeds (or SLM) evaluated again on the recorded grasps (Fig. 6.6):
    for a policy trained before the policy stage recorded it."""
    old = _json(out / "config.json")
    pcfg = old.get("policy", config["policy"])
    _, manip, arrays, _ = _task(out, pcfg["actions"], config, "evaluate",
                                label_batch=config["gap"]["label_batch"])
    agent = states = None
    if manip.num_actions:
        agent, states = _saved_policy(out, manip, pcfg)
    rec = _evaluate(config, manip, arrays, agent, states, log, out)
    metrics = _json(out / METRICS)
    _update_json(out / METRICS, "policy", {**metrics.get("policy", {}), "recorded": rec})
    return rec


def _load_policy(out: Path, manip, pcfg: dict):
    """``obs → action`` of the first seed's greedy policy (SLM: a constant)."""
    import jax
    import jax.numpy as jnp

    from mjxa2.gam import policy as gam
    if manip.num_actions == 0:
        return lambda obs: jnp.zeros((), jnp.int32)
    agent, state = _saved_policy(out, manip, pcfg)
    first = jax.tree.map(lambda x: jnp.asarray(x)[0], state)
    return gam.greedy_policy(agent, first)


def stage_gap(out: Path, config: dict, log) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from flax import serialization

    from mjxa2.gam import data as gam_data, gap
    from mjxa2.core import runfiles
    old = _json(out / "config.json")
    pcfg = old.get("policy", config["policy"])
    gcfg = config["gap"]
    scene, manip, arrays, _ = _task(out, pcfg["actions"], config, "gap",
                                    label_batch=gcfg["label_batch"])
    if len(arrays["hook"]) == 0:
        fail(f"{out / GRASPS} holds no grasp to label")
    t0 = time.time()
    metrics = _json(out / METRICS)
    saved = (metrics.get("policy", {}).get("recorded", {}).get("labels") == LABELS
             and (out / LABELS).exists())
    if saved:                               # the policy stage's evaluation, first seed
        with np.load(out / LABELS) as z:
            lab = _label_arrays({k: z[k] for k in z.files})
        saved = len(lab["separated"]) == len(arrays["hook"])
    if not saved:                           # a policy evaluated before it saved its labels
        policy = _load_policy(out, manip, pcfg)
        grasps = gam_data.restart_grasps(arrays)
        task = gam_data.FromRestart(manip)
        lab = _jit(config, lambda g: task.label_grasps(policy, g, min(gcfg["label_batch"],
                                                                  len(arrays["hook"]))))(grasps)
        lab = _label_arrays(lab)
        runfiles.atomic_write(out / LABELS, lambda f: np.savez_compressed(f, **lab))
    t_label = time.time() - t0
    sound = ~lab["overflow"]            # a grasp whose episode overflowed: no label, left out
    overflows = int(np.sum(~sound))
    _warn_overflows(log, overflows, len(sound), "labelling episodes (the GAP labels)")
    if not sound.any():
        fail(f"every labelling episode's physics overflowed ({out / LABELS}): no GAP label")
    log(f"{'labels of the policy stage' if saved else 'labelled'}: {len(lab['separated'])} "
        f"grasps in {t_label:.1f} s: separated "
        f"{lab['separated'][sound].mean():.3f}, dropped {lab['dropped'][sound].mean():.3f}, "
        f"movement {lab['movement'][sound].mean():.4f} m")
    train, test = _split(arrays["scene"], gcfg["test_split"], config["seed"])
    train, test = train & sound, test & sound
    x = np.asarray(gap.grasp_input(arrays["tip"], arrays["rot"], arrays["feature"]))
    labels = gap.Labels(*(jnp.asarray(lab[k][train], jnp.float32)
                          for k in ("separated", "dropped", "movement")))
    net = gap.GAPConfig(hidden=tuple(gcfg["hidden"]), batch_size=gcfg["batch"],
                        steps=gcfg["steps"])
    params, losses = gap.train(jax.random.PRNGKey(config["seed"] + 2), jnp.asarray(x[train]),
                               labels, net)
    runfiles.atomic_write(out / GAP, lambda f: f.write(
        serialization.msgpack_serialize(jax.device_get(params))))
    pred = jax.device_get(gap.predict(params, x[test], net))
    result = {"grasps": int(len(x)), "train": int(train.sum()), "test": int(test.sum()),
              "physics_overflows": overflows,
              "label_rate": {k: float(lab[k][sound].mean())
                             for k in ("separated", "dropped", "movement")},
              "auc_separated": gap.auc(pred.separated, lab["separated"][test]),
              "auc_dropped": gap.auc(pred.dropped, lab["dropped"][test]),
              "movement_mae": float(np.mean(np.abs(pred.movement - lab["movement"][test]))),
              "movement_mae_constant": float(np.mean(np.abs(
                  lab["movement"][test] - lab["movement"][train].mean()))),
              "loss_first": float(np.asarray(losses)[0]),
              "loss_last": float(np.asarray(losses)[-1]),
              "wall_label_s": round(t_label, 2), "wall_s": round(time.time() - t0, 2)}
    _update_json(out / METRICS, "gap", result)
    return result


def stage_filter(out: Path, config: dict, log) -> dict:
    """Algorithm 3 on the held-out grasps (:func:`mjxa2.gam.magf.make_algorithm3`, one program): GAP
    → MAGF I / II / III → the first seed's greedy policy run from every held-out grasp → Fig.
    6.7's rates on the kept ones; ``labels_agree``: the share of those episodes whose
    separation and drop match the GAP labels (the same policy and grasps)."""
    import jax
    import numpy as np
    from flax import serialization

    from mjxa2.gam import data as gam_data, gap, magf
    old = _json(out / "config.json")
    gcfg = old.get("gap", config["gap"])
    pcfg = old.get("policy", config["policy"])
    fcfg = config["filter"]
    _, manip, arrays, _ = _task(out, pcfg["actions"], config, "filter",
                                label_batch=gcfg["label_batch"])
    with np.load(out / LABELS) as z:
        lab = _label_arrays({k: z[k] for k in z.files})
    params = serialization.msgpack_restore((out / GAP).read_bytes())
    _, test = _split(arrays["scene"], gcfg["test_split"], config["seed"])
    index = np.flatnonzero(test)
    x = np.asarray(gap.grasp_input(arrays["tip"], arrays["rot"], arrays["feature"]))[index]
    net = gap.GAPConfig(hidden=tuple(gcfg["hidden"]))
    run = magf.make_algorithm3(gam_data.FromRestart(manip), _load_policy(out, manip, pcfg), net,
                               min(gcfg["label_batch"], len(index)))
    t = time.time()
    metrics, outcome = jax.device_get(_jit(config, run)(
        params, gam_data.restart_grasps(arrays, index), x, fcfg["y1_min"], fcfg["y3_max"]))
    overflow = _label_arrays(outcome)["overflow"]
    both = ~overflow & ~lab["overflow"][index]        # episodes and labels of sound physics
    result = {"grasps": len(index), "y1_min": fcfg["y1_min"], "y3_max": fcfg["y3_max"],
              "physics_overflows": int(np.sum(overflow)),
              "labels_agree": float(np.mean(
                  (np.asarray(outcome.separated) == lab["separated"][index])[both]
                  & (np.asarray(outcome.dropped) == lab["dropped"][index])[both]))
              if both.any() else None,
              "wall_s": round(time.time() - t, 2)}
    _warn_overflows(log, result["physics_overflows"], len(index),
                    "filter episodes (the held-out grasps)")
    for f in magf.FILTERS:
        m = {k: float(v) for k, v in metrics[f].items()}
        m = {k: (None if np.isnan(v) else v) for k, v in m.items()}
        result[f] = {**m, "kept": int(m["kept"]), "physics_overflows": int(m["physics_overflows"])}
        if f != "all":
            sep = result[f]["separated"]
            log(f"filter {f}: kept {result[f]['kept']}/{len(index)}, separated "
                f"{'—' if sep is None else f'{sep:.3f}'} vs {result['all']['separated']:.3f} (all)")
    if result["labels_agree"] is not None:
        log(f"the episodes agree with the GAP labels on {result['labels_agree']:.3f} of the "
            "grasps")
    _update_json(out / METRICS, "filter", result)
    return result


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    config = validate(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if config["data"] is not None and not (out / GRASPS).exists():
        (out / GRASPS).symlink_to((Path(config["data"]) / GRASPS).resolve())
    cli.use_compilation_cache()
    import jax
    log = _logger(args.quiet)
    run = {"data": stage_data, "policy": stage_policy, "gap": stage_gap, "filter": stage_filter,
           "evaluate": stage_evaluate}
    print(f"mjxa2 gam: {config['hooks']}, stages {', '.join(config['stages'])}, physics "
          f"{config['physics']['impl']} → {out}")
    for stage in config["stages"]:
        t = time.time()
        _save_config(out, config, stage)
        result = run[stage](out, config, log)
        if result is None:                  # stopped at an epoch's end, its state saved
            print(f"stage {stage} stopped; the same command resumes it", flush=True)
            return 0
        if stage == "data":
            _update_json(out / METRICS, "data", result)
        print(f"stage {stage} done in {time.time() - t:.1f} s: "
              + json.dumps(_short(result)), flush=True)
    return 0


def _logger(quiet: bool):
    """The stages' printer: everything, or (``quiet``) only the WARNING lines."""
    def log(*a):
        if not quiet or (a and str(a[0]).startswith("WARNING")):
            print(*a, flush=True)
    return log


def _short(result: dict) -> dict:
    from mjxa2.core import runfiles
    return {k: v for k, v in runfiles.to_jsonable(result).items() if not isinstance(v, list)
            or len(v) <= 4}

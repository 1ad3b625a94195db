"""``python train.py gam --hooks 2C|3C|4C|3C+|3S --stage data|policy|gap|filter|all --out DIR``:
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
a smoke run. Bad input exits with code 2 and one line, before any compilation.

CPU smoke run (2C, 8 scenes; about 3 minutes cold on 2 cores, most of it compiling)::

    python train.py gam --hooks 2C --out runs/gam-smoke --scenes 8 --chunk 8 --stab-chunk 32 \
        --settle-steps 300 --resolution 32 --n-points 512 --n-seeds 64 --encoder-steps 20 \
        --encoder-hidden 32 --steps 960 --envs 8 --iterations 20 --buffer 2000 --warmup 100 \
        --epsilon-steps 500 --target-period 50 --dqn-hidden 64,64 --gap-steps 200 \
        --gap-batch 64 --gap-hidden 64,64 --label-batch 64 --test-split 0.5 --fast-compile
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mjxa2.cli import common as cli, runner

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


def fail(message: str):
    cli.fail("train.py gam", message)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip())


def build_parser():
    p = cli.Parser(prog="train.py gam", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hooks", default="3C", help=" | ".join(HOOKS))
    p.add_argument("--stage", default="all", help=" | ".join(STAGES + ("all",) + EXTRA_STAGES))
    p.add_argument("--out", default=None, help="run directory (required)")
    p.add_argument("--actions", default="cm", help="manipulation action set: cm | hm | slm")
    p.add_argument("--data", default=None,
                   help="a run directory whose recorded grasps to use (linked into --out; "
                        "replaces the data stage: one data set, several action sets)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the data and GAP")
    # data
    p.add_argument("--grasps", type=int, default=250000,
                   help="recorded grasps wanted (0: all of --scenes); stops early")
    p.add_argument("--scenes", type=int, default=40000,
                   help="most dropped scenes (10 TAGs each)")
    p.add_argument("--chunk", type=int, default=64, help="scenes per compiled program")
    p.add_argument("--stab-chunk", type=int, default=256, help="grasps per stability program")
    p.add_argument("--settle-steps", type=int, default=500, help="physics steps after the drop")
    p.add_argument("--close-steps", type=int, default=50, help="physics steps closing the fingers")
    p.add_argument("--move-steps", type=int, default=40, help="physics steps of each action")
    p.add_argument("--action-settle-steps", type=int, default=20,
                   help="physics steps holding after each action")
    p.add_argument("--resolution", type=int, default=64, help="rays per side of each camera view")
    p.add_argument("--n-points", type=int, default=2048, help="cloud points for the grasp test")
    p.add_argument("--n-seeds", type=int, default=128, help="grasp seeds per cloud")
    p.add_argument("--n-angles", type=int, default=8, help="approach angles per seed")
    p.add_argument("--encoder-steps", type=int, default=200, help="encoder training steps")
    p.add_argument("--encoder-hidden", default="64,128", help="encoder shared-MLP layers")
    # policy
    p.add_argument("--seeds", type=int, default=1, help="DQN seeds, one vmapped program")
    p.add_argument("--steps", type=float, default=2e6, help="DQN env-step budget per seed")
    p.add_argument("--envs", type=int, default=16, help="parallel episodes per iteration")
    p.add_argument("--iterations", type=int, default=100, help="iterations per logged epoch")
    p.add_argument("--buffer", type=float, default=1e6, help="DQN replay capacity")
    p.add_argument("--warmup", type=int, default=2000, help="DQN random warm-up env steps")
    p.add_argument("--epsilon-steps", type=int, default=50000, help="env steps of the ε decay")
    p.add_argument("--target-period", type=int, default=1000, help="updates per target copy")
    p.add_argument("--dqn-hidden", default="256,256,256", help="Q-network layers")
    # gap / filter
    p.add_argument("--label-batch", type=int, default=4096, help="grasps labelled at a time")
    p.add_argument("--gap-steps", type=int, default=10000, help="GAP training steps")
    p.add_argument("--gap-batch", type=int, default=1024, help="GAP batch size")
    p.add_argument("--gap-hidden", default="512,512,256", help="GAP MLP layers")
    p.add_argument("--test-split", type=float, default=0.2, help="share of scenes held out")
    p.add_argument("--y1-min", type=float, default=0.5, help="MAGF intent: separation ≥ y1-min")
    p.add_argument("--y3-max", type=float, default=0.01, help="MAGF intent: movement ≤ y3-max, m")
    p.add_argument("--fast-compile", action="store_true",
                   help="XLA optimisation level 0 for recording and labelling (smoke runs)")
    p.add_argument("--quiet", action="store_true", help="less output")
    return p


def validate(args) -> dict:
    if args.hooks not in HOOKS:
        fail(f"unknown --hooks {args.hooks!r}; valid: {', '.join(HOOKS)}")
    if args.stage not in STAGES + ("all",) + EXTRA_STAGES:
        fail(f"unknown --stage {args.stage!r}; valid: "
             f"{', '.join(STAGES + ('all',) + EXTRA_STAGES)}")
    if args.actions not in ACTIONS:
        fail(f"unknown --actions {args.actions!r}; valid: {', '.join(ACTIONS)}")
    if args.out is None:
        fail("--out DIR is required")
    if not 0.0 <= args.y1_min <= 1.0:
        fail(f"--y1-min must lie in [0, 1], got {args.y1_min}")
    if not args.y3_max >= 0.0:
        fail(f"--y3-max must be >= 0 (m), got {args.y3_max}")
    if not 0.0 <= args.test_split < 1.0:
        fail(f"--test-split must lie in [0, 1), got {args.test_split}")
    for name, value, low in (("--scenes", args.scenes, 1), ("--grasps", args.grasps, 0), ("--chunk", args.chunk, 1),
                             ("--stab-chunk", args.stab_chunk, 1),
                             ("--settle-steps", args.settle_steps, 1),
                             ("--close-steps", args.close_steps, 1),
                             ("--move-steps", args.move_steps, 1),
                             ("--action-settle-steps", args.action_settle_steps, 1),
                             ("--resolution", args.resolution, 2),
                             ("--n-points", args.n_points, 16), ("--n-seeds", args.n_seeds, 1),
                             ("--n-angles", args.n_angles, 1),
                             ("--encoder-steps", args.encoder_steps, 1),
                             ("--seeds", args.seeds, 1), ("--steps", args.steps, 1),
                             ("--envs", args.envs, 1), ("--iterations", args.iterations, 1),
                             ("--buffer", args.buffer, 1), ("--warmup", args.warmup, 0),
                             ("--epsilon-steps", args.epsilon_steps, 1),
                             ("--target-period", args.target_period, 1),
                             ("--label-batch", args.label_batch, 1),
                             ("--gap-steps", args.gap_steps, 1), ("--gap-batch", args.gap_batch, 1),
                             ("--seed", args.seed, 0)):
        if value < low:
            fail(f"{name} must be >= {low}, got {value:g}")
    hidden = {}
    for name, text in (("--encoder-hidden", args.encoder_hidden),
                       ("--dqn-hidden", args.dqn_hidden), ("--gap-hidden", args.gap_hidden)):
        try:
            h = _ints(text)
        except ValueError:
            h = ()
        if not h or min(h) < 1:
            fail(f"{name} must be positive layer sizes like 64,64, got {text!r}")
        hidden[name] = h
    out = Path(args.out)
    runner.check_out("train.py gam", out)
    stages = STAGES if args.stage == "all" else (args.stage,)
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
    if stages[0] != "data":
        old = _json(out / "config.json")
        _json(out / METRICS)
        _rows(out)
        if old.get("hooks", args.hooks) != args.hooks:
            fail(f"{out} holds a {old['hooks']} run, not {args.hooks}")
    return {"hooks": args.hooks, "stages": list(stages), "actions": args.actions,
            "seed": args.seed, "data": None if args.data is None else str(Path(args.data)),
            "record": {"chunk": args.chunk, "stab_chunk": args.stab_chunk,
                       "settle_steps": args.settle_steps, "close_steps": args.close_steps,
                       "move_steps": args.move_steps,
                       "action_settle_steps": args.action_settle_steps,
                       "resolution": args.resolution, "n_points": args.n_points,
                       "n_seeds": args.n_seeds, "n_angles": args.n_angles,
                       "encoder_steps": args.encoder_steps,
                       "encoder_hidden": list(hidden["--encoder-hidden"]),
                       "fast_compile": bool(args.fast_compile)},
            "scenes": args.scenes, "grasps": args.grasps,
            "policy": {"actions": args.actions, "seeds": args.seeds, "steps": int(args.steps),
                       "envs": args.envs, "iterations": args.iterations,
                       "buffer": int(args.buffer), "warmup": args.warmup,
                       "epsilon_steps": args.epsilon_steps, "target_period": args.target_period,
                       "hidden": list(hidden["--dqn-hidden"])},
            "gap": {"steps": args.gap_steps, "batch": args.gap_batch,
                    "hidden": list(hidden["--gap-hidden"]), "test_split": args.test_split,
                    "label_batch": args.label_batch},
            "filter": {"y1_min": args.y1_min, "y3_max": args.y3_max}}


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
    if config.get("data"):
        old["data"] = config["data"]
    if stage == "data":
        old[stage] = config["record"] | {"scenes": config["scenes"], "grasps": config["grasps"],
                                         "seed": config["seed"]}
    elif stage in STAGES:                       # evaluate uses the saved policy settings
        old[stage] = config[stage]
    from mjxa2.core import runfiles
    runfiles.write_text(path, json.dumps(runfiles.to_jsonable(old), indent=2) + "\n")


def _task(out: Path, actions: str):
    """The scene and manipulation task of the recorded data set, with action set ``actions``."""
    import dataclasses

    from envs_mjx.hooks import hook_manip, hook_scene as hooks
    from mjxa2.gam import data as gam_data

    arrays, dcfg, _ = gam_data.load(out / GRASPS)
    rc = gam_data.RecordConfig(**{k: tuple(v) if isinstance(v, list) else v
                                  for k, v in dcfg["record"].items()})
    hook_cfg, _, _, _, manip_cfg = gam_data.task_configs(dcfg["task"], rc)
    scene = hooks.HookScene(hook_cfg)
    manip = hook_manip.HookManip(scene, dataclasses.replace(manip_cfg,
                                                            action_set=actions.upper()))
    return scene, manip, arrays, dcfg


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
                                     max_grasps=config["grasps"])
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
    scene, manip, arrays, _ = _task(out, pcfg["actions"])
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
        m = {k: np.asarray(v).mean(axis=-1) for k, v in jax.device_get(m).items()}
        return ts, {"env_steps": np.asarray(ts.env_steps), **m}

    def report(e, m):
        return [f"policy epoch {e + 1}/{n_epochs}: env steps {int(np.mean(m['env_steps']))}, "
                f"separated {np.mean(m['separated']):.3f}, dropped {np.mean(m['dropped']):.3f}, "
                f"return {np.mean(m['return']):.2f}"]

    ts, stopped = runner.run_epochs(
        out, ts, done, n_epochs, one_epoch, report, progress=False, say=log, wall0=wall0,
        meta={"options": runfiles.to_jsonable(options)}, metrics=POLICY_METRICS, checkpoint=PARTIAL,
        again="the same command (the policy stage resumes)")
    if stopped:
        return None
    last = metrics.load_metrics(out, POLICY_METRICS)[-1]       # the final epoch's metrics
    m = {k: np.asarray(v) for k, v in last.items() if k not in ("epoch", "env_steps", "wall_s")}
    result = {"actions": pcfg["actions"], "trained": True, "epochs": n_epochs,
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
    the other hooks (m). With ``out``, the first seed's per-grasp outcomes are saved there as
    the GAP labels (``labels.npz``), so the gap stage need not simulate them again."""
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
    res = {k: [float(np.mean(np.asarray(getattr(lab, k)))) for lab in labels]
           for k in ("separated", "dropped", "movement")}
    res["grasps"] = int(len(arrays["hook"]))
    if out is not None:                     # the first seed's outcomes are GAP's labels
        first = {k: np.asarray(v) for k, v in labels[0]._asdict().items()}
        runfiles.atomic_write(out / LABELS, lambda f: np.savez_compressed(f, **first))
        res["labels"] = LABELS
    res["wall_s"] = round(time.time() - t, 2)
    log(f"greedy {manip.cfg.action_set} on {res['grasps']} recorded grasps: separated "
        f"{np.mean(res['separated']):.3f}, dropped {np.mean(res['dropped']):.3f}, movement "
        f"{np.mean(res['movement']):.4f} m")
    return res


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
    _, manip, arrays, _ = _task(out, pcfg["actions"])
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
    scene, manip, arrays, _ = _task(out, pcfg["actions"])
    if len(arrays["hook"]) == 0:
        fail(f"{out / GRASPS} holds no grasp to label")
    t0 = time.time()
    metrics = _json(out / METRICS)
    saved = (metrics.get("policy", {}).get("recorded", {}).get("labels") == LABELS
             and (out / LABELS).exists())
    if saved:                               # the policy stage's evaluation, first seed
        with np.load(out / LABELS) as z:
            lab = {k: z[k] for k in z.files}
        saved = len(lab["separated"]) == len(arrays["hook"])
    if not saved:                           # a policy evaluated before it saved its labels
        policy = _load_policy(out, manip, pcfg)
        grasps = gam_data.restart_grasps(arrays)
        task = gam_data.FromRestart(manip)
        lab = _jit(config, lambda g: task.label_grasps(policy, g, min(gcfg["label_batch"],
                                                                  len(arrays["hook"]))))(grasps)
        lab = {k: np.asarray(v) for k, v in lab._asdict().items()}
        runfiles.atomic_write(out / LABELS, lambda f: np.savez_compressed(f, **lab))
    t_label = time.time() - t0
    log(f"{'labels of the policy stage' if saved else 'labelled'}: {len(lab['separated'])} "
        f"grasps in {t_label:.1f} s: separated "
        f"{lab['separated'].mean():.3f}, dropped {lab['dropped'].mean():.3f}, movement "
        f"{lab['movement'].mean():.4f} m")
    train, test = _split(arrays["scene"], gcfg["test_split"], config["seed"])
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
              "label_rate": {k: float(v.mean()) for k, v in lab.items()},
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
    _, manip, arrays, _ = _task(out, pcfg["actions"])
    with np.load(out / LABELS) as z:
        lab = {k: z[k] for k in z.files}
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
    result = {"grasps": len(index), "y1_min": fcfg["y1_min"], "y3_max": fcfg["y3_max"],
              "labels_agree": float(np.mean(
                  (np.asarray(outcome.separated) == lab["separated"][index])
                  & (np.asarray(outcome.dropped) == lab["dropped"][index]))),
              "wall_s": round(time.time() - t, 2)}
    for f in magf.FILTERS:
        m = {k: float(v) for k, v in metrics[f].items()}
        m = {k: (None if np.isnan(v) else v) for k, v in m.items()}
        result[f] = {**m, "kept": int(m["kept"])}
        if f != "all":
            sep = result[f]["separated"]
            log(f"filter {f}: kept {result[f]['kept']}/{len(index)}, separated "
                f"{'—' if sep is None else f'{sep:.3f}'} vs {result['all']['separated']:.3f} (all)")
    log(f"the episodes agree with the GAP labels on {result['labels_agree']:.3f} of the grasps")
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
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    run = {"data": stage_data, "policy": stage_policy, "gap": stage_gap, "filter": stage_filter,
           "evaluate": stage_evaluate}
    print(f"mjxa2 gam: {config['hooks']}, stages {', '.join(config['stages'])} → {out}")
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


def _short(result: dict) -> dict:
    from mjxa2.core import runfiles
    return {k: v for k, v in runfiles.to_jsonable(result).items() if not isinstance(v, list)
            or len(v) <= 4}

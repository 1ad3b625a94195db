"""Does it matter which actor a DDPG run is tested with? The authors' A2 code acts in its test
episodes with the *target* actor (``actor_target``, Polyak τ = 0.05; ``_select_action(test=True)``
in ``agents/ddpg_her_ta2.py``), ours with the online actor. For every member of an A2 DDPG run's
checkpoint, the epoch's greedy tests (``loop.make_evaluate``: final goal, demonstration chain,
each subgoal alone) with each actor, on the same episodes (one key).

    python experiments/probes/test_actor_probe.py RUN [RUN ...] [--test-episodes 30] [--seed 0] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjxa2.cli import common as cli  # noqa: E402
from mjxa2.core import checkpoint, runfiles  # noqa: E402
from mjxa2.a2 import loop  # noqa: E402

KEYS = ("success", "subgoal_success", "direct_subgoal_success", "direct_mean_success",
        "authors_subgoal_success", "authors_mean_success")


def probe(run: Path, episodes: int, seed: int) -> list[dict]:
    cfg = runfiles.load_config(run)
    env = cli.make_env(cfg)
    agent, state = cli.load_a2_checkpoint(run, cfg, env)
    run_cfg = dataclasses.replace(cli.run_config(cfg), test_episodes=episodes)
    evaluate = jax.jit(loop.make_evaluate(env, agent, run_cfg))
    key = jax.random.PRNGKey(seed)
    epoch = int(np.asarray(state.epoch)[0])
    recs = []
    for m, member in enumerate(cfg["members"]):
        online = jax.tree.map(lambda x: x[m], state.agent)
        target = online.replace(actor=online.target_actor)
        rec = {"run": str(run), "member": member, "epoch": epoch, "test_episodes": episodes}
        for name, s in (("online", online), ("target", target)):
            out = jax.device_get(evaluate(s, key))
            rec[name] = {k: np.round(np.asarray(out[k], float), 3).tolist() for k in KEYS}
        recs.append(rec)
        print(json.dumps(rec), flush=True)
    return recs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--test-episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="JSON file (default: print only)")
    a = p.parse_args(argv)
    if a.test_episodes < 1:
        p.error("--test-episodes must be >= 1")
    for r in a.runs:
        run = Path(r)
        if not checkpoint.has_checkpoint(run):
            p.error(f"{run} has no checkpoint ({checkpoint.CHECKPOINT})")
        cfg = runfiles.load_config(run)
        if cfg.get("experiment") != "a2" or cfg.get("agent") != "ddpg":
            p.error(f"{run} is not an A2 DDPG run (train.py a2 --agent ddpg); this probe swaps "
                    f"in DDPG's target actor")
    cli.use_compilation_cache()
    recs = [rec for r in a.runs for rec in probe(Path(r), a.test_episodes, a.seed)]
    if a.out:
        Path(a.out).write_text(json.dumps(recs, indent=1) + "\n")
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

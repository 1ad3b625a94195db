#!/usr/bin/env python
"""Short A/B: one epoch of test_loop's short schedule (15 cycles x 16 episodes, 160 updates),
GridDoorKey-15 DQN, eta 0.75 (ad), seeds 0,1; each row reverts one item to the old rule. One JSON line per row,
printed and appended to OUT_DIR/results.jsonl:

    python experiments/ab_a2_short.py OUT_DIR [ROW ...]
"""
import dataclasses, json, sys, time
import jax, numpy as np
import envs_mjx
from mjxa2.a2 import loop, sweep
from mjxa2.agents import dqn

env = envs_mjx.make("grid_door_key_15")
base = loop.RunConfig(cycles=15, episodes=16, updates_per_cycle=160, buffer_capacity=100_000,
                      test_episodes=30)
rows = {"new (all authors')": ({}, {}),
        "old: all": ({"sampling": "rows", "terminal": "env", "buffer_count": "slots", "her_future_from": 1},
                     {"normalize": True, "init": "lecun"}),
        "revert normalize": ({}, {"normalize": True}),
        "revert init": ({}, {"init": "lecun"}),
        "revert sampling": ({"sampling": "rows"}, {}),
        "revert future_from": ({"her_future_from": 1}, {}),
        "revert terminal": ({"terminal": "env"}, {})}
from pathlib import Path  # noqa: E402

if len(sys.argv) < 2:
    sys.exit(__doc__)
out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
only = sys.argv[2:] or list(rows)
ms = sweep.members([0, 1], {}, {"eta": 0.75, "tau_s": 0.3, "lr": 1e-3, "variant": "ad"})
keys, hp = sweep.member_inputs(ms)
for name in only:
    rc, ac = rows[name]
    agent = dqn.make_dqn(env.obs_size, env.goal_size, env.num_actions, dqn.DQNConfig(**ac))
    init, epoch = loop.vmapped(env, agent, dataclasses.replace(base, **rc))
    t0 = time.time()
    _, m = epoch(init(keys, hp))
    sub = np.asarray(m["subgoal_success"])
    line = json.dumps({"row": name, "key": sub[:, 0].round(3).tolist(), "door": sub[:, 1].round(3).tolist(),
                       "success": np.asarray(m["success"]).round(3).tolist(), "s": round(time.time() - t0)})
    print(line, flush=True)
    with open(out / "results.jsonl", "a") as f:
        f.write(line + "\n")

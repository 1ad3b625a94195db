"""RunConfig's replay fields: the A2 authors' buffer is the default, bad choices name the
valid ones (also on the command line, exit 2 before compiling), and the loop applies the
stored-transition capacity (fails with ``buffer_count="slots"``, the rule it replaces)."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import jax
import pytest

import envs_mjx
from mjxa2 import agents
from mjxa2.a2 import loop

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_are_the_authors_buffer():
    cfg = loop.RunConfig()
    assert (cfg.buffer_count, cfg.sampling, cfg.terminal, cfg.her_future_from) == \
        ("stored", "authors", "authors", 2)


@pytest.mark.parametrize("field", ["buffer_count", "sampling", "terminal"])
def test_bad_choice_names_the_valid_ones(field):
    with pytest.raises(ValueError, match="valid"):
        loop.check_config(dataclasses.replace(loop.RunConfig(), **{field: "bogus"}))
    with pytest.raises(ValueError, match=">= 1"):
        loop.check_config(loop.RunConfig(her_future_from=0))


@pytest.mark.slow
@pytest.mark.parametrize("flag", ["--sampling"])   # the other two share its check
def test_cli_rejects_a_bad_choice_with_exit_2(flag):
    r = subprocess.run([sys.executable, "train.py", flag, "bogus"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "valid" in lines[0] and flag in lines[0]


@pytest.mark.parametrize("count,kept", [("stored", 1), ("slots", 5)])
def test_loop_keeps_only_the_episodes_the_authors_count_holds(count, kept):
    """200 transitions: 5 slots of T = 40, but one full-length episode alone is stored as
    40 + 4·36 = 184 transitions by the authors' buffer, so only the newest one is kept."""
    env = envs_mjx.make("grid_door_key_15")
    agent = agents.make("dqn", env)
    cfg = loop.RunConfig(cycles=2, episodes=4, updates_per_cycle=2, batch_size=8,
                         buffer_capacity=200, buffer_count=count, test_episodes=1)
    init, train_epoch = loop.make_train(env, agent, cfg)
    hp = loop.HParams(eta=jax.numpy.float32(0.0), tau_s=jax.numpy.float32(0.3),
                      lr=jax.numpy.float32(1e-3), adaptive=jax.numpy.float32(0.0))
    ts, _ = jax.jit(train_epoch)(init(jax.random.PRNGKey(0), hp))
    assert ts.buffer.num_slots == 5
    assert int(ts.buffer.n_filled) == kept
    assert int((ts.buffer.n_rows > 0).sum()) == kept

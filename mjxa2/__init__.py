"""JAX/MJX re-implementation of the thesis's three systems, one subpackage each.

* :mod:`mjxa2.core` — what every system uses: replay buffer and HER, networks, normaliser,
  exploration schedules, run files (config, metrics, checkpoints, figures), memory, rendering;
* :mod:`mjxa2.agents` — the goal-conditioned agents (DQN, DDPG, SAC; GIOL for UOF, the GAM DQN);
* :mod:`mjxa2.a2` — A2 (ch. 4): abstract demonstrations, adaptive exploration, the training loop;
* :mod:`mjxa2.uof` — UOF and the HAC baseline (ch. 5);
* :mod:`mjxa2.gam` — GAM (ch. 6): grasps, the manipulation policy, GAP and MAGF;
* :mod:`mjxa2.cli` — the command lines behind ``train.py`` and ``eval.py``.
"""

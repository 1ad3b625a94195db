"""A2 (thesis ch. 4): goal-conditioned DQN / DDPG / SAC with HER, abstract demonstrations and
adaptive exploration, trained by Algorithm 1.

* ``demos`` — which episodes are demonstrated, the subgoal schedule, trajectory rows (4.2.3);
* ``loop`` — the training loop (Algorithm 1) as pure, jittable, vmappable functions;
* ``sweep`` — seeds × hyper-parameter grids as one leading member axis, sharded over devices.

The agents are in :mod:`mjxa2.agents`, the tasks in :mod:`envs_mjx`.
"""

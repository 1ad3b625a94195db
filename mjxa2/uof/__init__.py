"""UOF (thesis ch. 5): the universal option framework (Algorithm 2) and the HAC baseline.

* ``framework`` — option segments, the high-level buffer, rollout, training and evaluation of
  both levels in one scan (5.3–5.5);
* ``hac`` — HAC's high-level transitions and loop (Levy et al., 2019; 5.4.3, Fig. 5.8);
* ``runs`` — a UOF / HAC run rebuilt from its saved config: its agents, loop config and
  checkpoint template (``train.py uof`` / ``hac`` and ``eval.py`` both build from it).

The high-level agent GIOL is :mod:`mjxa2.agents.giol`, beside the other agents; the stacking
tasks are :mod:`envs_mjx.gripper.stacking`.
"""

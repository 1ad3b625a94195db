"""GAM (thesis ch. 6): grasps and their manipulation consequences (Algorithm 3).

* ``camera`` — the simulated depth cameras' partial point cloud (6.3.1);
* ``grasp_sampler`` — task-agnostic antipodal grasps from the cloud, in place of GraspNet (6.3.1);
* ``pointnet`` — the grasp's 256-d scene feature, a self-supervised PointNet (6.3.1–6.3.2);
* ``data`` — the recorded grasp data set (6.4.1);
* ``policy`` — training the manipulation DQN on recorded grasps (6.3.3);
* ``gap`` — general action-consequence prediction and the MAGF filters (6.3.2);
* ``magf`` — Algorithm 3 as one jittable program;
* ``report`` — thesis Fig. 6.6 and 6.7 from run directories.

The hook scenes and the manipulation task are :mod:`envs_mjx.hooks`; the DQN is
:mod:`mjxa2.agents.gam_dqn`.
"""

"""The MJX gripper tasks of A2 (thesis 4.3) and UOF (thesis 5.3.2, 5.5.1).

* ``scene`` — the gripper scene shared by the tasks, its physics options;
* ``fixed_solver`` — MJX's constraint solver as a loop of known trip count;
* ``chest`` — ChestPush and ChestPickAndPlace; ``blocks`` — BlockStack;
* ``stacking`` — the UOF block-stacking suite.
"""

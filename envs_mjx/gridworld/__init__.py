"""Grid worlds in pure JAX, no physics.

* ``grid_door_key`` — GridDoorKey 15 / 25 / 35 (thesis 4.3.1).
"""

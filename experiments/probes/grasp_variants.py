"""Block and finger variants on the grasp probe of ``tests/test_blocks.py`` (``grasp_probe``:
the tip's drop over 50 zero-action steps; block 0 grasped 0 / 1.25 / 1.5 cm off its centre,
lifted, held: its rise, largest turn, the tip's drop while holding it), one JSON line per
setting (docs/ab_physics.md).

    python experiments/probes/grasp_variants.py ["SETTING|SETTING..."]
"""

import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import tests.conftest  # noqa: E402,F401  (CPU, the compile cache, -O0, as the test runs it)
import envs_mjx  # noqa: E402
from envs_mjx.gripper import scene  # noqa: E402
from tests.test_blocks import OFFSETS, OLD_SCENE, grasp_probe  # noqa: E402

A2 = scene.A2_SCENE
STIFF = dict(finger_kp=25000.0, finger_force=50.0, finger_armature=0.6, finger_damping=150.0)
V = {"new (A2_SCENE)": A2, "old (SceneConfig())": OLD_SCENE,
     "old + inertia x3": dataclasses.replace(OLD_SCENE, block_inertia_scaling=3.0),
     "old + target mocap": dataclasses.replace(OLD_SCENE, target="mocap"),
     "new, one capsule": dataclasses.replace(A2, finger_pad_dx=0.0),
     "new, 2 kg": dataclasses.replace(A2, block_mass=2.0),
     "new, 2 kg, stiff 50 N fingers": dataclasses.replace(A2, block_mass=2.0, **STIFF)}
names = sys.argv[1].split("|") if len(sys.argv) > 1 else list(V)
for name in names:
    r = grasp_probe(envs_mjx.make("block_stack", scene=V[name]))
    print(json.dumps({"setting": name, "offsets_m": OFFSETS,
                      "free_drop_mm": round(r["free_drop"] * 1e3, 3),
                      "rise_m": [round(float(x), 4) for x in r["rise"]],
                      "max_turn_deg": [round(float(x), 2) for x in r["turn"]],
                      "held_drop_mm_10_steps": [round(float(x) * 1e3, 3) for x in r["held_drop"]]}),
          flush=True)

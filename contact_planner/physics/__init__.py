"""Rigid-body physics of a robot model: a MuJoCo world generated from the robot YAML.

`spec` reads the YAML's optional `physics:` section (masses, link sizes, servo model, contact
settings; every default documented with its source), `mjcf` writes the MuJoCo model, `world` steps
it, `rollout` plays joint set-points through it and measures each cycle (displacement, tilt,
lifted-foot loading, slip, torque saturation, load shares). Only `world`, `rollout` and `video`
import mujoco.
"""

import os

# Off-screen rendering through Mesa's EGL (no X server); MuJoCo reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

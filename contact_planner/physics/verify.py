"""A plan checked in physics: its executed cycles played through the MuJoCo world.

`verify(robot, gaits)` runs the cycles (gait.cycle_sequence of a plan; a single gait: VERIFY_CYCLES of it,
from rest) at the request's timing through `rollout` and returns the MuJoCo mean cycle in the start frame,
its tilt and tipping, and the `expected` cycle: the physics' value, with how far the model's prediction
is from it (`prediction_error`: |predicted - MuJoCo| / |MuJoCo| of the planar displacement); `confirmed`
when that is within AGREE and the robot did not tip.
"""

from __future__ import annotations

import math

from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, predicted_sequence
from contact_planner.core.robot import RobotModel
from contact_planner.execution.trajectory import sequence_trajectory
from contact_planner.physics.rollout import rollout

VERIFY_CYCLES = 5
AGREE = 0.15  # a prediction within this share of the MuJoCo displacement is confirmed


def verify(robot: RobotModel, gaits: list[Gait], cycle_period_s: float, switch_duration_s: float,
           dt: float) -> dict:
    """MuJoCo's verdict on the executed cycles `gaits` (JSON-ready)."""
    seq = list(gaits) if len(gaits) > 1 else list(gaits) * VERIFY_CYCLES
    run = rollout(robot, sequence_trajectory(robot, seq, cycle_period_s, switch_duration_s, dt))
    predicted = predicted_sequence(seq).scaled(1 / len(seq))
    got = run.per_cycle
    err = math.hypot(predicted.dx_bl - got.dx_bl, predicted.dy_bl - got.dy_bl) / max(
        math.hypot(got.dx_bl, got.dy_bl), 1e-9)
    return {"engine": "mujoco", "cycles": len(seq), "per_cycle": got.to_dict(),
            "predicted_per_cycle": predicted.to_dict(), "prediction_error": err,
            "confirmed": bool(err <= AGREE and not run.tipped),
            "tipped": run.tipped, "max_tilt_deg": run.max_tilt_deg,
            "cycle_metrics": [c.to_dict() for c in run.cycles]}


def expected(verified: dict) -> dict[str, float]:
    """The expected cycle a verified plan reports: the physics' value."""
    return Displacement.from_dict(verified["per_cycle"]).to_dict()

"""Joint set-points as CSV: a header `time_s,<joint names of the robot YAML>`, one row per set-point.

Times in s from the first cycle's start (no approach from rest); positions in rad in the robot's
joint frame (before servo direction and zero offset), the frame `sequence_trajectory` and the driver's
trajectory topic use. Reading checks the header against the robot, increasing finite times, finite
positions inside the joint limits and a size cap; legs are in stance where their angle is within
`stance_tol_rad` of the stance angle.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from contact_planner.core.robot import RobotModel, joint_specs
from contact_planner.execution.trajectory import JointTrajectoryArray
from contact_planner.model.simulate import shape_and_stance
from contact_planner.planning.request import MAX_TRAJECTORY_POINTS, PlanningError

MAX_CSV_BYTES = 50_000_000
LIMIT_TOL_RAD = 1e-6


def write_csv(path: str | Path, traj: JointTrajectoryArray) -> Path:
    """Write traj's set-points to `path` (times from the first cycle's start)."""
    path = Path(path)
    t0 = float(traj.cycle_start_s[0]) if len(traj.cycle_start_s) else float(traj.times[0])
    keep = traj.times >= t0 - 1e-12
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time_s", *traj.joint_names])
    for t, row in zip(traj.times[keep] - t0, traj.positions[keep], strict=True):
        w.writerow([f"{t:.6f}", *(f"{v:.9f}" for v in row)])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(buf.getvalue())
    return path


def read_csv(path: str | Path, robot: RobotModel, stance_tol_rad: float = math.radians(0.5)) -> JointTrajectoryArray:
    """A trajectory CSV for `robot`; PlanningError names what is wrong (file, row, joint)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_CSV_BYTES:
            raise PlanningError(f"{path.name}: larger than {MAX_CSV_BYTES} bytes")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlanningError(f"{path.name}: cannot read: {exc.strerror or type(exc).__name__}") from None
    except UnicodeDecodeError:
        raise PlanningError(f"{path.name}: not UTF-8 text") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not rows[0] or rows[0][0].strip() != "time_s":
        raise PlanningError(f"{path.name}: the header must start with time_s")
    specs = joint_specs(robot)
    names = [c.strip() for c in rows[0][1:]]
    known = [s.name for s in specs]
    if sorted(names) != sorted(known):
        missing = sorted(set(known) - set(names))[:4]
        extra = [n[:40] for n in sorted(set(names) - set(known))[:4]]
        raise PlanningError(f"{path.name}: the columns must be the robot's joints (missing {missing}, unknown {extra})")
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if len(body) < 2:
        raise PlanningError(f"{path.name}: need at least 2 set-points")
    if len(body) > MAX_TRAJECTORY_POINTS:
        raise PlanningError(f"{path.name}: {len(body)} set-points, the cap is {MAX_TRAJECTORY_POINTS}")
    try:
        data = np.array([[float(c) for c in r] for r in body])
    except ValueError:
        raise PlanningError(f"{path.name}: every cell must be a number") from None
    if data.shape[1] != len(names) + 1 or not np.isfinite(data).all():
        raise PlanningError(f"{path.name}: every row needs {len(names) + 1} finite numbers")
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        raise PlanningError(f"{path.name}: times must increase (row {int(np.argmax(np.diff(t) <= 0)) + 3})")
    order = [names.index(n) for n in known]
    q = data[:, 1:][:, order]
    lo = np.radians([s.min_deg for s in specs]) - LIMIT_TOL_RAD
    hi = np.radians([s.max_deg for s in specs]) + LIMIT_TOL_RAD
    bad = (q < lo) | (q > hi)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise PlanningError(f"{path.name}: row {i + 2}: {known[j]} = {math.degrees(q[i, j]):.2f} deg is outside its "
                            f"limits [{specs[j].min_deg}, {specs[j].max_deg}] deg")

    _, down = shape_and_stance(robot, known, q, stance_tol_rad)
    return JointTrajectoryArray(joint_names=known, times=t, positions=q, legs_down=down,
                                leg_names=list(robot.leg_names), cycle_time_s=float(t[-1] - t[0]),
                                cycle_start_s=np.array([t[0], t[-1]]))

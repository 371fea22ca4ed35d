"""The robot's motion limits on a shape path: joint limit and servo speed, the one place they are applied.

A path r(tau) (rad) sets the body joints alpha = basis r (rad); at a cycle period T the phase runs at
2 pi / T rad/s, so the joints turn at basis dr/dtau 2 pi / T (rad/s). A path is admissible when every
|alpha| <= robot.joint_limit less a margin (deg) and every |rate| <= robot.servo_speed_limit (the YAML's
servo no-load speed times its margin), checked at `dense` phases. `linear_limits` writes the same rule
as linear constraints A x <= b on the coefficients of a path linear in x (free-path refinement).
"""

from __future__ import annotations

import math

import numpy as np

from contact_planner.core.robot import RobotModel


def joint_limit(robot: RobotModel, margin_deg: float = 0.0) -> float:
    """The largest |body joint| allowed (rad): the robot's joint limit less `margin_deg`."""
    return float(robot.joint_limit) - math.radians(margin_deg)


def speed_limit(robot: RobotModel) -> float:
    """The largest body-joint speed allowed (rad/s)."""
    return float(robot.servo_speed_limit)


def joint_angles(robot: RobotModel, path, tau: np.ndarray) -> np.ndarray:
    """Body joints (n, n_joints) rad of a path at phases tau (n,)."""
    return path.shapes(tau) @ robot.basis.T


def joint_rates(robot: RobotModel, path, tau: np.ndarray, period_s: float) -> np.ndarray:
    """Body-joint speeds (n, n_joints) rad/s of a path at phases tau, the phase at constant rate over period_s."""
    return path.velocity(tau) @ robot.basis.T * (2 * np.pi / period_s)


def joint_reach(robot: RobotModel, path) -> np.ndarray:
    """An upper bound (n_joints,) rad of |alpha_k| over a ShapePath (its reach per shape axis, path.max_abs)."""
    return path.max_abs() @ np.abs(robot.basis).T


def admissibility(robot: RobotModel, path, period_s: float = 4.0, limit_margin_deg: float = 2.0,
                  dense: int = 720) -> dict:
    """Joint-limit and servo-speed check of a path at a cycle period: values and the violation (>= 0).

    The speed limit is robot.servo_speed_limit (the YAML's servo no-load speed times its margin).
    """
    tau = np.linspace(0, 2 * np.pi, dense, endpoint=False)
    joints = joint_angles(robot, path, tau)
    rates = joint_rates(robot, path, tau, period_s)
    limit = joint_limit(robot, limit_margin_deg)
    speed = speed_limit(robot)
    max_joint = float(np.abs(joints).max())
    max_rate = float(np.abs(rates).max())
    return {"max_joint_rad": max_joint, "joint_limit_rad": limit, "max_rate_rad_s": max_rate,
            "speed_limit_rad_s": speed, "violation": max(0.0, max_joint - limit) + max(0.0, max_rate - speed) / 4,
            "ok": max_joint <= limit and max_rate <= speed, "active": _active(max_joint / limit, max_rate / speed)}


def _active(joint_use: float, speed_use: float) -> str:
    """Which limit a path is closest to (its use of each, as a fraction)."""
    return f"joint limit {joint_use:.3f}, servo speed {speed_use:.3f}"


def boundary_scale(robot: RobotModel, path, period_s: float = 4.0, limit_margin_deg: float = 2.0,
                   dense: int = 720) -> tuple[float, str]:
    """Largest s such that centre + s (path - centre) is admissible, and the limit that sets it.

    Joints are affine in s (basis @ (c + s d)) and rates linear, so s is in closed
    form; s = 0 when the centre itself is outside the joint limits.
    """
    tau = np.linspace(0, 2 * np.pi, dense, endpoint=False)
    c = np.asarray(path.centre, float) @ robot.basis.T  # (n_joints,)
    d = (path.shapes(tau) - np.asarray(path.centre, float)) @ robot.basis.T  # (dense, n_joints)
    limit = joint_limit(robot, limit_margin_deg)
    if np.any(np.abs(c) >= limit):
        return 0.0, "centre outside the joint limits"
    with np.errstate(divide="ignore"):
        s_joint = float(np.where(d > 0, (limit - c) / d, np.where(d < 0, (-limit - c) / d, np.inf)).min())
    rate = float(np.abs(joint_rates(robot, path, tau, period_s)).max())
    s_speed = speed_limit(robot) / rate if rate > 0 else np.inf
    return (s_joint, "joint limit") if s_joint <= s_speed else (s_speed, "servo speed")


def linear_limits(robot: RobotModel, unit_paths: list, period_s: float, limit_margin_deg: float,
                  dense: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): A x <= b exactly when the path sum_d x_d unit_paths[d] keeps every body joint within the
    joint limit less the margin and slower than the servo speed at `dense` phases (the path linear in x)."""
    d = len(unit_paths)
    tau = 2 * np.pi * np.arange(dense) / dense
    shapes = np.stack([p.shapes(tau) for p in unit_paths], -1)  # (dense, 2, d)
    rates = np.stack([p.velocity(tau) for p in unit_paths], -1) * (2 * np.pi / period_s)
    joints = np.einsum("jq,tqd->tjd", robot.basis, shapes).reshape(-1, d)
    speeds = np.einsum("jq,tqd->tjd", robot.basis, rates).reshape(-1, d)
    limit, speed = joint_limit(robot, limit_margin_deg), speed_limit(robot)
    a = np.vstack([joints, -joints, speeds, -speeds])
    b = np.concatenate([np.full(2 * len(joints), limit), np.full(2 * len(speeds), speed)])
    return a, b

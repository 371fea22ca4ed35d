"""Body kinematics of a robot model: segment headings, foot positions and their shape Jacobians.

Body frame as in robot.py: x forward, y left, origin at the mean of the segment
midpoints, heading the mean of the segment headings. Lengths in m, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contact_planner.core.robot import RobotModel


@dataclass(frozen=True)
class FootKinematics:
    """Feet in the body frame at a batch of shapes.

    pos: (..., F, 2) m; jac: (..., F, 2, 2) d pos / d r (m/rad);
    heading: (..., F) rad, heading of the foot's segment in the body frame.
    """

    pos: np.ndarray
    jac: np.ndarray
    heading: np.ndarray


def segment_headings(robot: RobotModel, r: np.ndarray) -> np.ndarray:
    """Segment headings (..., n_segments) in the body frame (mean heading 0)."""
    return np.asarray(r, float) @ _heading_map(robot).T


def _heading_map(robot: RobotModel) -> np.ndarray:
    """Linear map H (n_segments, 2) with headings = r @ H.T."""
    n = robot.n_segments
    lower = np.tril(np.ones((n, n - 1)), -1)  # h_j = -sum_{i<j} alpha_i (joint i between seg i, i+1)
    cum = -lower
    cum = cum - cum.mean(0, keepdims=True)
    return cum @ robot.basis


def midpoint_coefficients(robot: RobotModel) -> np.ndarray:
    """C (n_segments, n_segments): midpoint_j = sum_k C[j, k] e(h_k), centred."""
    n, half = robot.n_segments, robot.segment_length / 2
    c = np.zeros((n, n))
    for j in range(1, n):
        c[j] = c[j - 1]
        c[j, j - 1] -= half
        c[j, j] -= half
    return c - c.mean(0, keepdims=True)


def foot_kinematics(robot: RobotModel, r: np.ndarray) -> FootKinematics:
    """Foot positions, shape Jacobians and segment headings at shapes r (..., 2)."""
    r = np.asarray(r, float)
    hmap = _heading_map(robot)  # (S, 2)
    h = r @ hmap.T  # (..., S)
    e = np.stack([np.cos(h), np.sin(h)], -1)  # (..., S, 2)
    ep = np.stack([-np.sin(h), np.cos(h)], -1)  # d e / d h
    coef = midpoint_coefficients(robot)  # (S, S)
    seg = np.array([leg.segment for leg in robot.legs])
    side = np.array([leg.side for leg in robot.legs], float)
    mid = np.einsum("jk,...kd->...jd", coef, e)  # (..., S, 2)
    pos = mid[..., seg, :] + robot.leg_length * side[:, None] * ep[..., seg, :]
    # d mid_j / d h_k = C[j,k] e'(h_k); d (l s e'(h_seg)) / d h_seg = -l s e(h_seg)
    dmid_dh = np.einsum("jk,...kd->...jdk", coef, ep)  # (..., S, 2, S)
    dpos_dh = dmid_dh[..., seg, :, :]
    leg_term = -robot.leg_length * side[:, None] * e[..., seg, :]  # (..., F, 2)
    onehot = np.eye(robot.n_segments)[seg]  # (F, S)
    dpos_dh = dpos_dh + leg_term[..., None] * onehot[:, None, :]
    jac = dpos_dh @ hmap  # (..., F, 2, 2)
    return FootKinematics(pos=pos, jac=jac, heading=h[..., seg])


def joint_angles(robot: RobotModel, r: np.ndarray) -> np.ndarray:
    """Body joint angles (..., n_joints) in rad for shapes r (..., 2)."""
    return np.asarray(r, float) @ robot.basis.T

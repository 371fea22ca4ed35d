"""Displacement per gait cycle from motion-capture poses (ROS-agnostic core).

A pose is a world position (m) and orientation quaternion (x, y, z, w) of the
robot's rigid body (geometric centre, forward axis = the body's local x).
`up` names the world's vertical axis: 'z' (ROS, vrpn_mocap) or 'y' (OptiTrack
Motive default). The ground plane keeps a right-handed (forward, left) pair:
(x, y) for z-up, (z, x) for y-up. As in the paper, displacement is the
geometric centre's track projected on the forward and lateral axes of the
start pose, in body lengths, per cycle and in total.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

UP_AXES = ("z", "y")


def planar_pose(position, quaternion, up: str = "z") -> tuple[float, float, float]:
    """(u, v, yaw) in the ground plane from a 3-D pose; yaw of the body's x axis about `up`."""
    if up not in UP_AXES:
        raise ValueError(f"up axis must be one of {UP_AXES}, got {up!r}")
    x, y, z, w = (float(c) for c in quaternion)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0 and all(math.isfinite(c) for c in (x, y, z, w))):
        raise ValueError("invalid orientation quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])  # R e_x
    p = np.asarray(position, float)
    if not np.isfinite(p).all():
        raise ValueError("invalid position")
    if up == "z":
        return float(p[0]), float(p[1]), math.atan2(fwd[1], fwd[0])
    return float(p[2]), float(p[0]), math.atan2(fwd[0], fwd[2])


@dataclass
class CycleEvaluator:
    """Accumulates planar poses and reports displacement per cycle in the start pose's frame."""

    body_length: float
    cycle_time: float = 0.0
    start_time: float | None = None
    start_pose: tuple[float, float, float] | None = None
    last: tuple[float, float, float, float] | None = None  # t, u, v, yaw
    unwrapped_yaw: float = 0.0
    cycles: list[dict] = field(default_factory=list)
    _cycle_start: tuple[float, float, float] | None = None

    def start(self, t: float, cycle_time: float) -> None:
        if not (cycle_time > 0 and math.isfinite(cycle_time)):
            raise ValueError(f"cycle time must be positive, got {cycle_time}")
        self.start_time, self.cycle_time = t, cycle_time
        self.start_pose = self._cycle_start = None
        self.cycles = []

    def add(self, t: float, u: float, v: float, yaw: float) -> list[dict]:
        """Add a pose; returns the cycles completed by it (each a dict of BL and rad)."""
        if self.last is not None:
            dyaw = math.remainder(yaw - self.last[3], 2 * math.pi)
            self.unwrapped_yaw += dyaw
        else:
            self.unwrapped_yaw = yaw
        self.last = (t, u, v, yaw)
        if self.start_time is None or t < self.start_time:
            return []
        pose = (u, v, self.unwrapped_yaw)
        if self.start_pose is None:
            self.start_pose = self._cycle_start = pose
            return []
        done = []
        k = len(self.cycles)
        while t >= self.start_time + (k + 1) * self.cycle_time:
            done.append(self._report(self._cycle_start, pose, k))
            self._cycle_start = pose
            k += 1
        self.cycles.extend(done)
        return done

    def _project(self, a, b) -> tuple[float, float, float]:
        """Displacement from pose a to pose b on the start pose's forward/lateral axes."""
        th = self.start_pose[2]
        du, dv = b[0] - a[0], b[1] - a[1]
        c, s = math.cos(th), math.sin(th)
        return (c * du + s * dv) / self.body_length, (-s * du + c * dv) / self.body_length, b[2] - a[2]

    def _report(self, a, b, k) -> dict:
        dx, dy, dth = self._project(a, b)
        tx, ty, tth = self._project(self.start_pose, b)
        return {"cycle": k + 1, "dx_bl": dx, "dy_bl": dy, "dtheta_rad": dth,
                "total": {"dx_bl": tx, "dy_bl": ty, "dtheta_rad": tth},
                "mean_per_cycle": {"dx_bl": tx / (k + 1), "dy_bl": ty / (k + 1), "dtheta_rad": tth / (k + 1)}}

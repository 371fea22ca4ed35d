"""A simulated robot driven by measured joint angles, seen by a simulated motion capture (ROS-agnostic).

`SimRobot` steps the full quasi-static model (simulate.shape_and_stance and
simulate.set_point_steps, the same code as simulate_trajectory) from one joint
sample to the next: body joints give the shape, a leg is in stance while within
`stance_tol_rad` of its stance angle, the joints move linearly between samples.
Only the order of the samples matters (quasi-static), not their timing. World
frame: the plane's (x, y) in m with theta counter-clockwise (rad); the robot
starts at `start` (default the origin, heading +x).

`MocapModel` turns the planar pose into what a motion-capture driver
publishes: a 3-D pose of the rigid body (z or y up), with Gaussian noise,
a latency (stamp = capture time, delivered later) and seeded dropouts.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from .evaluation import UP_AXES, spatial_pose
from .robot import RobotModel, _midpoint_coefficients, foot_kinematics, segment_headings
from .simulate import compose_track, set_point_steps, shape_and_stance
from .trajectory import joint_specs


class SimRobot:
    """Planar pose of a robot whose joints follow the samples given to update()."""

    def __init__(self, robot: RobotModel, stance_tol_rad: float = math.radians(2.0), substeps: int = 4,
                 start=(0.0, 0.0, 0.0)):
        if not (stance_tol_rad > 0 and math.isfinite(stance_tol_rad)):
            raise ValueError(f"stance tolerance must be positive, got {stance_tol_rad}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.robot, self.stance_tol, self.substeps = robot, stance_tol_rad, substeps
        self.names = [s.name for s in joint_specs(robot)]
        self._col = {n: j for j, n in enumerate(self.names)}
        self.q = np.full(len(self.names), np.nan)  # latest joint angles (rad)
        self.pose = np.asarray(start, float).copy()  # x, y (m), theta (rad)
        self.shape = np.zeros(2)
        self.stance = np.ones(len(robot.legs), bool)
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self.samples = 0

    def update(self, names, positions) -> list[str]:
        """Take a joint sample (a subset of the joints is fine); returns the names it did not know.

        Steps the pose once every joint has been seen; non-finite values are ignored.
        """
        unknown = []
        for n, v in zip(names, positions, strict=True):
            j = self._col.get(n)
            if j is None:
                unknown.append(n)
            elif math.isfinite(v):
                self.q[j] = v
        if np.isnan(self.q).any():
            return unknown
        r, down = shape_and_stance(self.robot, self.names, self.q[None], self.stance_tol)
        if self._prev is not None and not np.array_equal(r, self._prev[0]):  # a still body does not move
            steps = set_point_steps(self.robot, np.vstack([self._prev[0], r]), np.vstack([self._prev[1], down]),
                                    self.substeps)
            self.pose = compose_track(steps, self.pose)[-1]
        self._prev = (r, down)
        self.shape, self.stance = r[0], down[0]
        self.samples += 1
        return unknown

    def _to_world(self, pts: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        return self.pose[:2] + pts @ np.array([[c, s], [-s, c]])

    def feet(self) -> np.ndarray:
        """World foot positions (legs, 2) m at the current shape."""
        return self._to_world(foot_kinematics(self.robot, self.shape).pos)

    def segments(self) -> np.ndarray:
        """World segment end points (segments, 2, 2) m, head to tail."""
        h = segment_headings(self.robot, self.shape)
        e = np.stack([np.cos(h), np.sin(h)], -1)
        mid = _midpoint_coefficients(self.robot) @ e
        half = 0.5 * self.robot.segment_length * e
        return self._to_world(np.stack([mid + half, mid - half], 1).reshape(-1, 2)).reshape(-1, 2, 2)


@dataclass
class MocapModel:
    """Motion-capture samples of a planar pose: noise (m, rad), latency (s), dropouts (per s, s), seeded."""

    up: str = "z"
    height_m: float = 0.05
    noise_m: float = 0.0
    noise_rad: float = 0.0
    latency_s: float = 0.0
    dropout_rate_hz: float = 0.0  # expected dropouts per second
    dropout_s: float = 0.2  # length of each dropout
    seed: int = 0
    _queue: collections.deque = field(default_factory=collections.deque, repr=False)
    _dropout_until: float = field(default=-math.inf, repr=False)
    _last: float | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.up not in UP_AXES:
            raise ValueError(f"up axis must be one of {UP_AXES}, got {self.up!r}")
        for k in ("noise_m", "noise_rad", "latency_s", "dropout_rate_hz", "dropout_s"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be >= 0, got {v}")
        self._rng = np.random.default_rng(self.seed)

    def capture(self, t: float, pose) -> None:
        """A camera frame at t (s) of the planar pose (x, y, theta); dropped while in a dropout."""
        dt = 0.0 if self._last is None else max(0.0, t - self._last)
        self._last = t
        if t < self._dropout_until:
            return
        if self.dropout_rate_hz > 0 and self._rng.random() < 1 - math.exp(-self.dropout_rate_hz * dt):
            self._dropout_until = t + self.dropout_s
            return
        x, y, th = (float(v) for v in pose)
        if self.noise_m > 0:
            x, y = x + self._rng.normal(0, self.noise_m), y + self._rng.normal(0, self.noise_m)
        if self.noise_rad > 0:
            th += self._rng.normal(0, self.noise_rad)
        pos, quat = spatial_pose(x, y, th, self.up, self.height_m)
        self._queue.append((t, pos, quat))

    def due(self, now: float) -> list[tuple[float, tuple, tuple]]:
        """The captured samples (stamp, position, quaternion) whose latency has passed by `now`."""
        out = []
        while self._queue and self._queue[0][0] + self.latency_s <= now:
            out.append(self._queue.popleft())
        return out


def plane_to_world(pts, up: str = "z", height: float = 0.0) -> np.ndarray:
    """3-D world points (n, 3) of plane points (n, 2) (forward u, left v) at `height` (as spatial_pose)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    h = np.full(len(pts), float(height))
    if up == "z":
        return np.stack([pts[:, 0], pts[:, 1], h], -1)
    if up == "y":
        return np.stack([pts[:, 1], h, pts[:, 0]], -1)
    raise ValueError(f"up axis must be one of {UP_AXES}, got {up!r}")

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

from contact_planner.core.robot import RobotModel, joint_specs
from contact_planner.core.se2 import compose_track
from contact_planner.execution.evaluation import UP_AXES, quaternion_product, spatial_pose
from contact_planner.model.kinematics import foot_kinematics, midpoint_coefficients, segment_headings
from contact_planner.model.simulate import set_point_steps, shape_and_stance


def take_sample(q: np.ndarray, col: dict[str, int], names, positions, unknown: list[str] | None = None) -> list[int]:
    """Write a joint sample's finite positions into q (in place, by name); the columns written. Names not in
    `col` go to `unknown`."""
    written = []
    for n, v in zip(names, positions, strict=True):
        j = col.get(n)
        if j is None:
            if unknown is not None:
                unknown.append(n)
        elif math.isfinite(v):
            q[j] = v
            written.append(j)
    return written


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
        self._prev: tuple[np.ndarray, np.ndarray, float] | None = None  # last r, stance, stamp
        self.samples = 0

    def update(self, names, positions) -> list[str]:
        """Take one joint sample (a subset of the joints is fine); returns the names it did not know.

        Steps the pose once every joint has been seen; non-finite values are ignored.
        """
        unknown: list[str] = []
        self.advance([(float(self.samples), names, positions)], unknown)
        return unknown

    def advance(self, samples, unknown: list[str] | None = None) -> np.ndarray:
        """Step through joint samples [(t, names, positions), ...] in order, all intervals in one batch.

        Returns the track rows (n, 4): t (s), x, y (m), theta (rad) at every substep, the time of each
        substep interpolated between its samples' stamps (the joints move linearly between samples).
        Unknown joint names are appended to `unknown`.
        """
        rows, times = [], []
        for t, names, positions in samples:
            take_sample(self.q, self._col, names, positions, unknown)
            if not np.isnan(self.q).any():
                rows.append(self.q.copy())
                times.append(float(t))
        if not rows:
            return np.zeros((0, 4))
        r, down = shape_and_stance(self.robot, self.names, np.array(rows), self.stance_tol)
        t_new = np.array(times)
        if self._prev is not None:
            r_all, d_all = np.vstack([self._prev[0], r]), np.vstack([self._prev[1], down])
            t_all = np.concatenate([[self._prev[2]], t_new])
        else:
            r_all, d_all, t_all = r, down, t_new
        track = np.zeros((0, 4))
        if len(r_all) >= 2 and not (r_all[1:] == r_all[:-1]).all():  # a still body does not move
            steps = set_point_steps(self.robot, r_all, d_all, self.substeps)
            poses = compose_track(steps, self.pose)[1:]
            frac = (np.arange(self.substeps) + 1) / self.substeps
            tt = (t_all[:-1, None] + frac[None] * np.diff(t_all)[:, None]).ravel()
            track = np.column_stack([tt, poses])
            self.pose = poses[-1]
        elif len(r_all) >= 2:
            track = np.column_stack([t_new, np.tile(self.pose, (len(t_new), 1))])
        self._prev = (r[-1:], down[-1:], times[-1])
        self.shape, self.stance = r[-1], down[-1]
        self.samples += len(rows)
        return track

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
        mid = midpoint_coefficients(self.robot) @ e
        half = 0.5 * self.robot.segment_length * e
        return self._to_world(np.stack([mid + half, mid - half], 1).reshape(-1, 2)).reshape(-1, 2, 2)


class TrackBuffer:
    """The recent track (t, x, y, theta) for looking up the pose at a time; bounded to `keep_s` seconds."""

    def __init__(self, start=(0.0, 0.0, 0.0), keep_s: float = 10.0):
        self.keep_s = keep_s
        self._rows = np.array([[-math.inf, *start]], float)

    @property
    def latest(self) -> float:
        return float(self._rows[-1, 0])

    def extend(self, rows: np.ndarray) -> None:
        rows = rows[rows[:, 0] >= self._rows[-1, 0]] if len(rows) else rows  # time never goes back
        if len(rows):
            self._rows = np.vstack([self._rows, rows])
            old = np.searchsorted(self._rows[:, 0], self._rows[-1, 0] - self.keep_s) - 1
            if old > 0:
                self._rows = self._rows[old:]

    def pose_at(self, t: float) -> np.ndarray:
        """Pose (x, y, theta) at t: linear between track rows, held after the last (and before the first)."""
        r = self._rows
        i = int(np.searchsorted(r[:, 0], t, side="right"))
        if i >= len(r):
            return r[-1, 1:].copy()
        if i == 0:
            return r[0, 1:].copy()
        t0, t1 = r[i - 1, 0], r[i, 0]
        w = 0.0 if not math.isfinite(t0) or t1 <= t0 else (t - t0) / (t1 - t0)
        return r[i - 1, 1:] + w * (r[i, 1:] - r[i - 1, 1:])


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
        x, y, th = (float(v) for v in pose[:3])
        if self.noise_m > 0:
            x, y = x + self._rng.normal(0, self.noise_m), y + self._rng.normal(0, self.noise_m)
        if self.noise_rad > 0:
            th += self._rng.normal(0, self.noise_rad)
        pos, quat = spatial_pose(x, y, th, self.up, self.height_m)
        if len(pose) >= 5:  # the body's up axis leans by (x, y) in the plane: a tilted body
            quat = quaternion_product(tilt_quaternion(float(pose[3]), float(pose[4]), self.up), quat)
        self._queue.append((t, pos, quat))

    def due(self, now: float) -> list[tuple[float, tuple, tuple]]:
        """The captured samples (stamp, position, quaternion) whose latency has passed by `now`."""
        out = []
        while self._queue and self._queue[0][0] + self.latency_s <= now:
            out.append(self._queue.popleft())
        return out


def tilt_quaternion(nx: float, ny: float, up: str = "z") -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) turning the world's up axis onto the unit vector whose components along
    the plane's (forward, left) axes are (nx, ny) (an upward vector: its up component is positive)."""
    nz = math.sqrt(max(0.0, 1.0 - nx * nx - ny * ny))
    axis = np.array([-ny, nx, 0.0]) if up == "z" else np.array([nx, 0.0, -ny])  # up x n in world axes
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    half = 0.5 * math.atan2(s, nz)
    a = axis / s * math.sin(half)
    return (float(a[0]), float(a[1]), float(a[2]), math.cos(half))


def plane_to_world(pts, up: str = "z", height: float = 0.0) -> np.ndarray:
    """3-D world points (n, 3) of plane points (n, 2) (forward u, left v) at `height` (as spatial_pose)."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    h = np.full(len(pts), float(height))
    if up == "z":
        return np.stack([pts[:, 0], pts[:, 1], h], -1)
    if up == "y":
        return np.stack([pts[:, 1], h, pts[:, 0]], -1)
    raise ValueError(f"up axis must be one of {UP_AXES}, got {up!r}")

"""Trajectories as the driver executes them: validation, interpolation, and the command limiter.

Units: rad, s, rad/s, rad/s^2 (joint frame). ROS-agnostic and bus-free, so the
planner can check a trajectory with the driver's own rules before it answers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .ax12 import JointCalibration
from .config import DriverConfig

DEFAULT_MAX_POINTS = 100_000
LIMIT_TOL = 1e-9  # rad


class TrajectoryError(ValueError):
    """A trajectory that is rejected; the robot holds."""


@dataclass
class Trajectory:
    """Validated set-points: joint names, times (T,) s from its time 0 (increasing), positions (T, J) rad."""

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    traj_id: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        """Positions (J,) at trajectory time t: the first point before it starts, linear between points."""
        i = int(np.searchsorted(self.times, t, side="right"))
        if i <= 0:
            return self.positions[0].copy()
        if i >= len(self.times):
            return self.positions[-1].copy()
        t0, t1 = self.times[i - 1], self.times[i]
        a = (t - t0) / (t1 - t0)
        return (1 - a) * self.positions[i - 1] + a * self.positions[i]


def _calibrations(config: DriverConfig | Mapping[str, JointCalibration]) -> Mapping[str, JointCalibration]:
    return config.by_name if isinstance(config, DriverConfig) else config


def validate_trajectory(joint_names: Sequence[str], times, positions,
                        config: DriverConfig | Mapping[str, JointCalibration],
                        max_points: int | None = DEFAULT_MAX_POINTS, traj_id: str = "") -> Trajectory:
    """The driver's rules: known, distinct names; (T,) times >= 0 strictly increasing; (T, J) finite positions
    within the joint limits; at most `max_points` points. Raises TrajectoryError with the reason."""
    cal = _calibrations(config)
    names = list(joint_names)
    if not names:
        raise TrajectoryError("no joint names")
    if len(set(names)) != len(names):
        raise TrajectoryError("duplicate joint names")
    unknown = [n for n in names if n not in cal]
    if unknown:
        raise TrajectoryError(f"unknown joints {unknown[:8]} (known: {sorted(cal)})")
    t = np.asarray(times, float)
    if t.ndim != 1 or len(t) == 0:
        raise TrajectoryError("no points")
    if max_points is not None and len(t) > max_points:
        raise TrajectoryError(f"{len(t)} points exceed the cap of {max_points} (parameter max_trajectory_points)")
    q = np.asarray(positions, float)
    if q.shape != (len(t), len(names)):
        raise TrajectoryError(f"positions have shape {q.shape}, expected {(len(t), len(names))}")
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise TrajectoryError("non-finite time or position")
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        k = 0 if t[0] < 0 else int(np.argmax(np.diff(t) <= 0)) + 1
        raise TrajectoryError(f"times must be >= 0 and strictly increasing (point {k}: {t[k]!r} s)")
    lo = np.radians([cal[n].min_deg for n in names])
    hi = np.radians([cal[n].max_deg for n in names])
    bad = (q < lo - LIMIT_TOL) | (q > hi + LIMIT_TOL)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        c = cal[names[j]]
        raise TrajectoryError(f"{names[j]} point {k}: {math.degrees(q[k, j]):.2f} deg outside "
                              f"[{c.min_deg}, {c.max_deg}]")
    return Trajectory(names, t, np.clip(q, lo, hi), traj_id)


def demanded_speeds(traj: Trajectory) -> np.ndarray:
    """Largest segment speed (J,) rad/s the trajectory asks of each of its joints."""
    if len(traj.times) < 2:
        return np.zeros(len(traj.joint_names))
    return np.max(np.abs(np.diff(traj.positions, axis=0)) / np.diff(traj.times)[:, None], axis=0)


def speed_report(traj: Trajectory, config: DriverConfig) -> str:
    """'' or which joints the speed limit will slow down (the limiter saturates them; tracking lags)."""
    v = demanded_speeds(traj)
    idx = {n: i for i, n in enumerate(config.names)}
    over = [(n, v[j], config.max_speed[idx[n]]) for j, n in enumerate(traj.joint_names)
            if v[j] > config.max_speed[idx[n]] * (1 + 1e-9)]
    if not over:
        return ""
    worst = max(over, key=lambda o: o[1] / o[2])
    return (f"speed-limited: {len(over)} joint(s) ask more than their limit, worst {worst[0]} "
            f"{math.degrees(worst[1]):.0f} deg/s > {math.degrees(worst[2]):.0f} deg/s")


def approach_time(start: np.ndarray, target: np.ndarray, speed: float) -> float:
    """Duration (s) of a straight joint-space move at `speed` rad/s on the joint that moves most."""
    d = float(np.max(np.abs(target - start))) if len(start) else 0.0
    return d / speed if d > 1e-6 else 0.0


class CommandLimiter:
    """Joint commands that respect speed and acceleration limits on every control step.

    Tracks a reference q_ref (clipped to the limits) with velocity feed-forward
    v_ref; the correction is braking-limited (the discrete-time bang-bang speed,
    about sqrt(2 a |e|)) so it stops on a still reference without overshoot.
    `stop` ramps the velocity down at the acceleration limit. Positions are kept
    within [lo, hi].
    """

    def __init__(self, q0: np.ndarray, max_speed: np.ndarray, max_accel: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray):
        self.q = np.clip(np.asarray(q0, float), lo, hi)
        self.v = np.zeros_like(self.q)
        self.vmax, self.amax, self.lo, self.hi = max_speed, max_accel, lo, hi

    def reset(self, q: np.ndarray) -> None:
        self.q = np.clip(np.asarray(q, float), self.lo, self.hi)
        self.v[:] = 0.0

    def _integrate(self, v: np.ndarray, dt: float) -> np.ndarray:
        q = self.q + v * dt
        clipped = np.clip(q, self.lo, self.hi)
        v = np.where(clipped != q, 0.0, v)
        self.q, self.v = clipped, v
        return self.q

    def track(self, q_ref: np.ndarray, v_ref: np.ndarray, dt: float) -> np.ndarray:
        """Advance dt s toward q_ref (J,) rad moving at v_ref (J,) rad/s; returns the command."""
        if dt <= 0:
            return self.q
        e = np.clip(q_ref, self.lo, self.hi) - self.q
        # the fastest speed from which decelerating by amax * dt per step stops exactly on the reference
        # (n steps left: v = |e| / (n dt) + (n - 1) a dt / 2, which drops by exactly a dt a step)
        ae = np.abs(e)
        n = np.maximum(np.floor((1 + np.sqrt(1 + 8 * ae / (self.amax * dt * dt))) / 2), 1.0)
        v_fb = np.sign(e) * (ae / (n * dt) + (n - 1) * self.amax * dt / 2)
        v = np.clip(v_ref + v_fb, -self.vmax, self.vmax)
        dv = self.amax * dt
        v = np.clip(v, self.v - dv, self.v + dv)
        return self._integrate(v, dt)

    def stop(self, dt: float) -> bool:
        """Ramp the velocity toward 0 for dt s; True once every joint stands still."""
        if dt > 0:
            v = np.sign(self.v) * np.maximum(np.abs(self.v) - self.amax * dt, 0.0)
            self._integrate(v, dt)
        return bool(np.all(self.v == 0.0))

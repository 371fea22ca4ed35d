"""Trajectories as the driver executes them: validation, interpolation, and the command limiter.

Units: rad, s, rad/s, rad/s^2 (joint frame). ROS-agnostic and bus-free, so the
planner can check a trajectory with the driver's own rules before it answers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from hexapod_driver.robot_file import quote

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
        shown = ", ".join(quote(n) for n in unknown[:4]) + (f" and {len(unknown) - 4} more" if len(unknown) > 4 else "")
        raise TrajectoryError(f"unknown joints {shown} (known: {', '.join(sorted(cal))})")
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


APPROACH_MODES = ("staged", "direct")


@dataclass
class Approach:
    """The move from the present command to a trajectory's first point: waypoints (S+1, J) rad joined by
    straight joint-space stages lasting `durations` (S,) s (each > 0), `labels` naming the stages."""

    waypoints: np.ndarray
    durations: np.ndarray
    labels: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return float(self.durations.sum())

    def at(self, t: float) -> np.ndarray:
        """Positions (J,) at t s after the approach began (the first waypoint before, the last after)."""
        if len(self.durations) == 0 or t >= self.duration_s:
            return self.waypoints[-1].copy()
        ends = np.cumsum(self.durations)
        k = int(np.searchsorted(ends, max(t, 0.0), side="right"))
        a = (max(t, 0.0) - (ends[k] - self.durations[k])) / self.durations[k]
        return (1 - a) * self.waypoints[k] + a * self.waypoints[k + 1]

    def describe(self) -> str:
        parts = ", ".join(f"{lab} {d:.2f} s" for lab, d in zip(self.labels, self.durations, strict=True))
        return f"approach {self.duration_s:.2f} s to the first point" + (f" ({parts})" if len(self.labels) > 1 else "")


def plan_approach(q_from: np.ndarray, q_to: np.ndarray, speed: float, stance: np.ndarray | None = None,
                  mode: str = "staged") -> Approach:
    """The approach from q_from to q_to (J,) rad at `speed` rad/s on the joint that moves most in each stage.

    `staged` with leg joints (finite `stance`, their foot-down angles in rad): 1. the leg joints to stance,
    every foot down, the body joints still; 2. the body joints to their first-point values with every foot
    down (the widest support, and a body move whose effect on the robot does not depend on the gait);
    3. the leg joints to their first-point values (contacts change, the body is still). `direct`, no leg
    joint, or body joints already in place: one straight move of every joint together. Stages that move
    nothing are left out.
    """
    if mode not in APPROACH_MODES:
        raise ValueError(f"approach mode must be one of {APPROACH_MODES}, got {mode!r}")
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    stance = np.full(len(q_from), np.nan) if stance is None else np.asarray(stance, float)
    legs = np.isfinite(stance)
    body_moves = approach_time(q_from[~legs], q_to[~legs], speed) > 0
    if mode == "direct" or not legs.any() or not body_moves:
        points, labels = [q_to], ["all joints"]
    else:
        st = np.where(legs, stance, 0.0)
        points = [np.where(legs, st, q_from), np.where(legs, st, q_to), q_to]
        labels = ["feet down", "body joints", "leg joints"]
    wps, durs, labs = [q_from], [], []
    for p, lab in zip(points, labels, strict=True):
        d = approach_time(wps[-1], p, speed)
        if d > 0:
            wps.append(p)
            durs.append(d)
            labs.append(lab)
    wps[-1] = q_to  # a stage left out for moving < 1e-6 rad: end exactly on the first point
    return Approach(np.array(wps), np.array(durs), tuple(labs))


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

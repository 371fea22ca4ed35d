"""The MuJoCo world as the simulated robot of the closed loop: `SimRobot`'s interface (sim_robot.py).

The driver's `joint_states` carry each servo's present position as last read: round robin, every
joint refreshed once per feedback period (0.1 s at the driver's default 10 Hz), so a joint's reported
value is a staircase. A staircase played into physics would jerk the body; instead each joint's
trajectory is rebuilt from the samples where its value changed (a hold is inserted where it starts
moving after standing still), linear between them, and the world is stepped (1 ms steps) up to one
feedback period plus LAG_MARGIN_S behind the newest sample, so every joint's next change is known.
Those positions are the MuJoCo servos' goals. The first complete sample places the robot (body frame
at `start`) and lets it settle for SETTLE_S. Track rows: t (s, the samples' clock), x, y (m), theta
(rad) of the body frame, and the x and y components of the middle segment's up axis (its tilt),
every 5 ms. Gaps longer than MAX_GAP_S are not simulated (the robot holds).
"""

from __future__ import annotations

import math

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.execution.sim_robot import take_sample
from contact_planner.physics.rollout import RECORD_EVERY
from contact_planner.physics.world import MujocoWorld, planar_pose

SETTLE_S = 0.3
MAX_GAP_S = 0.5
LAG_MARGIN_S = 0.05
KEEP_S = 2.0  # joint history kept behind the simulated time


class MujocoSimRobot:
    """A robot in its MuJoCo world driven by joint samples; the track as SimRobot.advance returns it."""

    substeps = 20  # track rows per marker point (one every 0.1 s)

    def __init__(self, robot: RobotModel, ideal: bool = False, start=(0.0, 0.0, 0.0),
                 feedback_period_s: float = 0.1):
        if not (math.isfinite(feedback_period_s) and 0 < feedback_period_s <= 1.0):
            raise ValueError(f"feedback period must be in (0, 1] s, got {feedback_period_s}")
        self.robot = robot
        self.world = MujocoWorld(robot, ideal)
        self.names = list(self.world.joint_names)
        self._col = {n: j for j, n in enumerate(self.names)}
        self.q = np.full(len(self.names), np.nan)
        self.start = tuple(float(v) for v in start)
        self.pose = np.asarray(self.start, float).copy()
        self.stance = np.ones(len(robot.legs), bool)
        self.samples = 0
        self.period = feedback_period_s
        self.lag = feedback_period_s + LAG_MARGIN_S
        self._knots: list[list[tuple[float, float]]] = [[] for _ in self.names]  # per joint (t, value)
        self._t_sim: float | None = None
        self._t_first: float | None = None
        self._latest = -math.inf
        self._mid = robot.n_segments // 2
        self.dt = float(self.world.model.opt.timestep)

    def _row(self, t: float) -> np.ndarray:
        parts = self.world.rows.split(self.world.sensors())
        pose = planar_pose(parts)[0]
        if self._t_sim is not None:  # continuous heading
            pose[2] = self.pose[2] + math.remainder(pose[2] - self.pose[2], 2 * math.pi)
        self.pose = pose
        up = parts["seg_z"][0, self._mid]
        return np.array([t, pose[0], pose[1], pose[2], up[0], up[1]])

    def _add(self, t: float, j: int, v: float) -> None:
        knots = self._knots[j]
        if knots and v == knots[-1][1]:
            return
        if knots and t - knots[-1][0] > self.period * 1.5:  # it stood still until about one period ago
            knots.append((t - self.period, knots[-1][1]))
        knots.append((t, v))

    def _goals(self, times: np.ndarray) -> np.ndarray:
        """Joint goals (len(times), J) from each joint's knots (held before the first, after the last)."""
        return np.stack([np.interp(times, [k[0] for k in kn], [k[1] for k in kn]) for kn in self._knots], -1)

    def advance(self, samples, unknown: list[str] | None = None) -> np.ndarray:
        """Take joint samples [(t, names, positions), ...]; step the world as far as they determine it.

        Returns the track rows (n, 6) produced.
        """
        for t, names, positions in samples:
            t = float(t)
            for j in take_sample(self.q, self._col, names, positions, unknown):
                self._add(t, j, float(self.q[j]))
            self._latest = max(self._latest, t)
            self.samples += 1
            if self._t_first is None and not np.isnan(self.q).any():
                self._t_first = t  # every joint known from here on
        if np.isnan(self.q).any():
            return np.zeros((0, 6))
        rows: list[np.ndarray] = []
        target = self._latest - self.lag
        if self._t_sim is None:
            assert self._t_first is not None
            self._t_sim = self._t_first
            self.world.reset(self._goals(np.array([self._t_sim]))[0], pose=self.start)
            self.world.step(int(round(SETTLE_S / self.dt)))
            rows.append(self._row(self._t_sim))
        self._t_sim = max(self._t_sim, target - MAX_GAP_S)  # a long gap is not simulated
        n = int((target - self._t_sim) / self.dt)
        if n > 0:
            times = self._t_sim + (np.arange(n) + 1) * self.dt
            goals = self._goals(times)
            for k in range(n):
                self.world.command(goals[k])
                self.world.step()
                if (k + 1) % RECORD_EVERY == 0 or k == n - 1:
                    rows.append(self._row(float(times[k])))
            self._t_sim = float(times[-1])
            self.stance = self.world.stance_of(goals[-1])
            for kn in self._knots:  # history behind the simulated time, the last knot kept
                old = sum(1 for k in kn if k[0] < self._t_sim - KEEP_S)
                del kn[: min(old, len(kn) - 1)]
        return np.array(rows) if rows else np.zeros((0, 6))

    def feet(self) -> np.ndarray:
        """World foot positions (legs, 2) m."""
        return self.world.foot_positions()

    def segments(self) -> np.ndarray:
        """World segment end points (segments, 2, 2) m, head to tail."""
        return self.world.segment_ends()

"""An emulated AX-12A chain whose servos are the MuJoCo world's actuators.

`WorldBus` is hexapod_driver.emulator.EmulatedBus (Protocol 1.0 on a pty, the same packets, faults and
control table) with the servo model replaced by physics: every emulator tick, each servo's Goal Position
(ticks, through the robot YAML's zero offset and direction) becomes its MuJoCo actuator's goal, the
torque enable and torque limit registers scale the actuator's torque, the world steps to the wall clock
(1 ms steps, at most MAX_CATCH_UP_S per tick: a starved process loses time rather than racing), and
Present Position, Present Speed, Present Load and Moving are read back from the joints. So servo lag,
the stall torque and the bus are one model. The body's track (wall-clock s, x, y m, theta rad, and the
middle segment's up-axis x, y) is kept every 5 ms of simulated time for the motion capture; the Moving
Speed register is not modelled (the servos move as fast as their torque and back-EMF allow).
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from contact_planner.core.robot import RobotModel, load_robot
from contact_planner.physics.rollout import RECORD_EVERY
from contact_planner.physics.world import MujocoWorld, planar_pose
from hexapod_driver import ax12
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EmulatedBus

MAX_CATCH_UP_S = 0.3
SETTLE_S = 0.3
TRACK_KEEP = 20000  # rows (100 s at 5 ms)


class WorldBus(EmulatedBus):
    """The robot's servo chain on a pty, moved by the MuJoCo world (see the module docstring)."""

    substeps = 20  # track rows per marker point (one every 0.1 s)

    def __init__(self, robot: RobotModel, link: str | None = None, ideal: bool = False,
                 start=(0.0, 0.0, 0.0)):
        self.robot = robot
        self.world = MujocoWorld(robot, ideal)
        calib = {c.name: c for c in load_driver_config(robot.source).joints}
        missing = [n for n in self.world.joint_names if n not in calib]
        if missing:
            raise ValueError(f"joints without a servo in the robot YAML: {missing}")
        self.calib = [calib[n] for n in self.world.joint_names]
        q0 = np.zeros(len(self.calib))
        for j, c in enumerate(self.calib):
            q0[j] = min(max(0.0, math.radians(c.min_deg)), math.radians(c.max_deg))
        self.world.reset(q0, pose=start)
        self.world.step(int(round(SETTLE_S / self.world.model.opt.timestep)))
        present = {c.servo_id: c.to_ticks(float(v)) for c, v in zip(self.calib, q0, strict=True)}
        super().__init__([c.servo_id for c in self.calib], present=present, link=None)
        self._want_link = link  # made in start(), once the chain answers (a driver may open it at once)
        for c in self.calib:  # torque off at power-up, like the servos
            self.servos[c.servo_id].set(ax12.TORQUE_ENABLE, 0)
        self.q_goal = q0.copy()
        self._qadr = np.array([self.world.model.joint(n).qposadr[0] for n in self.world.joint_names])
        self._dadr = np.array([self.world.model.joint(n).dofadr[0] for n in self.world.joint_names])
        m = self.world.model
        self._servo_act = np.array([m.actuator(n).id for n in self.world.joint_names
                                    if n in self.world.layout.joint_names], int)
        self._servo_col = np.array([j for j, n in enumerate(self.world.joint_names)
                                    if n in self.world.layout.joint_names], int)
        self._force = m.actuator_forcerange[self._servo_act].copy()
        self._h = float(m.opt.timestep)
        self._acc = 0.0
        self._wall_offset = time.time() - time.monotonic()
        self._sim_mono = time.monotonic()
        self.track_lock = threading.Lock()
        self.track: collections.deque = collections.deque(maxlen=TRACK_KEEP)
        self.lost_s = 0.0  # simulated time skipped because the process was starved
        self.stance = np.ones(len(robot.legs), bool)
        self.pose = np.asarray(start, float).copy()
        self._mid = robot.n_segments // 2
        self._steps = 0
        self._record(self._sim_mono)

    def start(self) -> WorldBus:
        super().start()
        self.link = self._want_link
        self.make_link()
        return self

    def _record(self, mono: float) -> None:
        parts = self.world.rows.split(self.world.sensors())
        pose = planar_pose(parts)[0]
        pose[2] = self.pose[2] + math.remainder(pose[2] - self.pose[2], 2 * math.pi)
        self.pose = pose
        up = parts["seg_z"][0, self._mid]
        with self.track_lock:
            self.track.append((mono + self._wall_offset, pose[0], pose[1], pose[2], up[0], up[1]))

    def step_servos(self, dt: float) -> None:
        """Goals and torque from the control tables, physics to the wall clock, present state back."""
        scale = np.zeros(len(self.calib))
        for j, c in enumerate(self.calib):
            s = self.servos[c.servo_id]
            if s.get(ax12.TORQUE_ENABLE):
                scale[j] = s.get(ax12.TORQUE_LIMIT) / 1023.0
                self.q_goal[j] = c.from_ticks(s.get(ax12.GOAL_POSITION))
        m = self.world.model
        m.actuator_forcerange[self._servo_act] = self._force * scale[self._servo_col, None]
        self._acc += dt
        if self._acc > MAX_CATCH_UP_S:
            self.lost_s += self._acc - MAX_CATCH_UP_S
            self._acc = MAX_CATCH_UP_S
        n = int(self._acc / self._h)
        self._acc -= n * self._h
        self.world.command(self.q_goal)
        for _ in range(n):
            self.world.step()
            self._steps += 1
            self._sim_mono = time.monotonic() - self._acc
            if self._steps % RECORD_EVERY == 0:
                self._record(time.monotonic())
        d = self.world.data
        q, qd = d.qpos[self._qadr], d.qvel[self._dadr]
        force = np.zeros(len(self.calib))
        force[self._servo_col] = d.actuator_force[self._servo_act]
        for j, c in enumerate(self.calib):
            s = self.servos[c.servo_id]
            ticks = min(ax12.TICKS, max(0, ax12.deg_to_ticks(c.servo_deg(float(q[j])))))
            s.position = float(ticks)
            s.set(ax12.PRESENT_POSITION, ticks)
            speed = min(1023, int(abs(math.degrees(qd[j])) / 6.0 / ax12.RPM_PER_SPEED_UNIT))
            s.set(ax12.PRESENT_SPEED, speed | (0x400 if c.direction * qd[j] < 0 else 0))
            load = min(1023, int(abs(force[j]) / self.robot.physics.stall_torque_nm * 1023))
            s.set(ax12.PRESENT_LOAD, load | (0x400 if c.direction * force[j] < 0 else 0))
            s.set(ax12.MOVING, int(abs(s.get(ax12.GOAL_POSITION) - ticks) > 1 and bool(s.get(ax12.TORQUE_ENABLE))))
        self.stance = self.world.stance_of(self.q_goal)

    def take_track(self) -> np.ndarray:
        """The track rows recorded since the last call (n, 6)."""
        with self.track_lock:
            rows = list(self.track)
            self.track.clear()
        return np.array(rows) if rows else np.zeros((0, 6))

    def feet(self) -> np.ndarray:
        """World foot positions (legs, 2) m."""
        with self.lock:
            return self.world.foot_positions()

    def segments(self) -> np.ndarray:
        """World segment end points (segments, 2, 2) m, head to tail."""
        with self.lock:
            return self.world.segment_ends()


def _serve(conn, robot_source: str, link: str | None, ideal: bool) -> None:
    """Child process of WorldBusProcess: run a WorldBus and answer `conn`'s calls (take_track, feet,
    segments, stance, lost_s, stop)."""
    import os
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is the parent's to handle: it says stop
    try:
        os.nice(-10)  # a servo chain answers on time however busy the computer is (where allowed)
    except OSError:
        pass
    try:
        bus = WorldBus(load_robot(robot_source), link=link, ideal=ideal).start()
    except Exception as exc:  # noqa: BLE001 - handed back to the parent
        conn.send((False, exc))
        return
    conn.send((True, bus.device))
    while True:
        try:
            name = conn.recv()
        except (EOFError, OSError):
            bus.stop()
            return
        if isinstance(name, tuple) and name[0] == "stop":  # ("stop", quiet_s, linger_s)
            _, quiet_s, linger_s = name
            t0 = time.monotonic()
            seen, last = bus.bytes_in, t0
            while time.monotonic() - t0 < linger_s:  # answer on until the driver has let go of the bus
                time.sleep(0.05)
                if bus.bytes_in != seen:
                    seen, last = bus.bytes_in, time.monotonic()
                elif time.monotonic() - last >= quiet_s:
                    break
            with bus.lock:
                on = [sid for sid, sv in bus.servos.items() if sv.get(ax12.TORQUE_ENABLE)]
            bus.stop()
            try:  # the servos' state at exit shows what the driver left them in
                print(f"world bus: at exit torque off on all {len(bus.servos)} servos" if not on else
                      f"world bus: at exit torque ON on ids {on}", file=sys.stderr, flush=True)
            except OSError:
                pass
            conn.send((True, None))
            return
        try:
            value = bus.stance.copy() if name == "stance" else bus.lost_s if name == "lost_s" else getattr(bus, name)()
            conn.send((True, value))
        except Exception as exc:  # noqa: BLE001 - handed back to the parent
            conn.send((False, exc))


class WorldBusProcess:
    """A WorldBus in a child process (its own interpreter and GIL, as a real servo chain would be), so the
    ROS node beside it never delays a reply; the track, feet, segments and stance over a pipe."""

    substeps = WorldBus.substeps

    def __init__(self, robot: RobotModel, link: str | None = None, ideal: bool = False, timeout_s: float = 60.0):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self._proc = ctx.Process(target=_serve, args=(child, robot.source, link, ideal), daemon=True)
        self._proc.start()
        if not self._conn.poll(timeout_s):
            self._proc.kill()
            raise RuntimeError(f"the physics bus did not start within {timeout_s:.0f} s")
        ok, value = self._conn.recv()
        if not ok:
            raise value
        self.device, self.link = value, link
        self.robot = robot
        self.stance = np.ones(len(robot.legs), bool)
        self.pose = np.zeros(3)  # the start pose; the track has the rest

    def _ask(self, name):
        with self._lock:
            self._conn.send(name)
            ok, value = self._conn.recv()
        if not ok:
            raise value
        return value

    def take_track(self) -> np.ndarray:
        rows = self._ask("take_track")
        self.stance = self._ask("stance")
        return rows

    def feet(self) -> np.ndarray:
        return self._ask("feet")

    def segments(self) -> np.ndarray:
        return self._ask("segments")

    @property
    def lost_s(self) -> float:
        return float(self._ask("lost_s"))

    def stop(self, quiet_s: float = 0.0, linger_s: float = 0.0) -> None:
        """Stop the chain; with linger_s > 0 it first answers on until nobody wrote to it for quiet_s
        (the driver has applied its shutdown policy), at most linger_s."""
        if self._proc.is_alive():
            try:
                self._ask(("stop", quiet_s, linger_s))
            except (EOFError, OSError, BrokenPipeError):
                pass
            self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)

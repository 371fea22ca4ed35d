"""A MuJoCo world of a robot model: place it, command its servos, step, read its sensors.

World frame: z up, the floor at z = 0, (x, y) the plane. The planar body pose is the project's body
frame (kinematics.py): origin at the mean of the segment midpoints, heading the mean of the segment
headings. Joint commands are joint angles in rad in the trajectories' joint frame (before servo
direction and zero offset), in the robot's joint order.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from contact_planner.core.robot import BodyJoint, LegJoint, RobotModel, joint_specs
from contact_planner.model.kinematics import midpoint_coefficients
from contact_planner.physics.mjcf import robot_mjcf

LIFT_FORCE_N = 0.5  # ideal mode: upward force on a lifted foot's slide (its mass is 1 g)
START_CLEARANCE_M = 0.0005  # the robot is placed this far above its stance height, then settles


class SensorRows:
    """Views into stacked sensor rows (T, nsensordata): segment frames, foot loads, belly, actuators."""

    def __init__(self, n_segments: int, n_feet: int, n_actuators: int):
        self.s, self.f, self.a = n_segments, n_feet, n_actuators
        self.width = 9 * n_segments + 4 * n_feet + n_segments + n_actuators

    def split(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        rows = np.atleast_2d(rows)
        t = len(rows)
        seg = rows[:, : 9 * self.s].reshape(t, self.s, 3, 3)  # pos, x axis, z axis
        o = 9 * self.s
        foot = rows[:, o : o + 4 * self.f].reshape(t, self.f, 4)  # touch, lin vel (3)
        o += 4 * self.f
        belly = rows[:, o : o + self.s]
        act = rows[:, o + self.s : o + self.s + self.a]
        return {"seg_pos": seg[:, :, 0], "seg_x": seg[:, :, 1], "seg_z": seg[:, :, 2], "foot_load": foot[:, :, 0],
                "foot_vel": foot[:, :, 1:], "belly_load": belly, "actuator_force": act}


def planar_pose(parts: dict[str, np.ndarray]) -> np.ndarray:
    """Body-frame poses (T, 3): x, y (m), theta (rad, continuous over T) from split sensor rows."""
    h = np.arctan2(parts["seg_x"][..., 1], parts["seg_x"][..., 0])  # (T, S) segment headings
    h = h[:, :1] + np.angle(np.exp(1j * (h - h[:, :1])))  # each within pi of the head's
    theta = np.unwrap(h.mean(1))
    xy = parts["seg_pos"][..., :2].mean(1)
    return np.column_stack([xy, theta])


def tilt(parts: dict[str, np.ndarray]) -> np.ndarray:
    """Largest segment tilt (T,) rad: the angle of each segment's z axis from the vertical."""
    return np.arccos(np.clip(parts["seg_z"][..., 2], -1.0, 1.0)).max(1)


class MujocoWorld:
    """One robot in its generated world (full rigid-body, or `ideal`: level body, prescribed loads)."""

    def __init__(self, robot: RobotModel, ideal: bool = False):
        xml, self.layout = robot_mjcf(robot, ideal)
        self.robot, self.ideal, self.xml = robot, ideal, xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.specs = joint_specs(robot)
        self.joint_names = [s.name for s in self.specs]
        self.rows = SensorRows(robot.n_segments, len(robot.legs), len(self.layout.joint_names))
        if self.rows.width != self.model.nsensordata:
            raise RuntimeError("generated sensors do not match their layout")
        act = {self.model.actuator(i).name: i for i in range(self.model.nu)}
        self._servo = np.array([act[n] for n in self.layout.joint_names], int)
        self._servo_col = np.array([self.joint_names.index(n) for n in self.layout.joint_names], int)
        self._press = np.array([act[n] for n in self.layout.press_actuators], int)
        leg_bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"leg_{leg.name}_body")
                      for leg in robot.legs]
        self._leg_weight = float(self.model.body_subtreemass[leg_bodies].mean()) * -float(self.model.opt.gravity[2])
        legs = list(robot.leg_names)
        self._leg_col = np.full(len(legs), -1)
        self._stance = np.zeros(len(legs))
        self._swing = np.zeros(len(legs))
        for j, s in enumerate(self.specs):
            if isinstance(s, LegJoint):
                i = legs.index(s.leg)
                self._leg_col[i] = j
                self._stance[i], self._swing[i] = math.radians(s.stance_deg), math.radians(s.swing_deg)
        self._body_cols = [j for j, s in enumerate(self.specs) if isinstance(s, BodyJoint)]
        self._body_index = [s.shape_index for s in self.specs if isinstance(s, BodyJoint)]

    @property
    def time(self) -> float:
        return float(self.data.time)

    def stance_of(self, q: np.ndarray) -> np.ndarray:
        """Legs (..., legs) whose joint set-point is nearer the stance angle than the swing angle."""
        q = np.asarray(q, float)
        has = self._leg_col >= 0
        leg_q = np.where(has, q[..., np.maximum(self._leg_col, 0)], self._stance)
        return np.abs(leg_q - self._stance) <= 0.5 * np.abs(self._swing - self._stance) + 1e-12

    def reset(self, q0: np.ndarray, pose=(0.0, 0.0, 0.0), down: np.ndarray | None = None) -> None:
        """Place the robot at joint angles q0 (J,) with its body frame at pose (x, y m, theta rad)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q0 = np.asarray(q0, float)
        for j, name in enumerate(self.joint_names):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid >= 0:
                lo, hi = m.jnt_range[jid]
                d.qpos[m.jnt_qposadr[jid]] = np.clip(q0[j], lo, hi)
        alpha = np.zeros(self.robot.n_joints)
        alpha[self._body_index] = q0[self._body_cols]
        h = -np.concatenate([[0.0], np.cumsum(alpha)])
        h -= h.mean()
        mid = midpoint_coefficients(self.robot) @ np.stack([np.cos(h), np.sin(h)], -1)
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        head = np.array([x + c * mid[0, 0] - s * mid[0, 1], y + s * mid[0, 0] + c * mid[0, 1]])
        yaw = th + h[0]
        if self.ideal:
            for name, v in (("root_x", head[0]), ("root_y", head[1]), ("root_yaw", yaw)):
                jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
                d.qpos[m.jnt_qposadr[jid]] = v
            # the chain hangs at the model's stance height already (the body's pos in the MJCF)
        else:
            d.qpos[:3] = [head[0], head[1], self.layout.stance_height_m + START_CLEARANCE_M]
            d.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        self.command(q0, down)
        mujoco.mj_forward(m, d)

    def command(self, q: np.ndarray, down: np.ndarray | None = None) -> None:
        """Servo goals q (J,) rad; in the ideal mode the stance feet `down` (legs,) (default from q)."""
        q = np.asarray(q, float)
        self.data.ctrl[self._servo] = q[self._servo_col]
        if self.ideal:
            st = self.stance_of(q) if down is None else np.asarray(down, bool)
            n = max(int(st.sum()), 1)
            press = self.layout.weight_n / n - self._leg_weight  # the leg's own weight presses too
            self.data.ctrl[self._press] = np.where(st, -press, LIFT_FORCE_N)

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    def sensors(self) -> np.ndarray:
        return self.data.sensordata.copy()

    def joint_positions(self) -> np.ndarray:
        """The joints' angles (J,) rad in joint_names order: what the servos report."""
        if not hasattr(self, "_qadr"):
            m = self.model
            self._qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
                                   for n in self.joint_names], int)
        return self.data.qpos[self._qadr].copy()

    def foot_positions(self) -> np.ndarray:
        """World foot positions (legs, 2) m, in the robot's leg order."""
        ids = [self.model.geom(n).id for n in self.layout.foot_geoms]
        return self.data.geom_xpos[ids, :2].copy()

    def segment_ends(self) -> np.ndarray:
        """World segment end points (segments, 2, 2) m, head end first, head to tail."""
        parts = self.rows.split(self.sensors())
        mid, ax = parts["seg_pos"][0, :, :2], parts["seg_x"][0, :, :2]
        ax = ax / np.maximum(np.linalg.norm(ax, axis=-1, keepdims=True), 1e-12)
        half = 0.5 * self.robot.segment_length * ax
        return np.stack([mid + half, mid - half], 1)

"""Joint set-points played through the MuJoCo world, measured per cycle as a lab person would.

`rollout(robot, traj)` places the robot at the trajectory's first set-point, lets it settle for
`settle_s` holding it, takes that pose as the start frame, then plays the set-points (linear between
them; the ideal mode's stance changes at the set-point, at once) with 1 ms physics steps. Per cycle
(the trajectory's `cycle_start_s`): the displacement in the body frame at the cycle's start (BL, rad;
as the evaluation measures it; the run's mean cycle is in the start frame, as simulate.py's), the
largest segment tilt, the share of time a lifted foot (its
set-point past half its swing) carries more than LOADED_SHARE of the weight, the mean load the lifted
feet carry, the share of time the belly touches the ground, the mean slip speed of the loaded feet,
the share of servo-time at the stall torque, and how far the stance feet's loads are from the
planner's load models (equal shares; static force and moment balance), as half the summed absolute
difference of the shares of the weight. A cycle is `tipped` when a segment tilts more than TIP_DEG
or the belly carries load.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from contact_planner.core import se2
from contact_planner.core.displacement import Displacement
from contact_planner.core.robot import RobotModel
from contact_planner.execution.trajectory import JointTrajectoryArray
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.model.loads import balanced_loads, centre_of_mass
from contact_planner.model.simulate import shape_and_stance
from contact_planner.physics.world import MujocoWorld, planar_pose, tilt

TIP_DEG = 5.0  # a cycle whose largest segment tilt exceeds this is tipped
LOADED_SHARE = 0.02  # a foot carrying more than this share of the weight is loaded
BELLY_SHARE = 0.01  # belly contact: more than this share of the weight on a segment's underside
SATURATED = 0.98  # an actuator at this fraction of its stall torque or more is saturated
DEFAULT_SETTLE_S = 0.5
RECORD_EVERY = 5  # sensor rows kept every 5 physics steps (5 ms)


@dataclass(frozen=True)
class CycleMetrics:
    """What one cycle did in the physics world (see the module docstring)."""

    displacement: Displacement
    max_tilt_deg: float
    lifted_loaded_share: float  # of the cycle's time
    lifted_load_mean: float  # share of the weight, mean over the cycle
    belly_contact_share: float  # of the cycle's time
    slip_mm_s: float  # mean horizontal speed of the loaded feet
    saturation_share: float  # of servo-time
    load_error_equal: float  # share of the weight
    load_error_static: float
    tipped: bool

    def to_dict(self) -> dict:
        d = asdict(self)
        d["displacement"] = self.displacement.to_dict()
        return d


@dataclass
class PhysicsRun:
    """A rollout: per-cycle metrics, the mean cycle in the start frame and the planar track (t, x, y, theta)."""

    cycles: list[CycleMetrics]
    per_cycle: Displacement
    track: np.ndarray
    ideal: bool
    wall_s: float
    physics_steps: int
    info: dict = field(default_factory=dict)

    @property
    def tipped(self) -> bool:
        return any(c.tipped for c in self.cycles)

    @property
    def max_tilt_deg(self) -> float:
        return max(c.max_tilt_deg for c in self.cycles)

    def to_dict(self) -> dict:
        return {"engine": "mujoco-ideal" if self.ideal else "mujoco", "per_cycle": self.per_cycle.to_dict(),
                "cycles": [c.to_dict() for c in self.cycles], "tipped": self.tipped,
                "max_tilt_deg": self.max_tilt_deg, "wall_s": self.wall_s, "physics_steps": self.physics_steps,
                "real_time_factor": self.info.get("real_time_factor")}


def _interp_columns(t: np.ndarray, tp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """fp (T, J) sampled at tp, linearly at times t: (n, J)."""
    return np.stack([np.interp(t, tp, fp[:, j]) for j in range(fp.shape[1])], -1)


def rollout(robot: RobotModel, traj: JointTrajectoryArray, ideal: bool = False,
            settle_s: float = DEFAULT_SETTLE_S, frames=None) -> PhysicsRun:
    """Play `traj` through the MuJoCo world of `robot` and measure each cycle.

    frames: optional callable(world) called every physics step whose time passes its `next_s`
    attribute (a video recorder); None records nothing.
    """
    world = MujocoWorld(robot, ideal)
    names = list(traj.joint_names)
    if sorted(names) != sorted(world.joint_names):
        raise ValueError(f"the trajectory's joints {names} are not the robot's {world.joint_names}")
    order = [names.index(n) for n in world.joint_names]
    q = np.asarray(traj.positions, float)[:, order]
    tp = np.asarray(traj.times, float)
    if len(tp) < 2 or np.any(np.diff(tp) <= 0) or not np.isfinite(q).all():
        raise ValueError("need increasing times and finite positions")
    legs_down = np.asarray(traj.legs_down, bool)
    dt = float(world.model.opt.timestep)
    t0 = time.perf_counter()
    world.reset(q[0], down=legs_down[0])
    n_settle = int(round(settle_s / dt))
    for _ in range(n_settle):
        world.step()
    n = int(math.ceil((tp[-1] - tp[0]) / dt))
    t = tp[0] + (np.arange(n) + 1) * dt
    qc = _interp_columns(t, tp, q)
    dc = legs_down[np.clip(np.searchsorted(tp, t, side="right") - 1, 0, len(tp) - 1)]
    start = world.sensors()
    rows = [start]
    joints = [world.joint_positions()]
    for k in range(n):
        world.command(qc[k], dc[k])
        world.step()
        if (k + 1) % RECORD_EVERY == 0 or k == n - 1:
            rows.append(world.sensors())
            joints.append(world.joint_positions())
        if frames is not None:
            frames(world)
    wall = time.perf_counter() - t0
    rec_t = np.concatenate([[tp[0]], t[RECORD_EVERY - 1 :: RECORD_EVERY]])
    if (n % RECORD_EVERY) != 0:
        rec_t = np.append(rec_t, t[-1])
    parts = world.rows.split(np.array(rows))
    pose = planar_pose(parts)
    local = se2.relative(pose[0], pose)
    q_rec = _interp_columns(rec_t, tp, q)
    cmd_down = legs_down[np.clip(np.searchsorted(tp, rec_t, side="right") - 1, 0, len(tp) - 1)]
    cycles = _cycle_metrics(robot, world, traj, rec_t, local, parts, q_rec, cmd_down)
    end = local[-1]
    mean = Displacement.from_pose(end[0], end[1], end[2], robot.body_length).scaled(1 / max(len(cycles), 1))
    sim_s = n * dt + n_settle * dt
    up = parts["seg_z"][:, robot.n_segments // 2, :2]  # the middle segment's up axis, as the capture sees it
    c, s = math.cos(pose[0, 2]), math.sin(pose[0, 2])  # in the start frame, as the track
    up_local = np.column_stack([c * up[:, 0] + s * up[:, 1], -s * up[:, 0] + c * up[:, 1]])
    return PhysicsRun(cycles=cycles, per_cycle=mean, track=np.column_stack([rec_t, local]), ideal=ideal,
                      wall_s=wall, physics_steps=n + n_settle,
                      info={"real_time_factor": sim_s / wall if wall > 0 else math.inf, "settle_s": settle_s,
                            "joint_names": list(world.joint_names), "joints": np.array(joints), "up": up_local})


def _cycle_metrics(robot: RobotModel, world: MujocoWorld, traj: JointTrajectoryArray, t: np.ndarray,
                   pose: np.ndarray, parts: dict[str, np.ndarray], q: np.ndarray,
                   cmd_down: np.ndarray) -> list[CycleMetrics]:
    w = world.layout.weight_n
    share = parts["foot_load"] / w  # (T, F)
    lifted = np.asarray(~world.stance_of(q), bool)  # commanded up (past half the swing)
    loaded = share > LOADED_SHARE
    lifted_loaded = np.asarray((lifted & loaded).any(1), dtype=bool)
    lifted_load = (share * lifted).sum(1)
    belly = np.asarray((parts["belly_load"] / w > BELLY_SHARE).any(1), dtype=bool)
    slip_speed = np.linalg.norm(parts["foot_vel"][..., :2], axis=-1)  # (T, F) m/s
    slip = np.where(loaded, slip_speed, np.nan)
    sat = np.abs(parts["actuator_force"]) >= SATURATED * robot.physics.stall_torque_nm
    tilt_deg = np.degrees(tilt(parts))
    # the planner's load models at the commanded shape and stance (stance: commanded down and loaded)
    r, _ = shape_and_stance(robot, world.joint_names, q)
    stance = cmd_down & ~lifted
    kin = foot_kinematics(robot, r)
    n_st = np.maximum(stance.sum(1, keepdims=True), 1)
    equal = stance / n_st
    static = np.where(stance, balanced_loads(kin.pos, stance, centre_of_mass(robot)), 0.0)
    meas = share * stance
    meas = meas / np.maximum(meas.sum(1, keepdims=True), 1e-12)  # shares of what the stance feet carry
    err_eq = 0.5 * np.abs(meas - equal).sum(1)
    err_st = 0.5 * np.abs(meas - static).sum(1)
    bounds = np.asarray(traj.cycle_start_s, float)
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        sel = (t >= a) & (t <= b)
        pa, pb = (Displacement.from_pose(float(np.interp(x, t, pose[:, 0])), float(np.interp(x, t, pose[:, 1])),
                                         float(np.interp(x, t, pose[:, 2])), robot.body_length) for x in (a, b))
        d = pa.inverse().compose(pb)  # in the body frame at the cycle's start, as the evaluation measures
        max_tilt = float(tilt_deg[sel].max())
        belly_share = float(belly[sel].mean())
        slip_sel = slip[sel]
        out.append(CycleMetrics(
            displacement=d, max_tilt_deg=max_tilt, lifted_loaded_share=float(lifted_loaded[sel].mean()),
            lifted_load_mean=float(lifted_load[sel].mean()), belly_contact_share=belly_share,
            slip_mm_s=float(np.nanmean(slip_sel) * 1e3) if np.isfinite(slip_sel).any() else 0.0,
            saturation_share=float(sat[sel].mean()), load_error_equal=float(err_eq[sel].mean()),
            load_error_static=float(err_st[sel].mean()), tipped=bool(max_tilt > TIP_DEG or belly_share > 0),
        ))
    return out

"""`contact-planner identify RUN...`: the robot model's free parameters fitted to recorded runs (ROS-agnostic).

The model is the quasi-static simulator (simulate.set_point_steps: the full Coulomb balance at every
instant, integrated on SE(2)) under the robot YAML's load model (`load: static`, the hexapod's: the force and
moment balance of the weight about the centre of mass; `equal`: W/n) driven by the joint angles the driver
READ (the record's joint_states, not the planned set-points): the body joints give the shape, a leg is in
stance while its angle is nearer its stance angle than its swing angle. Its per-cycle displacement (the body
frame at each cycle's start, cut at the record's cycle times, as the evaluation cuts the capture) is fitted
to the measured one (the record re-evaluated with the evaluation core) by least squares
(scipy.optimize.least_squares; residuals dx, dy in BL and dtheta in rad, weight ROTATION_WEIGHT).

The parameter set (PARAMETERS), and why the other candidates are not in it:
- `mu_ratio` = friction.mu_across / mu_along (the anisotropy; mu_along stays): the along/across
  balance decides how much of the body's bending becomes forward against lateral travel, and
  forward, lateral and turning gaits weigh it differently, so gaits in several directions determine it.
- `leg_length_m` = body.leg_length_m (the feet's effective reach from the segment axis): the lever of
  the feet about the segments; it scales the turning and the lateral travel.
- `com_offset_m` = body.com_offset_m (the centre of mass along the body, m towards the head; static loads
  only): where the static loads balance the weight, so which feet carry it and how a gait turns. A heavier
  head loads the front feet, and under static loads that turns the lateral and diagonal gaits, which friction
  and reach cannot express. Measured on the MuJoCo world of config/worlds/hexapod_lab.yaml (head 30 %
  heavier; the probe set, 2026-12-18): fitted 1.15 cm (the world's own centre of mass is 0.84 cm ahead), and
  the held-out errors of the lateral pair and the 135 deg gait fall from 72 % and 92 % to 24 % and 32 %
  (mu_ratio and the reach alone under equal loads: 73 % and 86 %). MuJoCo's foot loads are closest to the
  static ones about 0.84 cm (their mean L1 distance 0.08-0.12 of the weight, 0.10-0.13 about the origin,
  0.16-0.21 from equal shares). Why a point on the body axis and not per-segment weights (the centre of
  mass following the head as the body bends): both fit alike (the best residual rms 0.019 and 0.017, head
  weight 1.4-1.5 against 1.3; held out 43/24/32 % and 18/36/47 %), and a point needs no segment model
  and serves any robot YAML.
  The residual in it has narrow valleys beside wide ones (at the start's friction and reach, the lab
  probes: rms 0.07 at 1 cm, 0.09-0.10 at 0.5 and 1.5 cm, 0.13 at 0): the fit scans it (COM_SCAN values over
  +-COM_BOUND_BL) and fits locally from the lowest local minima (SCAN_STARTS). Two gaits can leave it
  ambiguous (a synthetic lateral and forward pair did); the probe set has three directions. The scan is at
  the start's friction and reach, so three gaits can still leave the fit in a wrong valley: on synthetic runs
  of the hexapod's 4-switch lateral pair executed B A A B (its mirror gait first) with the forward and turn
  gaits (truth mu_ratio 1.8, reach 38 mm, centre of mass 12 mm), the fit ends at 1.44, 38.7 mm and 0.9 mm,
  its 99 % intervals missing the truth, with a residual rms of 0.0051 against 0.0012 at the truth; the same
  runs with the pair A B B A are fitted within their intervals (2026-12-25). A scan over friction beside the
  centre of mass (5 x 25 values) would cost about 6 s a fit more and is not done; the planner orders a pair's
  mirror gaits the same way every time (planner.PAIR_TIE_RTOL), so the probe set is fitted as tested. A fitted
  rms well above the capture's noise is the sign of such a valley.
- not `mu_along` / `mu_across` alone: with Coulomb friction the quasi-static balance is homogeneous in
  the coefficients (scaling both scales every force alike), so only their ratio moves the robot:
  asked for, they are refused as not identifiable;
- not a load-model blend (equal <-> static): fitted beside the centre of mass on the lab probes it stays
  at 0.95-1.0 (static) and the held-out errors do not fall;
- not the stability margin: a planning constraint (a request field), not part of the model of how a
  given gait moves; displacements of executed gaits cannot determine it;
- not a servo lag: the input is the joint angles the driver read, which already carry the servos' lag,
  and the quasi-static model ignores time (only the path moves the body): a lag is seen only as a
  shift of the cycle boundaries, to which periodic cycles are insensitive (a rank-deficient fit);
- not a displacement scale (an efficiency for what inertia loses at the 4 s cycle, docs/physics.md), a
  rotation scale, or the angle at which a lifted foot leaves the ground: measured on the lab probes beside
  the three above, none lowers the held-out errors (scale 0.96: forward 6 43 % -> 48 %; translation and
  rotation scales 0.93, 1.19: 30 %, 24 %, 55 % for forward 6, the lateral pair, 135 deg against 43 %, 24 %,
  32 %; the lift angle at 0.1-0.9 of the swing: within 3 points), so they are not parameters here.

Each value comes with a confidence interval from the Jacobian at the solution (covariance
s^2 (J^T J)^-1, s^2 the residual variance; Student t quantile at `level`). Refused with
IdentificationError (a clear message): no runs, a run of another robot, an unknown or
non-identifiable parameter name, the centre of mass under `load: equal`, too few usable cycles
(invalid, tipped, or none), and a rank-deficient Jacobian (the gaits do not determine the
parameters). The output is a copy of the robot YAML with the fitted values written into their keys
(inserted into their block where the YAML lacks one: put_yaml_value) and a note of the runs it was
fitted on.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from contact_planner.core.displacement import Displacement
from contact_planner.core.robot import (
    LegJoint,
    RobotModel,
    joint_specs,
    load_robot,
    resolve_robot_path,
    robot_from_dict,
)
from contact_planner.core.se2 import compose_track, exp_steps
from contact_planner.execution.run_record import (
    RunRecord,
    evaluate_record,
    list_runs,
    read_run,
    record_from_tracks,
    report_dict,
)
from contact_planner.model.simulate import body_velocity_many, shape_and_stance

ROTATION_WEIGHT = 1.0  # residual weight of dtheta (rad) against dx, dy (BL)
SUBSTEPS = 2  # quasi-static steps per interval between two joint readings
MIN_DOF = 3  # residuals beyond the parameter count a fit needs
MIN_CYCLES = 2  # usable cycles a fit needs at least
DIFF_STEP = 1e-3  # finite-difference step of the Jacobian, in typical sizes (Parameter.typical)
RANK_TOL = 1e-6  # smallest singular value of the scaled Jacobian relative to the largest
HOLD_S = 0.5  # joint readings that start or stop this close to the run's start or end are held to it (s)


class IdentificationError(ValueError):
    """The runs cannot determine the asked parameters (the message says why)."""


@dataclass(frozen=True)
class Parameter:
    """A free model parameter: how to read and set it on a RobotModel, its bounds, typical size and YAML key.

    bounds(robot) -> (lo, hi); typical(robot, value) -> the size a relative change is measured against (the
    optimizer's scale and the rank test's); scan(robot) -> start values tried before the fit (the residual
    at each, the others at their start; None: start at the robot's value)."""

    name: str
    doc: str
    unit: str
    get: Callable[[RobotModel], float]
    set: Callable[[RobotModel, float], RobotModel]
    bounds: Callable[[RobotModel], tuple[float, float]]
    yaml_keys: Callable[[RobotModel, float], dict[str, float]]
    typical: Callable[[RobotModel, float], float] = lambda r, v: abs(v)
    scan: Callable[[RobotModel], np.ndarray] | None = None
    needs_static: bool = False  # identifiable only under static loads (the robot YAML's load: static)


def _friction_keys(robot: RobotModel, ratio: float) -> dict[str, float]:
    c = "mu" if robot.friction.model == "coulomb" else "c"
    return {f"friction.{c}_across": robot.friction.along * ratio}


COM_BOUND_BL = 0.2  # the fitted centre of mass stays within +-COM_BOUND_BL body lengths of the body origin
COM_SCAN = 25  # start values scanned over those bounds (hexapod: every 5 mm)
SCAN_STARTS = 3  # local fits from the lowest local minima of a scan (scan_starts)
START_NFEV = 12  # steps of the local fit from each start before the lowest is fitted to convergence
COM_TYPICAL_BL = 0.1  # the size a change of the centre of mass is measured against (BL)

PARAMETERS: dict[str, Parameter] = {
    "mu_ratio": Parameter(
        "mu_ratio", "friction anisotropy mu_across / mu_along (mu_along kept)", "",
        get=lambda r: r.friction.across / r.friction.along,
        set=lambda r, v: replace(r, friction=replace(r.friction, across=r.friction.along * v)),
        bounds=lambda r: (0.05, 20.0), yaml_keys=_friction_keys),
    "leg_length_m": Parameter(
        "leg_length_m", "the feet's effective reach from the segment axis (body.leg_length_m)", "m",
        get=lambda r: r.leg_length, set=lambda r, v: replace(r, leg_length=v), bounds=lambda r: (0.002, 0.2),
        yaml_keys=lambda r, v: {"body.leg_length_m": v}),
    "com_offset_m": Parameter(
        "com_offset_m", "the centre of mass's offset along the body towards the head (body.com_offset_m), "
                        "where the static loads balance the weight", "m",
        get=lambda r: r.com_offset_m, set=lambda r, v: replace(r, com_offset_m=v),
        bounds=lambda r: (-COM_BOUND_BL * r.body_length, COM_BOUND_BL * r.body_length),
        yaml_keys=lambda r, v: {"body.com_offset_m": v},
        typical=lambda r, v: COM_TYPICAL_BL * r.body_length,
        scan=lambda r: np.linspace(-COM_BOUND_BL, COM_BOUND_BL, COM_SCAN) * r.body_length, needs_static=True),
}
DEFAULT_PARAMETERS = ("mu_ratio", "leg_length_m", "com_offset_m")  # com_offset_m under static loads only
NOT_IDENTIFIABLE = {
    "mu_along": "with Coulomb friction the quasi-static balance is homogeneous in the coefficients: only "
                "their ratio moves the robot (fit mu_ratio)",
    "mu_across": "with Coulomb friction the quasi-static balance is homogeneous in the coefficients: only "
                 "their ratio moves the robot (fit mu_ratio)",
    "load_blend": "fitted beside com_offset_m on the lab world's probe runs, a blend of equal and static loads "
                  "stays near static (0.95) and the held-out gaits' errors do not fall: the load model is fitted "
                  "as the centre of mass under static loads (com_offset_m)",
    "stable_margin": "a planning constraint (a request field), not part of how a given gait moves: executed "
                     "displacements cannot determine it",
    "servo_lag_s": "the input is the joint angles the driver read, which carry the lag already, and the "
                   "quasi-static model ignores time: a lag only shifts the cycle boundaries",
}


@dataclass(frozen=True)
class FitModel:
    """What a fit fits: a simulator of recorded runs and its free parameters.

    simulate(robot, runs) -> per run (cycles (K, 3) dx, dy BL, dtheta rad in each cycle's start frame, extra
    residuals (n,) beside the cycles', e.g. joint tracking); prepare(robot, run, record) -> run with its
    `inputs` set (once per run, before the fit); diff_step: the Jacobian's finite-difference step in typical
    sizes (a rigid-body world needs a larger one than the quasi-static balance)."""

    name: str
    doc: str
    parameters: dict[str, Parameter]
    defaults: tuple[str, ...]
    not_identifiable: dict[str, str]
    simulate: Callable[[RobotModel, list[RunInput]], list[tuple[np.ndarray, np.ndarray]]]
    prepare: Callable[[RobotModel, RunInput, RunRecord], RunInput] | None = None
    simulate_many: Callable[[list[RobotModel], list[RunInput]], list[list[tuple[np.ndarray, np.ndarray]]]] | None \
        = None  # simulate of several robots at once (the same values, in fewer, larger solves); None: one by one
    diff_step: float = DIFF_STEP
    extra_effective: Callable[[RunInput, int], int] | None = None  # (run, extra residuals) -> how many of them
    # count as independent in the intervals (e.g. one per joint and cycle: readings 0.1 s apart are correlated)
    extra_name: str = ""  # what the extra residuals are, for the report (e.g. "joint rms rad")
    keeps: Callable[[RobotModel], dict[str, tuple[float, str]]] | None = None  # YAML keys (value, why) a
    # calibration writes where the YAML lacks them, so that the fit changes no other model

    def defaults_for(self, robot: RobotModel | None) -> list[str]:
        static = robot is None or robot.load_model == "static"
        return [n for n in self.defaults if static or not self.parameters[n].needs_static]


# ---------------------------------------------------------------------------- the model on read joints
def _leg_columns(robot: RobotModel, names: list[str]) -> list[tuple[int, int, float, float]]:
    legs = list(robot.leg_names)
    specs = {s.name: s for s in joint_specs(robot)}
    out = []
    for j, n in enumerate(names):
        s = specs.get(n)
        if isinstance(s, LegJoint):
            out.append((j, legs.index(s.leg), math.radians(s.stance_deg), math.radians(s.swing_deg)))
    return out


def read_shape_and_stance(robot: RobotModel, names: list[str], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shapes (N, 2) and stance (N, legs) of read joint angles (N, J) rad: a leg is down while its angle is
    nearer its stance angle than its swing angle (a reading never sits exactly on the set-point)."""
    r, _ = shape_and_stance(robot, names, q)
    down = np.ones((len(q), len(robot.legs)), bool)
    for j, leg, st, sw in _leg_columns(robot, names):
        down[:, leg] = np.abs(q[:, j] - st) <= 0.5 * abs(sw - st)
    return r, down


@dataclass
class RunInput:
    """What the fit uses of one record: read joints, cycle edges, the measured cycles it keeps."""

    name: str
    t: np.ndarray  # (N,) s, joint readings (driver clock)
    r: np.ndarray  # (N, 2) shapes
    down: np.ndarray  # (N, legs)
    edges: np.ndarray  # (K + 1,) absolute s
    measured: np.ndarray  # (K, 3) dx, dy (BL), dtheta (rad)
    use: np.ndarray  # (K,) bool: valid, not tipped, inside the readings
    excluded: list[str] = field(default_factory=list)  # why cycles were left out
    predicted: np.ndarray | None = None  # (K, 3) the planner's prediction
    joint_names: list[str] = field(default_factory=list)
    q: np.ndarray | None = None  # (N, J) rad, the read joints at t (joint_names order)
    start_s: float = 0.0  # the driver's start (absolute s): trajectory time 0
    inputs: Any = None  # what a FitModel prepares once per run (FitModel.prepare), e.g. the driven set-points

    @property
    def cycles(self) -> int:
        return int(self.use.sum())


def run_input(robot: RobotModel, rec: RunRecord, keep_tipped: bool = False) -> RunInput:
    """A record prepared for the fit (re-evaluated with the evaluation core)."""
    name = rec.path.name if rec.path is not None else (rec.label or rec.gait_id)
    if rec.robot != robot.name:
        raise IdentificationError(f"run {name} is of robot {rec.robot!r}, the model is {robot.name!r}")
    known = {s.name for s in joint_specs(robot)}
    if not rec.joint_names or set(rec.joint_names) - known:
        extra = sorted(set(rec.joint_names) - known)
        raise IdentificationError(f"run {name}: its joint states name joints the robot {robot.name!r} does not "
                                  f"have ({', '.join(extra[:4]) or 'none recorded'})")
    reports = [report_dict(c) for c in evaluate_record(rec)]
    k = len(rec.cycle_start_s) - 1
    meas = np.full((k, 3), np.nan)
    use = np.zeros(k, bool)
    why = []
    start = rec.start_s
    edges = start + np.asarray(rec.cycle_start_s, float)
    t = np.asarray(rec.joint_t, float)
    q = np.asarray(rec.joint_q, float)
    if len(t) >= 2:  # readings that begin (end) within HOLD_S of the run: the first (last) one held there
        if edges[0] < t[0] <= edges[0] + HOLD_S:
            t, q = np.concatenate([[edges[0]], t]), np.concatenate([q[:1], q])
        if edges[-1] - HOLD_S <= t[-1] < edges[-1]:
            t, q = np.concatenate([t, [edges[-1]]]), np.concatenate([q, q[-1:]])
    for c in reports:
        i = int(c["index"])
        if not c["valid"]:
            why.append(f"cycle {i + 1} invalid ({c['reason']})")
            continue
        if c["tipped"] and not keep_tipped:
            why.append(f"cycle {i + 1} tipped ({math.degrees(c['max_tilt_rad']):.1f} deg)")
            continue
        if not (len(t) >= 2 and t[0] <= edges[i] and t[-1] >= edges[i + 1]):
            why.append(f"cycle {i + 1} outside the joint readings")
            continue
        meas[i] = (c["dx_bl"], c["dy_bl"], c["dtheta_rad"])
        use[i] = True
    missing = k - len(reports)
    if missing > 0:
        why.append(f"{missing} cycles not evaluated (the run ended early)")
    r, down = read_shape_and_stance(robot, rec.joint_names, q) if len(q) else (np.zeros((0, 2)),
                                                                                np.zeros((0, len(robot.legs)), bool))
    pred = np.asarray(rec.predicted, float).reshape(-1, 3)
    return RunInput(name, t, r, down, edges, meas, use, why, pred if len(pred) == k else None,
                    joint_names=list(rec.joint_names), q=q, start_s=float(start))


def _interval_points(r: np.ndarray, down: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Midpoints, shape steps and stance of SUBSTEPS steps per interval between readings (as
    simulate.set_point_steps), and which steps move the shape (a still shape moves nothing)."""
    interval_down = down[:-1] & down[1:]
    u = (np.arange(SUBSTEPS) + 0.5) / SUBSTEPS
    r0, r1 = r[:-1], r[1:]
    mid = (r0[:, None] + u[None, :, None] * (r1 - r0)[:, None]).reshape(-1, 2)
    vel = np.broadcast_to((r1 - r0)[:, None] / SUBSTEPS, (len(r0), SUBSTEPS, 2)).reshape(-1, 2)
    stance = np.broadcast_to(interval_down[:, None], (len(r0), SUBSTEPS, down.shape[1])).reshape(-1, down.shape[1])
    return mid, vel, stance, np.abs(vel).sum(1) > 0


def model_tracks(robot: RobotModel, shapes: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """The model's planar pose (N, 3) x, y (m), theta (rad) at each reading, for several runs' (shapes r,
    stance down) at once (one batch of body-velocity solves under the robot's load model, static loads about
    its centre of mass or equal shares; steps whose shape is still are zero)."""
    return model_tracks_many([robot], shapes)[0]


def model_tracks_many(robots: list[RobotModel], shapes: list[tuple[np.ndarray, np.ndarray]]) -> list[list[np.ndarray]]:
    """model_tracks of several robots (one robot's parameters varied: the same load model) in one batch of solves
    (simulate.body_velocity_many: each robot's tracks are the ones model_tracks gives it)."""
    parts = [_interval_points(r, d) for r, d in shapes]
    mid = np.concatenate([p[0][p[3]] for p in parts])
    vel = np.concatenate([p[1][p[3]] for p in parts])
    st = np.concatenate([p[2][p[3]] for p in parts])
    loads = {rb.load_model for rb in robots}
    if len(loads) > 1:
        return [model_tracks(rb, shapes) for rb in robots]
    xis = (body_velocity_many(robots, mid, vel, st, loads=loads.pop()) if len(mid) and robots
           else [np.zeros((0, 3)) for _ in robots])
    out = []
    for xi_all in xis:
        tracks, o = [], 0
        for mid_k, _v, _s, moving in parts:
            xi = np.zeros((len(mid_k), 3))
            n = int(moving.sum())
            xi[moving] = xi_all[o:o + n]
            o += n
            tracks.append(compose_track(exp_steps(xi, np.ones(len(xi))))[::SUBSTEPS])
        out.append(tracks)
    return out


def model_track(robot: RobotModel, r: np.ndarray, down: np.ndarray) -> np.ndarray:
    """The model's planar pose (N, 3) at each joint reading of one run (model_tracks)."""
    return model_tracks(robot, [(r, down)])[0]


def cycles_of_track(robot: RobotModel, run: RunInput, pose: np.ndarray) -> np.ndarray:
    """Displacement (K, 3) of each cycle of `run` on the pose track (BL, BL, rad; cycle-start body frame),
    the track interpolated at the cycle times as the evaluation interpolates the capture."""
    pe = np.stack([np.interp(run.edges, run.t, pose[:, k]) for k in range(3)], -1)
    out = np.empty((len(run.edges) - 1, 3))
    for i in range(len(out)):
        a = Displacement.from_pose(pe[i, 0], pe[i, 1], pe[i, 2], robot.body_length)
        b = Displacement.from_pose(pe[i + 1, 0], pe[i + 1, 1], pe[i + 1, 2], robot.body_length)
        d = a.inverse().compose(b)
        out[i] = (d.dx_bl, d.dy_bl, d.dtheta_rad)
    return out


def simulate_cycles(robot: RobotModel, run: RunInput) -> np.ndarray:
    """The model's displacement (K, 3) of each cycle of `run` (BL, BL, rad; cycle-start body frame)."""
    return cycles_of_track(robot, run, model_track(robot, run.r, run.down))


def simulate_runs(robot: RobotModel, runs: list[RunInput]) -> list[np.ndarray]:
    """simulate_cycles of several runs in one batch."""
    tracks = model_tracks(robot, [(r.r, r.down) for r in runs])
    return [cycles_of_track(robot, r, p) for r, p in zip(runs, tracks, strict=True)]


def simulate_runs_many(robots: list[RobotModel], runs: list[RunInput]) -> list[list[np.ndarray]]:
    """simulate_runs of several robots (one robot's parameters varied) in one batch: per robot, its runs' cycles."""
    tracks = model_tracks_many(robots, [(r.r, r.down) for r in runs])
    return [[cycles_of_track(rb, r, p) for r, p in zip(runs, ts, strict=True)] for rb, ts in zip(robots, tracks,
                                                                                                  strict=True)]


def _world_keeps(robot: RobotModel) -> dict[str, tuple[float, str]]:
    """The MuJoCo world reads its foot reach and friction from body.leg_length_m and friction: where the YAML's
    physics: section does not pin them, a quasi-static calibration (effective values) would move the world."""
    why = "the world's own, kept: the quasi-static fit's values are effective ones"
    out = {"physics.foot_reach_m": (robot.leg_length, why)}
    out["physics.mu"] = (0.5 * (robot.friction.along + robot.friction.across), why)
    return out


QUASI_STATIC = FitModel(
    "quasi-static", "the quasi-static simulator driven by the read joints (the planner's model)", PARAMETERS,
    DEFAULT_PARAMETERS, NOT_IDENTIFIABLE,
    simulate=lambda robot, runs: [(c, np.zeros(0)) for c in simulate_runs(robot, runs)], keeps=_world_keeps,
    simulate_many=lambda robots, runs: [[(c, np.zeros(0)) for c in cs] for cs in simulate_runs_many(robots, runs)])


def mean_error(pred: np.ndarray, meas: np.ndarray) -> float:
    """|mean predicted - mean measured| / |mean measured| of the cycle (dx, dy BL and ROTATION_WEIGHT dtheta
    rad: a turning gait's error is its rotation's)."""
    w = np.array([1.0, 1.0, ROTATION_WEIGHT])
    mp, mm = np.nanmean(pred, 0) * w, np.nanmean(meas, 0) * w
    return float(np.linalg.norm(mp - mm) / max(float(np.linalg.norm(mm)), 1e-9))


def synthetic_record(truth: RobotModel, ex, label: str, pose_noise_m: float = 0.0, seed: int = 0,
                     joint_rate_hz: float = 10.0) -> RunRecord:
    """A run record of the execution `ex` (execution.Execution) on a quasi-static robot `truth` (known,
    perturbed parameters): the set-points read at joint_rate_hz stand for the driver's readings, the model
    driven by them gives the capture's track (plus noise). For tests and demonstrations of the fit."""
    tr = ex.trajectory
    end = float(ex.cycle_start_s[-1])
    jt = np.arange(0.0, end + 0.5, 1.0 / joint_rate_hz)  # record_from_tracks's reading times
    jq = np.stack([np.interp(jt, tr.times, tr.positions[:, j]) for j in range(tr.positions.shape[1])], -1)
    r, down = read_shape_and_stance(truth, list(tr.joint_names), jq)
    track = np.column_stack([jt, model_track(truth, r, down)])
    pred = [[p[k] for k in ("dx_bl", "dy_bl", "dtheta_rad")] for p in ex.predicted]
    return record_from_tracks(ex.robot, label, ex.cycle_start_s, list(tr.joint_names), tr.times, tr.positions, jt,
                              jq, track, predicted=pred, pose_noise_m=pose_noise_m, seed=seed,
                              joint_rate_hz=joint_rate_hz, gait_json=ex.gait_json())


# ---------------------------------------------------------------------------- the fit
@dataclass
class FitResult:
    robot: RobotModel  # with the fitted values
    names: list[str]
    values: np.ndarray
    start: np.ndarray
    stderr: np.ndarray
    interval: np.ndarray  # (P, 2) at `level`
    level: float
    residual_rms: float
    per_run: list[dict[str, Any]]
    held_out: list[dict[str, Any]]
    singular_values: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    model: FitModel = QUASI_STATIC

    def to_dict(self) -> dict[str, Any]:
        ps = self.model.parameters
        return {"model": self.model.name,
                "parameters": {n: {"value": float(v), "start": float(s), "stderr": float(e),
                                   "interval": [float(a), float(b)], "unit": ps[n].unit, "doc": ps[n].doc}
                               for n, v, s, e, (a, b) in zip(self.names, self.values, self.start, self.stderr,
                                                             self.interval, strict=True)},
                "level": self.level, "residual_rms": self.residual_rms, "runs": self.per_run,
                "held_out": self.held_out, "singular_values": [float(x) for x in self.singular_values],
                **self.info}


def check_names(names: list[str] | None, robot: RobotModel | None = None, model: FitModel = QUASI_STATIC) -> list[str]:
    """The parameter names to fit (default the model's defaults, those of static loads only where the robot's
    load model is static); unknown or non-identifiable ones refused."""
    static = robot is None or robot.load_model == "static"
    names = list(model.defaults_for(robot) if not names else names)
    ps = model.parameters
    for n in names:
        if n in ps and ps[n].needs_static and not static:
            raise IdentificationError(f"parameter {n!r} moves only static loads, and the robot YAML says load: "
                                      f"{robot.load_model if robot else '?'} (equal shares): set load: static to "
                                      f"fit it")
        if n in model.not_identifiable:
            raise IdentificationError(f"parameter {n!r} is not identifiable from runs by the {model.name} model: "
                                      f"{model.not_identifiable[n]}")
        if n not in ps:
            raise IdentificationError(f"unknown parameter {n!r} of the {model.name} model (known: {', '.join(ps)}; "
                                      f"not fitted: {', '.join(model.not_identifiable)})")
    if len(set(names)) != len(names):
        raise IdentificationError(f"a parameter is named twice in {names}")
    return names


@dataclass
class _Problem:
    """One fit's fixed parts: the model, the robot it starts from, the names fitted, the runs; residuals memoised
    by parameter values (least_squares asks for the same point more than once; a rollout is not cheap)."""

    model: FitModel
    robot: RobotModel
    names: list[str]
    runs: list[RunInput]
    memo: dict[tuple[float, ...], np.ndarray] = field(default_factory=dict)

    def apply(self, x: np.ndarray) -> RobotModel:
        robot = self.robot
        for n, v in zip(self.names, x, strict=True):
            robot = self.model.parameters[n].set(robot, float(v))
        return robot

    extra_rows: list[int] = field(default_factory=list)  # per run: how many extra residuals follow its cycles'

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Per run: its used cycles' (dx, dy, ROTATION_WEIGHT dtheta) errors, then the model's extra residuals."""
        return self.residuals_many([x])[0]

    def residuals_many(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        """residuals of several parameter values, those not memoised simulated together (FitModel.simulate_many,
        where the model has it: the same values as one at a time)."""
        keys = [tuple(float(v) for v in x) for x in xs]
        todo = list(dict.fromkeys(k for k in keys if k not in self.memo))
        if len(todo) > 1 and self.model.simulate_many is not None:
            every = self.model.simulate_many([self.apply(np.array(k)) for k in todo], self.runs)
        else:
            every = [self.model.simulate(self.apply(np.array(k)), self.runs) for k in todo]
        w = np.array([1.0, 1.0, ROTATION_WEIGHT])
        for k, sims in zip(todo, every, strict=True):
            self.extra_rows = [len(extra) for _c, extra in sims]
            self.memo[k] = np.concatenate([np.concatenate([((c - r.measured)[r.use] * w).ravel(), extra])
                                           for (c, extra), r in zip(sims, self.runs, strict=True)])
        return [self.memo[k] for k in keys]

    def is_cycle_row(self) -> np.ndarray:
        """(m,) True for the cycles' rows, False for the extra ones (after a residuals call)."""
        return np.concatenate([np.r_[np.ones(3 * r.cycles, bool), np.zeros(n, bool)]
                               for r, n in zip(self.runs, self.extra_rows, strict=True)])

    def row_weights(self) -> np.ndarray:
        """(m,) the weight of each row in the intervals: 1 for a cycle's; sqrt(effective / rows) for a run's extra
        rows, so that they count as FitModel.extra_effective independent residuals."""
        parts = []
        for r, n in zip(self.runs, self.extra_rows, strict=True):
            eff = self.model.extra_effective(r, n) if self.model.extra_effective is not None and n else n
            parts.append(np.r_[np.ones(3 * r.cycles), np.full(n, math.sqrt(eff / n) if n else 1.0)])
        return np.concatenate(parts) if parts else np.zeros(0)

    def rms(self, x: np.ndarray) -> float:
        """RMS of the cycles' residuals (BL, rad): the extra ones are reported apart (extra_rms)."""
        f = self.residuals(x)
        return math.sqrt(float(np.mean(f[self.is_cycle_row()] ** 2)))

    def extra_rms(self, x: np.ndarray) -> float:
        f = self.residuals(x)
        extra = f[~self.is_cycle_row()]
        return math.sqrt(float(np.mean(extra ** 2))) if len(extra) else math.nan

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = zip(*(self.model.parameters[n].bounds(self.robot) for n in self.names), strict=True)
        return np.array(lo, float), np.array(hi, float)

    def typical(self, x: np.ndarray) -> np.ndarray:
        """The size (P,) each parameter's relative change is measured against (Parameter.typical), never 0."""
        return np.array([max(self.model.parameters[n].typical(self.robot, float(v)), 1e-12)
                         for n, v in zip(self.names, x, strict=True)])

    def start(self) -> np.ndarray:
        lo, hi = self.bounds()
        return _inside(np.array([self.model.parameters[n].get(self.robot) for n in self.names]), lo, hi)

    def without(self, i: int) -> _Problem:
        return _Problem(self.model, self.robot, self.names, [r for j, r in enumerate(self.runs) if j != i])


def _inside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    pad = 1e-4 * (hi - lo)
    return np.clip(x, lo + pad, hi - pad)


def scan_starts(pb: _Problem, x0: np.ndarray) -> tuple[list[np.ndarray], list]:
    """The starts of the fit: for the scanned parameter (Parameter.scan; at most one), x0 with it set to each
    local minimum of the residual over its scan (the others at x0), the SCAN_STARTS lowest first; [x0] when
    none is scanned. The static-load residual in the centre of mass has narrow valleys beside wide ones, and
    a local fit from the robot's value lands in the nearest. Returns (starts, (name, value, rms) scanned)."""
    seen: list = []
    for i, n in enumerate(pb.names):
        grid = pb.model.parameters[n].scan
        if grid is None:
            continue
        vals = np.asarray(grid(pb.robot), float)
        trials = []
        for v in vals:
            trial = x0.copy()
            trial[i] = v
            trials.append(trial)
        pb.residuals_many(trials)  # the scan in one batch
        rms = []
        for v, trial in zip(vals, trials, strict=True):
            rms.append(pb.rms(trial))
            seen.append((n, float(v), rms[-1]))
        e = np.concatenate([[math.inf], rms, [math.inf]])
        minima = [k for k in range(len(vals)) if e[k + 1] <= e[k] and e[k + 1] <= e[k + 2]]
        starts = []
        for k in sorted(minima, key=lambda k: rms[k])[:SCAN_STARTS]:
            x = x0.copy()
            x[i] = vals[k]
            starts.append(x)
        return starts, seen
    return [x0], seen


def _fit(pb: _Problem, level: float, start: np.ndarray | None = None) -> dict[str, Any]:
    from scipy.optimize import least_squares
    from scipy.stats import t as student

    lo, hi = pb.bounds()
    x0 = pb.start()
    starts, scanned = scan_starts(pb, x0) if start is None else ([start], [])
    scale = pb.typical(x0)
    step = pb.model.diff_step

    def differences(x: np.ndarray) -> np.ndarray:  # forward differences of diff_step typical sizes (inward at a bound)
        hs, es = [], []
        for i in range(len(x)):
            hs.append(step * scale[i] * (1.0 if x[i] + step * scale[i] <= hi[i] else -1.0))
            es.append(x.copy())
            es[-1][i] += hs[-1]
        f0, *fs = pb.residuals_many([x, *es])  # the columns in one batch
        out = np.empty((len(f0), len(x)))
        for i, (h, f) in enumerate(zip(hs, fs, strict=True)):
            out[:, i] = (f - f0) / h
        return out

    def local(x: np.ndarray, nfev: int):
        return least_squares(pb.residuals, _inside(x, lo, hi), jac=differences, bounds=(lo, hi), x_scale=scale,
                             xtol=1e-8, ftol=1e-10, max_nfev=nfev)

    sols = [local(x, START_NFEV) for x in starts] if len(starts) > 1 else []  # a few steps from each start,
    best = min(sols, key=lambda r: float(r.cost)).x if sols else starts[0]  # then the lowest to convergence
    sols.append(sol := local(best, 200))
    pb.residuals(sol.x)
    rw = pb.row_weights()  # the intervals' weights: extra rows count as their effective number
    jac = np.asarray(sol.jac, float) * rw[:, None]
    fun = np.asarray(sol.fun, float) * rw
    p = jac.shape[1]
    m = float(rw @ rw)  # the effective number of residuals
    scaled = jac * pb.typical(sol.x)[None, :]  # sensitivity to relative changes: comparable
    sv = np.linalg.svd(scaled, compute_uv=False) if len(jac) else np.zeros(p)
    dof = int(round(m)) - p
    s2 = float(fun @ fun) / dof if dof > 0 else math.nan
    return {"x": sol.x, "x0": x0, "jac": jac, "sv": sv, "s2": s2, "dof": dof, "nfev": len(pb.memo),
            "q": float(student.ppf(0.5 + level / 2, dof)) if dof > 0 else math.nan, "status": sol.message,
            "starts": [x.tolist() for x in starts], "scan": scanned}


def _check_rank(names: list[str], sv: np.ndarray, vt_jac: np.ndarray, sizes: np.ndarray) -> None:
    if not len(sv) or sv[0] <= 0:
        raise IdentificationError(f"the runs do not determine {', '.join(names)}: the cycles do not depend on them "
                                  f"(zero Jacobian)")
    if sv[-1] < RANK_TOL * sv[0]:
        _u, _s, vt = np.linalg.svd(vt_jac * np.abs(sizes)[None, :])
        combo = " + ".join(f"{c:+.2f} {n}" for c, n in zip(vt[-1], names, strict=True) if abs(c) > 0.05)
        raise IdentificationError(f"the runs do not determine {', '.join(names)} apart (rank-deficient Jacobian, "
                                  f"singular values {sv[-1]:.2e} of {sv[0]:.2e}): the relative change {combo} "
                                  f"leaves every cycle as it is; add runs in other directions or stances, or fit "
                                  f"fewer parameters")


def _usable(runs: list[RunInput], what: str) -> None:
    n = sum(r.cycles for r in runs)
    if n < MIN_CYCLES:
        why = "; ".join(f"{r.name}: {', '.join(r.excluded) or 'no cycles'}" for r in runs)
        raise IdentificationError(f"{what}: {n} usable cycles (valid, not tipped, with joint readings); at least "
                                  f"{MIN_CYCLES} needed ({why})")


def prepared_runs(robot: RobotModel, records: list[RunRecord], model: FitModel = QUASI_STATIC,
                  keep_tipped: bool = False) -> list[RunInput]:
    """The records as the model's fit inputs (run_input, then the model's own preparation)."""
    runs = [run_input(robot, r, keep_tipped) for r in records]
    if model.prepare is None:
        return runs
    return [model.prepare(robot, x, r) for x, r in zip(runs, records, strict=True)]


def identify(robot: RobotModel, records: list[RunRecord], names: list[str] | None = None,
             holdout: list[RunRecord] | None = None, level: float = 0.95, keep_tipped: bool = False,
             cross_validate: bool = True, model: FitModel = QUASI_STATIC) -> FitResult:
    """Fit `names` of `robot` to the records' measured cycles by `model`; held-out records are only predicted.

    Without explicit held-out records and with 2 or more runs, each run is left out once (fitted on the
    others, error on it) when `cross_validate`."""
    if not records:
        raise IdentificationError("no runs to fit (give one or more run record folders)")
    if not 0 < level < 1:
        raise IdentificationError(f"the confidence level must be in (0, 1), got {level}")
    names = check_names(names, robot, model)
    t0 = time.perf_counter()
    runs = prepared_runs(robot, records, model, keep_tipped)
    held = prepared_runs(robot, holdout or [], model, keep_tipped)
    _usable(runs, "too few cycles to fit")
    m = 3 * sum(r.cycles for r in runs)
    if m - len(names) < MIN_DOF:
        raise IdentificationError(f"too few cycles: {m // 3} usable cycles give {m} residuals for {len(names)} "
                                  f"parameters; at least {len(names) + MIN_DOF} residuals needed")
    pb = _Problem(model, robot, names, runs)
    f = _fit(pb, level)
    _check_rank(names, f["sv"], f["jac"], pb.typical(f["x"]))
    cov = f["s2"] * np.linalg.inv(f["jac"].T @ f["jac"])
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    iv = np.stack([f["x"] - f["q"] * se, f["x"] + f["q"] * se], -1)
    fitted = pb.apply(f["x"])
    per_run = [_run_report(model, robot, fitted, r) for r in runs]
    held_out = [{**_run_report(model, robot, fitted, r), "fitted_without": "explicit held-out run"} for r in held
                if r.cycles]
    evaluations = f["nfev"]
    if not held and cross_validate and len(runs) >= 2:
        for i, r in enumerate(runs):
            rest = pb.without(i)
            if not r.cycles or sum(x.cycles for x in rest.runs) * 3 - len(names) < MIN_DOF:
                continue
            fi = _fit(rest, level, start=f["x"])  # from the full fit: a few steps
            evaluations += fi["nfev"]
            held_out.append({**_run_report(model, robot, rest.apply(fi["x"]), r),
                             "fitted_without": "left out of the fit",
                             "values": {n: float(v) for n, v in zip(names, fi["x"], strict=True)}})
    return FitResult(robot=fitted, names=names, values=f["x"], start=f["x0"], stderr=se, interval=iv,
                     level=level, residual_rms=pb.rms(f["x"]), per_run=per_run, held_out=held_out,
                     singular_values=f["sv"], model=model,
                     info={"cycles": m // 3, "evaluations": int(evaluations), "time_s": time.perf_counter() - t0,
                           "optimizer": str(f["status"]),
                           **({"extra_rms": pb.extra_rms(f["x"]), "extra": model.extra_name}
                              if model.extra_name else {})})


def model_cycles(model: FitModel, robot: RobotModel, run: RunInput) -> np.ndarray:
    """The model's displacement (K, 3) of each cycle of one prepared run."""
    return model.simulate(robot, [run])[0][0]


def _run_report(model: FitModel, before: RobotModel, after: RobotModel, run: RunInput) -> dict[str, Any]:
    """Per run: cycles used, residual RMS and the mean cycle's relative error, before and after the fit."""
    pb, pa = model_cycles(model, before, run), model_cycles(model, after, run)
    u = run.use
    out: dict[str, Any] = {"run": run.name, "cycles": int(u.sum()), "excluded": run.excluded}
    if u.any():
        meas = run.measured[u]
        w = np.array([1.0, 1.0, ROTATION_WEIGHT])
        out.update({
            "measured_mean": meas.mean(0).tolist(), "model_mean_before": pb[u].mean(0).tolist(),
            "model_mean_after": pa[u].mean(0).tolist(),
            "rms_before": float(np.sqrt(np.mean(((pb[u] - meas) * w) ** 2))),
            "rms_after": float(np.sqrt(np.mean(((pa[u] - meas) * w) ** 2))),
            "error_before": mean_error(pb[u], meas), "error_after": mean_error(pa[u], meas)})
        if run.predicted is not None:
            out["planner_mean"] = run.predicted[u].mean(0).tolist()
            out["planner_error"] = mean_error(run.predicted[u], meas)
    return out


# ---------------------------------------------------------------------------- the calibrated YAML
_KEY = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*):(\s*)([^#\n]*?)(\s*(#.*)?)$")


def set_yaml_value(text: str, dotted: str, value: float) -> str:
    """The YAML text with the block-style scalar at `dotted` (e.g. friction.mu_across) set to value;
    comments and layout kept. KeyError when the key is not a block-style scalar of the text."""
    want = dotted.split(".")
    stack: list[tuple[int, str]] = []
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines):
        m = _KEY.match(line.rstrip("\n"))
        if not m or line.lstrip().startswith("#") or line.lstrip().startswith("-"):
            continue
        indent = len(m.group(1))
        while stack and stack[-1][0] >= indent:
            stack.pop()
        path = [k for _, k in stack] + [m.group(2)]
        if path == want and m.group(4).strip():
            end = "\n" if line.endswith("\n") else ""
            lines[i] = f"{m.group(1)}{m.group(2)}:{m.group(3) or ' '}{value:.6g}{m.group(5) or ''}{end}"
            return "".join(lines)
        if not m.group(4).strip():
            stack.append((indent, m.group(2)))
    raise KeyError(dotted)


def put_yaml_value(text: str, dotted: str, value: float, comment: str = "") -> str:
    """set_yaml_value, or where the key is missing, the key inserted as the first entry of its block-style parent
    mapping (at the indent of the parent's first entry), or a top-level parent the text lacks appended with it;
    KeyError when the parent is not a block of the text."""
    try:
        return set_yaml_value(text, dotted, value)
    except KeyError:
        pass
    *parent, leaf = dotted.split(".")
    stack: list[tuple[int, str]] = []
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines):
        m = _KEY.match(line.rstrip("\n"))
        if not m or line.lstrip().startswith(("#", "-")):
            continue
        indent = len(m.group(1))
        while stack and stack[-1][0] >= indent:
            stack.pop()
        path = [k for _, k in stack] + [m.group(2)]
        if path == parent and not m.group(4).strip():
            nxt = next((x for x in lines[i + 1:] if x.strip() and not x.lstrip().startswith("#")), "")
            inner = len(nxt) - len(nxt.lstrip()) if len(nxt) - len(nxt.lstrip()) > indent else indent + 2
            note = f"  # {comment}" if comment else ""
            lines.insert(i + 1, f"{' ' * inner}{leaf}: {value:.6g}{note}\n")
            return "".join(lines)
        if not m.group(4).strip():
            stack.append((indent, m.group(2)))
    top = {m.group(2) for line in lines if (m := _KEY.match(line.rstrip("\n"))) and not m.group(1)}
    if len(parent) == 1 and parent[0] not in top:  # a section the YAML does not have: appended with the key
        note = f"  # {comment}" if comment else ""
        end = "" if not text or text.endswith("\n") else "\n"
        return f"{text}{end}{parent[0]}:\n  {leaf}: {value:.6g}{note}\n"
    raise KeyError(dotted)


def calibrated_yaml(robot: RobotModel, fit: FitResult, runs: list[str], source_text: str) -> str:
    """A copy of the robot YAML with the fitted values and a note of the runs and the fit."""
    import yaml

    text = source_text
    for n, v in zip(fit.names, fit.values, strict=True):
        for key, val in fit.model.parameters[n].yaml_keys(robot, float(v)).items():
            text = put_yaml_value(text, key, val, "fitted by contact-planner identify")
    if fit.model.keeps is not None:
        present = yaml.safe_load(text) or {}
        for key, (val, why) in fit.model.keeps(robot).items():
            section, leaf = key.split(".")
            if leaf not in (present.get(section) or {}):
                text = put_yaml_value(text, key, val, why)
    note = [f"# Calibrated by `contact-planner identify` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
            f"from {robot.source or robot.name}:",
            f"# fitted on {len(runs)} run(s): {', '.join(runs)}",
            *[f"#   {n} = {v:.4g} ({fit.level:.0%} interval {a:.4g} .. {b:.4g}; was {s:.4g})"
              for n, v, s, (a, b) in zip(fit.names, fit.values, fit.start, fit.interval, strict=True)],
            f"#   residual rms {fit.residual_rms:.4f} over {fit.info.get('cycles')} cycles"]
    out = "\n".join(note) + "\n" + text
    data = yaml.safe_load(out)
    back = robot_from_dict(data, "<calibrated>")
    for n, v in zip(fit.names, fit.values, strict=True):
        if not math.isclose(fit.model.parameters[n].get(back), float(v), rel_tol=1e-5):
            raise RuntimeError(f"the calibrated YAML does not carry {n} = {v}")
    return out


def load_records(paths: list[str]) -> list[RunRecord]:
    """Records from folders (a folder of records counts as all of them); RunRecordError names a bad one."""
    out = []
    for p in paths:
        found = list_runs(p)
        if not found:
            raise IdentificationError(f"{p}: no run records there")
        for folder, _s, _e in found:
            out.append(read_run(folder))
    return out


def robot_of_records(records: list[RunRecord], robot: str | None) -> RobotModel:
    """The model to fit: --robot, else the YAML recorded with the first run."""
    if not records:
        raise IdentificationError("no runs to fit (give one or more run record folders)")
    if robot:
        return load_robot(robot)
    import tempfile

    import yaml

    rec = records[0]
    try:
        return load_robot(resolve_robot_path(rec.robot))
    except (OSError, ValueError):
        pass
    if not rec.robot_yaml:
        raise IdentificationError(f"run {rec.path}: no robot YAML recorded; give --robot")
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(rec.robot_yaml)
    return replace(robot_from_dict(yaml.safe_load(rec.robot_yaml), f.name), source=f.name)


# ---------------------------------------------------------------------------- the command
def format_fit(fit: FitResult) -> str:
    lines = [f"fitted {', '.join(fit.names)} of the {fit.model.name} model on {fit.info['cycles']} cycles "
             f"({fit.info['evaluations']} model "
             f"evaluations, {fit.info['time_s']:.1f} s); residual rms {fit.residual_rms:.4f}"
             + (f", {fit.info['extra']} {fit.info['extra_rms']:.4f}" if "extra_rms" in fit.info else "")]
    for n, v, s, e, (a, b) in zip(fit.names, fit.values, fit.start, fit.stderr, fit.interval, strict=True):
        u = fit.model.parameters[n].unit
        lines.append(f"  {n:<14} {v:10.4g} {u:<2} {fit.level:.0%} interval [{a:.4g}, {b:.4g}], stderr {e:.2g} "
                     f"(was {s:.4g})")
    lines.append("  run                                         cycles  rms before  after   mean-cycle error before"
                 "  after")
    for r in fit.per_run:
        lines.append(_run_line(r))
    if fit.held_out:
        lines.append("  held out (predicted by a fit without them):")
        for r in fit.held_out:
            lines.append(_run_line(r))
    return "\n".join(lines)


def _run_line(r: dict) -> str:
    if not r["cycles"]:
        return f"  {r['run']:<44} {0:>5}  (no usable cycles: {'; '.join(r['excluded'])})"
    return (f"  {r['run']:<44} {r['cycles']:>5}  {r['rms_before']:10.4f} {r['rms_after']:7.4f}   "
            f"{r['error_before']:20.1%} {r['error_after']:7.1%}"
            + (f"  ({len(r['excluded'])} cycles left out)" if r["excluded"] else ""))

"""What goes to the robot for one request: the executed cycle sequence, its trajectory and prediction.

ROS-agnostic; the planner node's publish path, the `ExecuteGait` action and the
`contact-planner loop` command all build an `ExecutedPlan` here. A request is
planned (or a gait replayed from its JSON), the gait and its partner are put in
the executed cycle order, the cycles are turned into one joint trajectory, and
the cycle boundaries (s from the trajectory's time 0) and the prediction per
cycle go beside it. `simulate_execution` runs the same trajectory through the
full quasi-static model (the offline simulation the measured cycles are
compared with).

Displacements per cycle are dicts `dx_bl`, `dy_bl` (body lengths) and
`dtheta_rad`, in the body frame at the start of that cycle.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from contact_planner.core.direction import direction_weights
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, check_gait_dict, cycle_sequence, robot_labels
from contact_planner.core.robot import RobotModel
from contact_planner.execution import trajectory
from contact_planner.execution.trajectory import JointTrajectoryArray
from contact_planner.model.simulate import simulate_trajectory
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import MAX_CYCLES, MAX_STRING_CHARS, PlanRequest
from contact_planner.planning.result import PlanResult
from hexapod_driver.robot_file import quote


@dataclass
class ExecutedPlan:
    """One executable run: trajectory (times from 0), cycle starts plus end (cycles + 1, s), per-cycle gaits."""

    robot: RobotModel
    result: PlanResult
    gaits: list[Gait]
    trajectory: JointTrajectoryArray
    cycle_start_s: np.ndarray
    predicted: list[dict[str, float]]
    info: dict = field(default_factory=dict)

    @property
    def cycles(self) -> int:
        return len(self.gaits)

    @property
    def duration_s(self) -> float:
        return float(self.trajectory.times[-1])

    def gait_json(self) -> str:
        return json.dumps(self.result.to_dict())


def build_execution(robot: RobotModel, result: PlanResult, cycles: int | None = None,
                    cycle_period_s: float | None = None, switch_duration_s: float | None = None,
                    dt: float | None = None) -> ExecutedPlan:
    """The executed cycles of a planned (or replayed) gait and partner, as one trajectory.

    Cycles and timing default to the result's request (gait.cycle_sequence order).
    """
    req = result.request
    cycles = req.cycles if cycles is None else cycles
    cycle_period_s = req.cycle_period_s if cycle_period_s is None else cycle_period_s
    switch_duration_s = req.switch_duration_s if switch_duration_s is None else switch_duration_s
    dt = req.trajectory_dt if dt is None else dt
    gaits = cycle_sequence(result.gait, result.partner, int(cycles))
    tr = trajectory.sequence_trajectory(robot, gaits, cycle_period_s, switch_duration_s, dt)
    bounds = tr.cycle_start_s
    predicted = [g.predicted.to_dict() for g in gaits]
    return ExecutedPlan(robot, result, gaits, tr, bounds, predicted,
                     {"cycle_period_s": cycle_period_s, "switch_duration_s": switch_duration_s, "dt": dt})


def plan_execution(planner: Planner, request: PlanRequest) -> ExecutedPlan:
    """Plan a `PlanRequest` and build its execution (the request's cycles and timing)."""
    return build_execution(planner.robot, planner.plan(request))


MAX_GAIT_JSON_CHARS = 1_000_000  # a replayed gait (a true-model gait with its report is about 20 kB)


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def result_from_json(robot: RobotModel, text: str) -> PlanResult:
    """A gait (and partner, under `pair.partner`) as `PlanGait` returns it in `gait_json`, checked with the
    strictness of a robot file: at most MAX_GAIT_JSON_CHARS, plain JSON (no NaN / Infinity), every field
    typed and finite (gait.check_gait_dict), the robot's name and leg names, its contact patterns.
    ValueError naming the field (`gait_json.<field>`), never quoting the input at length."""
    if not isinstance(text, str):
        raise ValueError("gait_json: expected a string")
    if len(text) > MAX_GAIT_JSON_CHARS:
        raise ValueError(f"gait_json: at most {MAX_GAIT_JSON_CHARS} characters, got {len(text)}")
    try:
        d = json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise ValueError("gait_json: nested too deeply to be a gait") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"gait_json is not JSON: {exc.msg} at character {exc.pos}") from None
    except ValueError as exc:  # NaN / Infinity, an integer of thousands of digits
        raise ValueError(f"gait_json: {str(exc)[:120]}") from None
    if not isinstance(d, dict):
        raise ValueError("gait_json must be a JSON object (a Gait)")
    check_gait_dict(d, "gait_json", robot.leg_names,
                    known=("cycles", "sequence", "predicted_sequence", "pair", "verified", "expected"))
    for k in ("verified", "expected"):  # a verified plan's MuJoCo check (PlanResult.to_dict): not replayed with it
        if d.get(k) is not None and not isinstance(d[k], dict):
            raise ValueError(f"gait_json.{k}: expected a mapping (a verified plan's MuJoCo cycle) or null")
    if d.get("robot") != robot.name:
        raise ValueError(f"gait_json.robot: a gait for {quote(d.get('robot'))}, not for {robot.name!r}")
    cycles = d.get("cycles", 0)
    if cycles is not None:
        _checked_int(cycles, "gait_json.cycles", 0, MAX_CYCLES)
    pair = d.get("pair")
    if pair is not None and not isinstance(pair, dict):
        raise ValueError("gait_json.pair: expected a mapping with kind and partner (or null)")
    if pair:
        check_gait_dict(pair.get("partner"), "gait_json.pair.partner", robot.leg_names, known=())
        if pair["partner"].get("robot") != robot.name:
            raise ValueError(f"gait_json.pair.partner.robot: not {robot.name!r}")
        if not isinstance(pair.get("kind", ""), str) or len(pair.get("kind", "")) > MAX_STRING_CHARS:
            raise ValueError("gait_json.pair.kind: expected a short string")
    gait = _robot_gait(robot, Gait.from_dict(d), "gait_json")
    request = PlanRequest(robot=robot.name, direction=gait.direction, pair=bool(pair), cycles=int(cycles or 0))
    if pair:
        partner = _robot_gait(robot, Gait.from_dict(pair["partner"]), "gait_json.pair.partner")
        return PlanResult(request, gait, partner, pair.get("kind", ""),
                          {k: v for k, v in pair.items() if k not in ("kind", "partner", "predicted_per_pair")})
    return PlanResult(request, gait)


def _checked_int(v, name: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{name}: expected an integer in [{lo}, {hi}]")
    return v


def _robot_gait(robot: RobotModel, gait: Gait, name: str) -> Gait:
    """The gait if its direction is one the planner knows and its patterns are the robot's (ValueError)."""
    try:
        direction_weights(gait.direction)
    except ValueError:
        raise ValueError(f"{name}.direction: {quote(gait.direction)} is not a direction") from None
    try:
        robot_labels(robot, gait)
    except (ValueError, IndexError):
        raise ValueError(f"{name}.patterns: not contact patterns of {robot.name} (a stance needs its "
                         f"minimum of stance legs)") from None
    return gait


def simulate_execution(ex: ExecutedPlan, substeps: int = 2) -> list[dict[str, float]]:
    """Offline quasi-static simulation of the executed trajectory, cut at the cycle boundaries.

    The same set-points the driver receives (linear between them, `substeps`
    steps per interval), under the gait's load model; each cycle's displacement in the body frame at its start.
    """
    tr = ex.trajectory
    sim = simulate_trajectory(ex.robot, tr.joint_names, tr.times, tr.positions, substeps=substeps,
                              loads=ex.result.gait.load_model)  # the loads the gait was planned with
    pose = sim["pose"][::substeps]  # pose at each set-point (start of each interval, then the end)
    idx = np.searchsorted(tr.times, ex.cycle_start_s - 1e-9)
    out = []
    bl = ex.robot.body_length
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        out.append(relative_displacement(pose[a], pose[b], bl))
    return out


def relative_displacement(a: np.ndarray, b: np.ndarray, body_length: float) -> dict[str, float]:
    """Pose b (x, y m, theta rad) in the frame of pose a: dx, dy (BL), dtheta (rad, wrapped to +-pi)."""
    pa = Displacement.from_pose(a[0], a[1], a[2], body_length)
    d = pa.inverse().compose(Displacement.from_pose(b[0], b[1], b[2], body_length))
    return Displacement(d.dx_bl, d.dy_bl, math.atan2(math.sin(d.dtheta_rad), math.cos(d.dtheta_rad))).to_dict()

"""Run records of offline MuJoCo runs: what the executor would record had the world been the robot.

`rollout_record` plays an execution's set-points as the driver writes them (driven_trajectory) through the
MuJoCo world of `world_robot` (which may differ from the planner's robot in its physics: friction, masses,
servo gain) and records what a lab would: the joint angles the servos report (read at `joint_rate_hz`), the
capture's pose of the middle segment (position, heading and tilt), the driver's start and end; the record's
cycles are the evaluation core's. Identification and its tests use these like recorded runs (quickly, no ROS);
`offline_calibration` runs the whole calibration procedure (execution.calibration) on them, fitting the
quasi-static model and the MuJoCo world (physics.world_fit) in turn.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from contact_planner.core.robot import RobotModel, load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.calibration import (
    DEFAULT_REQUESTED,
    PROBE_SET,
    comparison_table,
    fit_models,
    gait_row,
    plan_execution,
    summarize,
)
from contact_planner.execution.run_record import RunRecord, record_from_tracks
from contact_planner.physics.driven import driven_trajectory
from contact_planner.physics.rollout import rollout
from contact_planner.physics.world_fit import WORLD
from contact_planner.planning.planner import Planner


def rollout_record(planner_robot: RobotModel, world_robot: RobotModel, ex, label: str,
                   joint_rate_hz: float = 10.0, pose_noise_m: float = 0.0, seed: int = 0) -> RunRecord:
    """The record of execution `ex` (planned for `planner_robot`) run in the MuJoCo world of `world_robot`."""
    tr = ex.trajectory
    run = rollout(world_robot, driven_trajectory(world_robot, tr))
    names = list(run.info["joint_names"])
    order = [names.index(n) for n in tr.joint_names]
    jq = np.asarray(run.info["joints"], float)[:, order]
    track = np.column_stack([run.track, run.info["up"]])
    pred = [[p[k] for k in ("dx_bl", "dy_bl", "dtheta_rad")] for p in ex.predicted]
    rec = record_from_tracks(planner_robot, label, ex.cycle_start_s, list(tr.joint_names), tr.times, tr.positions,
                             run.track[:, 0], jq, track, predicted=pred, joint_rate_hz=joint_rate_hz,
                             pose_noise_m=pose_noise_m, seed=seed, source="mujoco rollout", gait_json=ex.gait_json())
    rec.summary = {"physics": [c.to_dict() for c in run.cycles]}
    return rec


def offline_calibration(robot: str, world_robot: str, requested=DEFAULT_REQUESTED, grid: int = 11,
                        period_s: float = 4.0, switch_s: float = 0.4, out_yaml: str | Path | None = None,
                        probes=PROBE_SET, models: tuple[idf.FitModel, ...] = (idf.QUASI_STATIC, WORLD)
                        ) -> dict[str, Any]:
    """The calibration procedure with an offline MuJoCo world (`world_robot`) standing in for the robot.

    `models` are fitted in turn on the probe runs (the requested gaits' runs held out): by default the
    planner's quasi-static model, then the MuJoCo world of the YAML (physics.world_fit: what `plan` reports as
    the expected cycle). Returns the fits (`fit`: the first, `fits`: all), the rows before and after and the
    table; writes the calibrated YAML to `out_yaml` (default a temporary file)."""
    model = load_robot(robot)
    world = load_robot(world_robot)
    planner = Planner(model, grid=grid)

    def runs(p, specs, m):
        return [rollout_record(m, world, plan_execution(p, s, period_s, switch_s), s.label) for s in specs]

    probe_recs = runs(planner, probes, model)
    before_recs = runs(planner, requested, model)
    fits, text = fit_models(model, probe_recs, before_recs, list(models), [s.label for s in probes],
                            Path(model.source).read_text())
    if out_yaml is None:
        out_yaml = Path(tempfile.mkdtemp()) / "calibrated.yaml"
    Path(out_yaml).write_text(text)
    calibrated = load_robot(out_yaml)
    cal_planner = Planner(calibrated, grid=grid)
    after_recs = runs(cal_planner, requested, calibrated)
    w = WORLD if WORLD in models else None
    before = [gait_row(s, r, model, w) for s, r in zip(requested, before_recs, strict=True)]
    after = [gait_row(s, r, calibrated, w) for s, r in zip(requested, after_recs, strict=True)]
    return {"fit": fits[0], "fits": fits, "before": before, "after": after, "calibrated_yaml": str(out_yaml),
            "table": comparison_table(before, after), "summary": summarize(before, after)}

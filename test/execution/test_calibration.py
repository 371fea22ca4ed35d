"""The identification inside the loop: the calibration phase on the probe runs' records, and a calibration on
the MuJoCo lab world standing in for the robot (execution.calibration, ros.closed_loop's phases)."""

import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest
from identify_support import TRUE, probe_executions, truth_robot

from contact_planner.core.robot import load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.run_record import write_run
from contact_planner.planning.planner import Planner

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def executions():
    return probe_executions()


def test_a_true_model_re_plan_keeps_its_margin_about_the_fitted_centre_of_mass():
    """calibration.TRUE_REQUESTED plans on the true model (static loads): a robot whose centre of mass is 1.15 cm
    ahead gets a gait statically stable by the requested margin about that point, not about the body origin."""
    from contact_planner.execution.calibration import TRUE_REQUESTED, plan_execution
    from contact_planner.model import loads

    spec = TRUE_REQUESTED[2]
    ahead = replace(load_robot("hexapod"), com_offset_m=0.0115)
    gait = plan_execution(Planner(ahead, grid=7), spec, 4.0, 0.4).result.gait
    assert spec.field_model == "true" and gait.load_model == "static"
    about_com = loads.gait_stability(ahead, gait.path, gait.stance())["min_margin_m"]
    about_origin = loads.gait_stability(replace(ahead, com_offset_m=0.0), gait.path, gait.stance())["min_margin_m"]
    assert about_com >= spec.stable_margin - 1e-4 and about_origin < about_com - 0.005


@pytest.mark.slow
def test_with_the_mujoco_world_as_the_robot_calibration_lowers_the_held_out_error():
    """The MuJoCo world of config/worlds/hexapod_lab.yaml (friction 0.29, head 30 % heavier, servos at half
    gain: physics the planner is not told) stands in for the robot: fitted on the probe set, the model predicts
    a held-out gait (the lateral pair, which the heavier head turns) closer than the uncalibrated one, and the
    fitted centre of mass lies ahead of the body origin, where the heavier head puts it."""
    from contact_planner.execution.calibration import DEFAULT_REQUESTED, PROBE_SET, plan_execution
    from contact_planner.physics.recorded import rollout_record

    robot = load_robot("hexapod")
    world = load_robot(ROOT / "config" / "worlds" / "hexapod_lab.yaml")
    planner = Planner(robot, grid=11)
    probes = [rollout_record(robot, world, plan_execution(planner, s, 4.0, 0.4), s.label) for s in PROBE_SET]
    held_spec = DEFAULT_REQUESTED[1]
    assert held_spec.direction == "lateral" and held_spec.pair
    held = rollout_record(robot, world, plan_execution(planner, held_spec, 4.0, 0.4), held_spec.label)
    fit = idf.identify(robot, probes, holdout=[held])
    h = fit.held_out[0]
    assert h["cycles"] == held_spec.cycles  # every cycle measured, none tipped
    assert h["error_after"] < 0.6 * h["error_before"], h
    com = fit.names.index("com_offset_m")
    assert 0.0 < fit.interval[com][0] and fit.values[com] < 0.03  # ahead, within the head segment's reach


def _identify_once(monkeypatch) -> dict:
    """idf.identify (as the loop's calibration.fit_models calls it) memoised by the robot, the records' folders and
    the options: identify is deterministic, so a test that fits the same records again gets the first fit's result
    without computing it twice. Returns the memo (key: fit)."""
    real, fits = idf.identify, {}

    def identify(robot, records, names=None, holdout=None, **kw):
        key = (robot.source, tuple(str(r.path) for r in records), tuple(str(r.path) for r in holdout or []),
               tuple(names or ()), tuple(sorted((k, getattr(v, "name", v)) for k, v in kw.items())))
        assert all(r.path is not None for r in [*records, *(holdout or [])])
        if key not in fits:
            fits[key] = real(robot, records, names, holdout, **kw)
        return fits[key]

    monkeypatch.setattr(idf, "identify", identify)
    return fits


def test_the_loop_identifies_its_probe_runs_and_refuses_probing_without_records(executions, tmp_path, monkeypatch):
    """closed_loop.identify_phase on the records the probe runs left (synthetic here): the calibrated YAML and
    the fit in the loop's output; `loop --probe --no-record` is refused before anything starts. The calibration
    phase's two calls fit the same records: the second (interrupted) one reuses the first's fit (_identify_once)."""
    import argparse

    from contact_planner.ros.closed_loop import RunOutcome, RunSpec, identify_phase, probe_specs

    fits = _identify_once(monkeypatch)
    robot, exs = executions
    truth = truth_robot(robot)
    outs = []
    for k, (d, ex) in enumerate(exs):
        o = RunOutcome(RunSpec(d, d, False, 4, 3))
        o.record = write_run(idf.synthetic_record(truth, ex, d, pose_noise_m=5e-4, seed=k), tmp_path / "runs" / d)
        outs.append(o)
    held = RunOutcome(RunSpec("lateral again", "lateral", True, 4, 3))  # another run of the lateral gait
    held.record = write_run(idf.synthetic_record(truth, exs[0][1], "lateral again", pose_noise_m=5e-4, seed=9),
                            tmp_path / "runs" / "again")
    said = []
    args = argparse.Namespace(robot="hexapod", calibrated_out=None, identify="quasi-static")
    path = identify_phase(args, outs, [held], tmp_path, said.append)
    assert path == tmp_path / "calibrated.yaml"
    assert load_robot(path).leg_length == pytest.approx(TRUE["leg_length_m"], rel=0.05)
    assert load_robot(path).com_offset_m == pytest.approx(TRUE["com_offset_m"], abs=0.002)
    text = "\n".join(said)
    assert "identify on the probe runs (the requested runs held out)" in text and "held out" in text
    assert [s.stable for s in probe_specs()] == [True, True, True]
    # --calibrate after the probes: the executor restarted on the calibrated YAML, the requested runs again on it
    from contact_planner.ros.closed_loop import calibration_phase

    requested = [RunSpec("lateral", "lateral", False, 4, 3), RunSpec("forward", "forward", False, 4, 3)]
    probes = probe_specs()[:len(outs)]
    assert len(probes) == len(outs) == 3
    nodes, restarted, again, said = ["executor", "driver"], [], [], []

    def restart(old, robot_path):
        restarted.append((old, robot_path))
        return "calibrated executor"

    def run_one(spec):
        again.append(spec)
        return RunOutcome(spec)
    cal_args = argparse.Namespace(robot="hexapod", calibrated_out=str(tmp_path / "cal2.yaml"), identify="quasi-static",
                                  calibrate=True)
    calibration_phase(cal_args, probes + requested, outs + [RunOutcome(s) for s in requested], nodes, restart,
                      run_one, threading.Event(), tmp_path, said.append)
    assert restarted == [("executor", tmp_path / "cal2.yaml")] and nodes == ["calibrated executor", "driver"]
    assert [(s.label, s.direction) for s in again] == [("calibrated lateral", "lateral"),
                                                       ("calibrated forward", "forward")]
    assert "before/after calibration" in said[-1]
    stop = threading.Event()
    stop.set()  # interrupted during the identification: nothing restarted, nothing run
    restarted.clear()
    calibration_phase(cal_args, probes + requested, outs + [RunOutcome(s) for s in requested], nodes, restart,
                      run_one, stop, tmp_path, said.append)
    assert not restarted and len(again) == 2
    assert len(fits) == 2  # the probes with the held-out run, and without (cross-validated): each fitted once
    # --world-robot: the simulated robot runs the lab's YAML, the planner, driver and evaluation the given robot
    from contact_planner.ros.closed_loop import add_parser, evaluation_params, sim_robot_params

    sub = argparse.ArgumentParser().add_subparsers()
    add_parser(sub)
    lab = str(ROOT / "config" / "worlds" / "hexapod_lab.yaml")
    parsed = sub.choices["loop"].parse_args(["--world-robot", lab, "--calibrate"])
    assert sim_robot_params(parsed)["robot"] == lab and evaluation_params(parsed)["robot"] == "hexapod"
    assert parsed.calibrate and parsed.record_dir
    assert sim_robot_params(sub.choices["loop"].parse_args([]))["robot"] == "hexapod"
    r = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--probe", "--no-record"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "drop --no-record" in r.stderr and "Traceback" not in r.stderr

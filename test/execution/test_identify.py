"""identify: the model's free parameters from recorded runs (synthetic runs of a quasi-static robot with known,
perturbed parameters), intervals that hold the truth, held-out checks, and clear refusals."""

import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from contact_planner.core.robot import load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.executed_plan import build_execution
from contact_planner.execution.run_record import record_from_tracks, write_run
from contact_planner.execution.trajectory import joint_specs
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest

ROOT = Path(__file__).resolve().parents[2]
TRUE = {"mu_ratio": 1.8, "leg_length_m": 0.038, "com_offset_m": 0.012}  # the centre of mass 1.2 cm ahead
FRICTION_REACH = {"mu_ratio": 1.8, "leg_length_m": 0.038}  # the truth of the tests that fit only these two


@pytest.fixture(scope="module")
def executions():
    p = Planner("hexapod", grid=11)
    out = []
    for d, pair in (("lateral", True), ("forward", False), ("turn", False)):
        res = p.plan(PlanRequest(direction=d, contact_switches=4, pair=pair))
        out.append((d, build_execution(p.robot, res, cycles=3, cycle_period_s=3.0, switch_duration_s=0.3)))
    return p.robot, out


def _truth(robot, true=TRUE):
    assert robot.load_model == "static"  # the hexapod's YAML: static loads, about the centre of mass
    for name, value in true.items():  # the public parameter table's setters
        robot = idf.PARAMETERS[name].set(robot, value)
    return robot


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identify_recovers_known_parameters_within_their_intervals(executions, seed):
    """Friction anisotropy, reach and the centre of mass 1.2 cm ahead of the body origin (static loads about it)
    from three gaits' synthetic runs: each 99 % interval holds the truth and is narrow."""
    robot, exs = executions
    truth = _truth(robot)
    recs = [idf.synthetic_record(truth, ex, d, pose_noise_m=5e-4, seed=10 * seed + k)
            for k, (d, ex) in enumerate(exs)]
    fit = idf.identify(robot, recs, level=0.99, cross_validate=False)
    for n, (lo, hi) in zip(fit.names, fit.interval, strict=True):
        assert lo <= TRUE[n] <= hi, (n, lo, hi)
        assert hi - lo < 0.3 * TRUE[n]  # and the interval says something
    before = [r["error_before"] for r in fit.per_run]
    after = [r["error_after"] for r in fit.per_run]
    assert max(after) < 0.02 and max(before) > 0.05, (before, after)
    # the fitted robot predicts the runs: the start robot's prediction error was larger in every run
    assert all(a < b for a, b in zip(after, before, strict=True))


def test_held_out_runs_are_predicted_by_a_fit_without_them(executions):
    robot, exs = executions
    truth = _truth(robot, FRICTION_REACH)
    recs = [idf.synthetic_record(truth, ex, d, pose_noise_m=5e-4, seed=k) for k, (d, ex) in enumerate(exs)]
    fit = idf.identify(robot, recs[:2], list(FRICTION_REACH), holdout=recs[2:], cross_validate=False)
    assert [h["run"] for h in fit.held_out] == ["turn"]
    h = fit.held_out[0]
    assert h["error_after"] < 0.05 < h["error_before"], h


def test_bad_inputs_give_clear_messages(executions):
    robot, exs = executions
    truth = _truth(robot)
    rec = idf.synthetic_record(truth, exs[0][1], "lateral", pose_noise_m=5e-4)
    with pytest.raises(idf.IdentificationError, match="no runs"):
        idf.identify(robot, [])
    with pytest.raises(idf.IdentificationError, match="unknown parameter 'friction_magic'.*known: mu_ratio"):
        idf.identify(robot, [rec], ["friction_magic"])
    with pytest.raises(idf.IdentificationError, match="'mu_along' is not identifiable.*ratio"):
        idf.identify(robot, [rec], ["mu_along"])
    with pytest.raises(idf.IdentificationError, match="'servo_lag_s' is not identifiable"):
        idf.identify(robot, [rec], ["servo_lag_s"])
    with pytest.raises(idf.IdentificationError, match="'load_blend' is not identifiable.*com_offset_m"):
        idf.identify(robot, [rec], ["load_blend"])
    # the centre of mass moves only static loads: refused for a robot whose YAML says load: equal, and not fitted
    # there by default
    equal = replace(robot, load_model="equal")
    with pytest.raises(idf.IdentificationError, match="'com_offset_m' moves only static loads.*load: equal"):
        idf.identify(equal, [rec], ["mu_ratio", "com_offset_m"])
    assert idf.check_names(None, equal) == ["mu_ratio", "leg_length_m"]
    assert idf.check_names(None, robot) == ["mu_ratio", "leg_length_m", "com_offset_m"]
    # a run of another robot
    centi = load_robot("centipede")
    names = [j.name for j in joint_specs(centi)]
    t = np.linspace(0.0, 4.0, 81)
    q = np.zeros((len(t), len(names)))
    q[:, 0] = 0.4 * np.sin(np.pi * t)
    other = record_from_tracks(centi, "centipede", [0.0, 2.0, 4.0], names, t, q, t, q,
                               np.column_stack([t, 0.01 * t, 0 * t, 0 * t]))
    with pytest.raises(idf.IdentificationError, match="of robot 'centipede', the model is 'hexapod'"):
        idf.identify(robot, [rec, other])
    # every cycle invalid: the capture saw nothing
    blind = idf.synthetic_record(truth, exs[0][1], "blind")
    blind.pose_t, blind.pose_p, blind.pose_q = blind.pose_t[:5], blind.pose_p[:5], blind.pose_q[:5]
    with pytest.raises(idf.IdentificationError, match="0 usable cycles.*invalid"):
        idf.identify(robot, [blind])
    # a gait that moves no body joint: the cycles do not depend on the parameters
    ex = exs[0][1]
    still = ex.trajectory.positions.copy()
    body = [j for j, n in enumerate(ex.trajectory.joint_names) if n.startswith("body_")]
    still[:, body] = 0.0
    jt = np.arange(0.0, float(ex.cycle_start_s[-1]) + 0.5, 0.1)
    jq = np.stack([np.interp(jt, ex.trajectory.times, still[:, j]) for j in range(still.shape[1])], -1)
    flat = record_from_tracks(robot, "legs only", ex.cycle_start_s, list(ex.trajectory.joint_names),
                              ex.trajectory.times, still, jt, jq, np.column_stack([jt, 0 * jt, 0 * jt, 0 * jt]),
                              pose_noise_m=1e-4)
    with pytest.raises(idf.IdentificationError, match="do not determine"):
        idf.identify(robot, [flat])


def test_a_fitted_key_the_robot_yaml_lacks_is_inserted_into_its_block():
    """A robot YAML without body.com_offset_m (written before the key existed) gets it in its body block, the
    rest of the text as it was; a top-level section it lacks is appended with the key (physics: in
    config/hexapod.yaml, for the MuJoCo world's fit); a key whose nested block is missing is refused."""
    text = (ROOT / "config" / "hexapod.yaml").read_text()
    old = "".join(line for line in text.splitlines(keepends=True) if "com_offset_m" not in line)
    new = idf.put_yaml_value(old, "body.com_offset_m", 0.0115, "fitted")
    assert "\n  com_offset_m: 0.0115  # fitted\n" in new
    assert new.replace("  com_offset_m: 0.0115  # fitted\n", "") == old
    import yaml

    from contact_planner.core.robot import robot_from_dict

    assert robot_from_dict(yaml.safe_load(new)).com_offset_m == 0.0115
    assert "com_offset_m: 0.02" in idf.put_yaml_value(text, "body.com_offset_m", 0.02)  # present: set in place
    assert "physics:" not in text.split("# Servo map")[0] and "\nphysics:" not in text
    appended = idf.put_yaml_value(text, "physics.mu", 0.29, "fitted")
    assert appended == text + "physics:\n  mu: 0.29  # fitted\n"
    assert robot_from_dict(yaml.safe_load(appended)).physics.mu == 0.29
    with pytest.raises(KeyError):
        idf.put_yaml_value(old, "body.mass.com_offset_m", 0.01)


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


def test_a_rank_deficient_jacobian_is_refused_with_the_combination(executions, monkeypatch):
    """A model whose cycles depend on mu_ratio * leg_length_m only: the runs determine the product, not the two
    apart (equal relative sensitivities), and the fit says which combination leaves every cycle as it is."""
    robot, exs = executions
    recs = [idf.synthetic_record(_truth(robot), ex, d, pose_noise_m=5e-4, seed=k)
            for k, (d, ex) in enumerate(exs[:2])]

    def product_only(m, runs):
        p = idf.PARAMETERS["mu_ratio"].get(m) * idf.PARAMETERS["leg_length_m"].get(m)
        return [np.outer(np.ones(len(r.measured)), [p, 0.5 * p, 0.1 * p]) for r in runs]

    monkeypatch.setattr(idf, "simulate_runs", product_only)
    monkeypatch.setattr(idf, "simulate_runs_many", lambda ms, runs: [product_only(m, runs) for m in ms])  # batches
    with pytest.raises(idf.IdentificationError,
                       match=r"rank-deficient.*(-0\.71 mu_ratio \+ \+0\.71|\+0\.71 mu_ratio \+ -0\.71) "
                             r"leg_length_m leaves every cycle"):  # opposite relative changes keep the product
        idf.identify(robot, recs, ["mu_ratio", "leg_length_m"], cross_validate=False)


def test_the_command_writes_a_robot_yaml_the_planner_accepts(executions, tmp_path):
    robot, exs = executions
    truth = _truth(robot)
    folders = [write_run(idf.synthetic_record(truth, ex, d, pose_noise_m=5e-4, seed=k), tmp_path / "runs" / d)
               for k, (d, ex) in enumerate(exs)]  # three gaits: two leave the centre of mass ambiguous
    out = tmp_path / "calibrated.yaml"
    cmd = [sys.executable, "-m", "contact_planner.cli", "identify", *map(str, folders), "--out", str(out),
           "--no-cross-validation"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "mu_ratio" in r.stdout and "interval" in r.stdout and "written" in r.stdout
    text = out.read_text()
    assert text.startswith("# Calibrated by `contact-planner identify`") and "lateral, forward, turn" in text
    cal = load_robot(out)
    assert cal.name == robot.name and cal.friction.across / cal.friction.along == pytest.approx(1.8, rel=0.03)
    assert cal.leg_length == pytest.approx(0.038, rel=0.03)
    assert cal.com_offset_m == pytest.approx(TRUE["com_offset_m"], abs=0.002)  # body.com_offset_m, fitted
    assert "com_offset_m" in r.stdout
    assert "# along the segment axis" in text  # the original's comments stay
    # the MuJoCo world (plan's expected cycle) keeps its physical reach and friction: the fit's are effective ones
    from contact_planner.physics.mjcf import robot_mjcf

    assert (cal.physics.foot_reach_m, cal.physics.mu) == (robot.leg_length, 0.5 * (robot.friction.along +
                                                                                   robot.friction.across))
    assert robot_mjcf(cal)[0] == robot_mjcf(robot)[0]
    plan = subprocess.run([sys.executable, "-m", "contact_planner.cli", "plan", "--robot", str(out), "--grid", "7",
                           "--direction", "forward", "--switches", "4", "--verify", "check"], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert plan.returncode == 0, plan.stderr
    bad = subprocess.run([*cmd[:4], str(folders[0]), "--out", str(tmp_path / "x.yaml"), "--params", "nope"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode == 2 and "unknown parameter 'nope'" in bad.stderr and "Traceback" not in bad.stderr
    none = subprocess.run([*cmd[:4], "--out", str(tmp_path / "x.yaml")], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert none.returncode == 2 and "no runs" in none.stderr
    assert not (tmp_path / "x.yaml").exists()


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
    truth = _truth(robot)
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

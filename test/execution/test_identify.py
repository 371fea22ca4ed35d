"""identify: the model's free parameters from recorded runs (synthetic runs of a quasi-static robot with known,
perturbed parameters), intervals that hold the truth, held-out checks, and clear refusals."""

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from identify_support import FRICTION_REACH, TRUE, probe_executions, truth_robot

from contact_planner.core.robot import load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.run_record import record_from_tracks, write_run
from contact_planner.execution.trajectory import joint_specs

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def executions():
    return probe_executions()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identify_recovers_known_parameters_within_their_intervals(executions, seed):
    """Friction anisotropy, reach and the centre of mass 1.2 cm ahead of the body origin (static loads about it)
    from three gaits' synthetic runs: each 99 % interval holds the truth and is narrow."""
    robot, exs = executions
    truth = truth_robot(robot)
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
    truth = truth_robot(robot, FRICTION_REACH)
    recs = [idf.synthetic_record(truth, ex, d, pose_noise_m=5e-4, seed=k) for k, (d, ex) in enumerate(exs)]
    fit = idf.identify(robot, recs[:2], list(FRICTION_REACH), holdout=recs[2:], cross_validate=False)
    assert [h["run"] for h in fit.held_out] == ["turn"]
    h = fit.held_out[0]
    assert h["error_after"] < 0.05 < h["error_before"], h


def test_bad_inputs_give_clear_messages(executions):
    robot, exs = executions
    truth = truth_robot(robot)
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


def test_a_rank_deficient_jacobian_is_refused_with_the_combination(executions, monkeypatch):
    """A model whose cycles depend on mu_ratio * leg_length_m only: the runs determine the product, not the two
    apart (equal relative sensitivities), and the fit says which combination leaves every cycle as it is."""
    robot, exs = executions
    recs = [idf.synthetic_record(truth_robot(robot), ex, d, pose_noise_m=5e-4, seed=k)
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
    truth = truth_robot(robot)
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

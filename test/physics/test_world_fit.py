"""identify --model mujoco: the MuJoCo world's friction, head mass and servo gain fitted to recorded runs.

The runs are MuJoCo rollouts of the hexapod in config/worlds/hexapod_lab.yaml (friction 0.29, head 30 %
heavier, servos at half the gain: physics the planner's config/hexapod.yaml is not told), recorded as the
executor records a run (physics.recorded); the fit starts from config/hexapod.yaml's physics (0.35, 1, 9).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.core.robot import load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.calibration import GaitSpec, plan_execution
from contact_planner.execution.run_record import write_run
from contact_planner.physics import world_fit as wf
from contact_planner.physics.recorded import rollout_record
from contact_planner.planning.planner import Planner

ROOT = Path(__file__).resolve().parents[2]
LAB = ROOT / "config" / "worlds" / "hexapod_lab.yaml"
TRUTH = {"mu": 0.29, "head_mass_factor": 1.3, "servo_kp_nm_per_rad": 4.5}  # the lab world's physics: section
PROBES = (GaitSpec("probe forward", "forward", stable=True, stable_margin=0.005, cycles=2),
          GaitSpec("probe lateral", "lateral", stable=True, stable_margin=0.005, cycles=2),
          GaitSpec("probe heading 45", "45", stable=True, stable_margin=0.005, cycles=2))
HELD = GaitSpec("heading 135", "135", stable=True, stable_margin=0.005, cycles=2)


@pytest.fixture(scope="module")
def lab_runs():
    model = load_robot("hexapod")
    world = load_robot(LAB)
    assert {k: getattr(world.physics, k) for k in TRUTH} == TRUTH
    assert (model.physics.mu, model.physics.head_mass_factor, model.physics.servo_kp_nm_per_rad) == (None, 1.0, 9.0)
    planner = Planner(model, grid=11)
    runs = [rollout_record(model, world, plan_execution(planner, s, 3.0, 0.3), s.label) for s in (*PROBES, HELD)]
    return model, runs[:3], runs[3]


@pytest.mark.slow
def test_the_world_fit_recovers_the_lab_physics_and_predicts_a_held_out_gait(lab_runs):
    """Fitted on three probes, the values land within 3 % of the lab world's own, and the calibrated world
    predicts the held-out 135 deg gait (a direction no probe ran) within 5 %, from about 100 % uncalibrated."""
    model, probes, held = lab_runs
    fit = idf.identify(model, probes, holdout=[held], model=wf.WORLD)
    assert fit.names == list(wf.WORLD_DEFAULTS) and fit.model is wf.WORLD
    for n, v, (lo, hi) in zip(fit.names, fit.values, fit.interval, strict=True):
        assert v == pytest.approx(TRUTH[n], rel=0.03), (n, v)
        assert lo < v < hi and hi - lo < 0.1 * TRUTH[n]
    h = fit.held_out[0]
    assert h["cycles"] == HELD.cycles
    assert h["error_after"] < 0.05 and h["error_before"] > 0.5, h
    assert all(r["error_after"] < 0.05 < r["error_before"] for r in fit.per_run), fit.per_run
    assert fit.info["extra"] == "weighted joint residual rms" and fit.info["extra_rms"] < 0.01


def test_the_command_fits_the_world_and_writes_a_physics_section(lab_runs, tmp_path, capsys):
    """`identify --model mujoco --params mu` on a recorded run: config/hexapod.yaml has no physics: section, so
    the calibrated copy gains one; the planner's robot loader reads the fitted friction from it. Friction
    alone, at the planner's head mass and servo gain, lands off the world's 0.29: it is what it can be."""
    model, probes, _held = lab_runs
    folder = write_run(probes[1], tmp_path / "runs" / "lateral")
    out = tmp_path / "calibrated.yaml"
    rc = cli.main(["identify", str(folder), "--model", "mujoco", "--params", "mu", "--out", str(out),
                   "--no-cross-validation"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "of the mujoco model" in text and f"written {out}" in text
    cal = load_robot(out)
    assert "physics" not in (ROOT / "config" / "hexapod.yaml").read_text().split("# Servo map")[0]
    assert 0.05 < cal.physics.mu < 1.5 and cal.physics.mu != pytest.approx(0.35, abs=1e-3)
    assert (cal.physics.head_mass_factor, cal.physics.servo_kp_nm_per_rad) == (1.0, 9.0)
    assert cal.leg_length == model.leg_length  # the quasi-static model is left as it was


def test_bad_world_fit_inputs_are_refused_clearly(lab_runs, tmp_path, capsys):
    model, probes, _held = lab_runs
    with pytest.raises(idf.IdentificationError, match="not identifiable .* mujoco model"):
        idf.identify(model, probes, ["segment_mass_kg"], model=wf.WORLD)
    with pytest.raises(idf.IdentificationError, match="unknown parameter 'mu_ratio' of the mujoco model"):
        idf.identify(model, probes, ["mu_ratio"], model=wf.WORLD)
    with pytest.raises(idf.IdentificationError, match="unknown parameter 'mu' of the quasi-static model"):
        idf.identify(model, probes, ["mu"])
    blind = replace(probes[0], traj_t=np.zeros(0), traj_q=np.zeros((0, len(probes[0].traj_names))))
    with pytest.raises(idf.IdentificationError, match="no executed trajectory recorded"):
        idf.identify(model, [blind], ["mu"], model=wf.WORLD)
    rc = cli.main(["identify", str(tmp_path / "none"), "--model", "mujoco", "--out", str(tmp_path / "x.yaml")])
    assert rc == 2 and "no run records there" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()


def test_the_joints_are_compared_at_the_ages_the_round_robin_reading_gives_them():
    """A joint_states message holds each servo's last reading, a slot apart in reading order: read joints that
    lag the world's by such a pattern give (almost) no residual; the same readings compared as fresh do."""
    j, dt = 8, 0.1
    ages = wf.reading_ages(np.arange(0.0, 2.0, dt), j)
    assert ages.shape == (1 + j * len(wf.AGE_OFFSETS), j) and not ages[0].any()
    slot = dt / j
    truth = (((3 - np.arange(j)) % j) + 0.5) * slot  # joint 3 read last, half a slot before the message
    assert any(np.allclose(a, truth) for a in ages)
    tw = np.arange(0.0, 6.0, 0.005)
    qw = np.sin(2.0 * tw[:, None] + np.arange(j)[None, :])
    t = np.arange(0.5, 5.5, dt)
    read = np.stack([np.sin(2.0 * (t - a) + k) for k, a in enumerate(truth)], -1)
    names = [f"joint_{k}" for k in range(j)]
    run = idf.RunInput("synthetic", t, np.zeros((len(t), 2)), np.ones((len(t), 6), bool), np.array([0.0, 5.5]),
                       np.zeros((1, 3)), np.ones(1, bool), joint_names=names, q=read, start_s=0.0)
    r = wf.joint_residuals(run, tw, qw, names, cycles=1)
    fresh = (np.stack([np.sin(2.0 * t + k) for k in range(j)], -1) - read).ravel() * np.sqrt(3.0 / read.size)
    assert r.shape == fresh.shape
    assert np.sqrt(np.mean(r ** 2)) < 0.01 * np.sqrt(np.mean(fresh ** 2)), (r, fresh)

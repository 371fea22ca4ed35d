"""Quasi-static simulator: balance along the track, reversibility, mirror symmetry, convergence, ranges."""

import json

import numpy as np
import pytest
from cli_support import run_cli

from contact_planner.core import gait as gm
from contact_planner.core.se2 import compose_track
from contact_planner.model import rft
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.model.simulate import body_velocity_batch, path_steps, simulate_gait
from contact_planner.planning.request import PlanRequest


def test_balance_holds_along_the_simulated_track(planner):
    robot = planner.robot
    gait = planner.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    tau = np.linspace(0, 2 * np.pi, 97)[:-1] + 0.01
    r, rdot = gait.path.shapes(tau), gait.path.velocity(tau)
    stance = gait.stance()[(tau / (2 * np.pi) * gait.samples).astype(int)]
    xi = body_velocity_batch(robot, r, rdot, stance)
    kin = foot_kinematics(robot, r)
    fp = rft.foot_problem(kin, rdot, rft.equal_load(stance), robot.friction)
    scale = rft.solver_scales(fp)
    f = rft.foot_forces(fp, xi, robot.friction, kin, eps=rft.EPS_FINAL * scale, kappa=rft.DELTA / scale)
    net = np.concatenate([f.sum(-2), (kin.pos[..., 0] * f[..., 1] - kin.pos[..., 1] * f[..., 0]).sum(-1)[:, None]],
                         -1)
    assert np.abs(net).max() < 1e-5 and np.median(np.abs(net)) < 1e-8
    assert np.abs(xi).max() > 1e-3  # the body does move


def test_retraced_shape_path_without_switches_returns_home(planner):
    robot = planner.robot
    stance = robot.patterns[7]
    edges = np.linspace(0, 2 * np.pi, 401)
    steps, _, xi = path_steps(robot, lambda t: 0.8 * np.sin(t)[:, None] * np.array([1.0, 0.4]),
                              lambda t: 0.8 * np.cos(t)[:, None] * np.array([1.0, 0.4]),
                              lambda t: np.broadcast_to(stance, (len(t), len(stance))), edges)
    track = compose_track(steps)
    assert np.abs(track[len(track) // 4]).max() > 1e-3  # it moves on the way out
    assert np.abs(track[-1]).max() < 1e-10  # and comes back exactly


def test_mirror_gait_simulates_to_the_mirrored_track(planner):
    robot = planner.robot
    g = planner.plan(PlanRequest(direction="forward", contact_switches=6)).gait
    disp = planner.displacements(g.path)
    lab = gm.mirror_labels(robot, gm.robot_labels(robot, g))
    mg = gm.make_gait(robot, "forward", "potential", g.path, disp, lab, 0.0, "mirror", 0.0)
    a = simulate_gait(robot, g, cycles=2, steps_per_segment=8)
    b = simulate_gait(robot, mg, cycles=2, steps_per_segment=8, start_sample=g.samples // 2)
    assert np.abs(a.pose[:, 2]).max() > 1e-3
    assert np.allclose(b.pose, a.pose * np.array([1, -1, -1]), atol=1e-9)


def test_step_convergence_and_sidewinding_range(planner):
    g = planner.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    sim = simulate_gait(planner.robot, g, cycles=5)
    assert sim.convergence_bl < 1e-4
    assert 0.05 <= sim.info["cycle_single"].dy_bl <= 0.4
    assert len(sim.cycles) == 5
    # periodic gait: every cycle's displacement, seen from its own start pose, is the same
    first = sim.info["cycle_single"]
    for k, c in enumerate(sim.cycles):
        a = sim.pose[k * (len(sim.pose) - 1) // 5]
        d = np.array([c.dx_bl, c.dy_bl]) * planner.robot.body_length
        ca, sa = np.cos(-a[2]), np.sin(-a[2])
        local = np.array([ca * d[0] - sa * d[1], sa * d[0] + ca * d[1]]) / planner.robot.body_length
        assert local == pytest.approx([first.dx_bl, first.dy_bl], abs=1e-9)


def test_drift_constrained_gait_simulates_within_bound_plus_prediction_error(planner):
    robot = planner.robot
    # the rotation prediction error, measured on the unconstrained lateral gaits
    errs = []
    for k in range(2, 7):
        g = planner.plan(PlanRequest(direction="lateral", contact_switches=k)).gait
        errs.append(abs(simulate_gait(robot, g, cycles=1).info["cycle_single"].dtheta_rad
                        - g.predicted.dtheta_rad))
    bounded = planner.plan(PlanRequest(direction="lateral", contact_switches=6, max_rotation=0.05)).gait
    sim = simulate_gait(robot, bounded, cycles=1).info["cycle_single"]
    assert abs(sim.dtheta_rad) <= 0.05 + max(errs)
    assert abs(sim.dtheta_rad) < 0.3  # far below the unconstrained gaits' ~0.7 rad


def test_cli_simulate_json(tmp_path):
    png = tmp_path / "track.png"
    proc = run_cli("simulate", "--grid", "11", "--direction", "lateral", "--switches", "4", "--cycles", "3", "--pair",
                   "--noise", "0.1", "--trials", "2", "--json", "--plot", str(png))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out["simulated"]) == {"dx_bl", "dy_bl", "dtheta_rad"} and len(out["cycles"]) == 3
    assert set(out["predicted"]) == {"dx_bl", "dy_bl", "dtheta_rad"}
    assert out["noise"]["trials"] == 2 and png.stat().st_size > 10_000


def test_simulating_the_joint_trajectory_matches_the_gait(planner):
    from contact_planner.execution.trajectory import gait_trajectory
    from contact_planner.model.simulate import simulate_trajectory

    robot = planner.robot
    g = planner.plan(PlanRequest(direction="lateral", contact_switches=4)).gait
    tr = gait_trajectory(robot, g, cycle_period_s=4.0, switch_duration_s=0.3, dt=0.01)
    out = simulate_trajectory(robot, tr.joint_names, tr.times, tr.positions)
    # the trajectory, like the simulator, starts at sample 0
    ref = simulate_gait(robot, g, cycles=1, steps_per_segment=16)
    ref = ref.info["cycle_single"]
    for k in ("dx_bl", "dy_bl", "dtheta_rad"):
        assert getattr(out["displacement"], k) == pytest.approx(getattr(ref, k), abs=5e-3)
    assert abs(out["displacement"].dy_bl) > 0.1


def test_the_simulate_command_reads_a_trajectory_file(planner, tmp_path):
    """`simulate --trajectory FILE.csv`: the set-points through the quasi-static model, as simulate_trajectory
    gives them; --trajectory with --gait or --switches is refused."""
    from contact_planner.execution.trajectory import gait_trajectory
    from contact_planner.execution.trajectory_csv import write_csv
    from contact_planner.model.simulate import simulate_trajectory

    robot = planner.robot
    g = planner.plan(PlanRequest(direction="lateral", contact_switches=4)).gait
    tr = gait_trajectory(robot, g, cycle_period_s=4.0, switch_duration_s=0.3, dt=0.02)
    csv = write_csv(tmp_path / "lateral.csv", tr)
    want = simulate_trajectory(robot, tr.joint_names, tr.times, tr.positions)["displacement"]
    r = run_cli("simulate", "--grid", "11", "--trajectory", str(csv), "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["trajectory"] == str(csv) and "mujoco" not in got
    assert [got["simulated"][k] for k in ("dx_bl", "dy_bl", "dtheta_rad")] == pytest.approx(
        [want.dx_bl, want.dy_bl, want.dtheta_rad], abs=1e-6)  # the CSV's 6 decimals of radians
    text = run_cli("simulate", "--grid", "11", "--trajectory", str(csv))
    assert text.returncode == 0 and f"over the trajectory ({len(tr.times)} set-points)" in text.stdout
    bad = run_cli("simulate", "--grid", "11", "--trajectory", str(csv), "--switches", "4")
    assert bad.returncode == 2 and "--trajectory replaces --gait and --switches" in bad.stderr, bad.stderr

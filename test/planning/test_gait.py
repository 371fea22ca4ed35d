"""Planned gaits: partners, serialisation, CLI, and the gains table behind the objective."""

import json

import numpy as np
import pytest
from cli_support import run_cli

from contact_planner.core.gait import Gait, rotation_partner_shape_map
from contact_planner.core.robot import load_robot
from contact_planner.planning.request import PlanRequest
from contact_planner.solvers import brute, ring_dp


@pytest.fixture(scope="module")
def hexapod(planner):
    return planner


@pytest.mark.parametrize("field", ["potential", "line"])
def test_antisymmetric_partner_mirrors_y_and_theta(hexapod, field):
    r = hexapod.plan(PlanRequest(direction="lateral", contact_switches=4, field_model=field))
    from contact_planner.core import gait as gm

    disp = hexapod.displacements(r.gait.path, field)
    lab2 = gm.mirror_labels(hexapod.robot, gm.robot_labels(hexapod.robot, r.gait))
    p = gm.predicted_displacement(disp, lab2, hexapod.robot.body_length)
    a = r.gait.predicted
    assert p.dx_bl == pytest.approx(a.dx_bl, abs=1e-9)
    assert p.dy_bl == pytest.approx(-a.dy_bl, abs=1e-9)
    assert p.dtheta_rad == pytest.approx(-a.dtheta_rad, abs=1e-9)
    assert abs(a.dy_bl) > 0.05  # the identity is not trivially 0 = 0


def _turning(hexapod, direction, pair=True):
    for k in range(2, 9):  # a gait that does turn, so that cancelling it means something
        r = hexapod.plan(PlanRequest(direction=direction, contact_switches=k, pair=pair))
        if abs(r.gait.predicted.dtheta_rad) > 0.05:
            return r
    raise AssertionError(f"no {direction} gait with K <= 8 turns by more than 0.05 rad")


def test_forward_pair_cancels_drift_and_rotation(hexapod):
    r = _turning(hexapod, "forward")
    single, pair = r.gait.predicted, r.pair_predicted
    assert abs(single.dtheta_rad) > 1e-3  # the single gait does turn
    assert abs(pair.dtheta_rad) < 1e-9
    assert abs(pair.dy_bl) < 0.2 * abs(pair.dx_bl)
    # SE(2) composition: the partner runs in a frame turned by the first gait's dtheta
    assert pair.dx_bl == pytest.approx(2 * single.dx_bl, rel=1 - np.cos(single.dtheta_rad) + 0.02)


@pytest.mark.parametrize("direction", ["lateral", "30", "120"])
def test_rotation_partner_keeps_x_y_and_flips_theta(hexapod, direction):
    r = _turning(hexapod, direction)
    a, b = r.gait.predicted, r.partner.predicted
    assert abs(a.dtheta_rad) > 0.05
    assert b.dx_bl == pytest.approx(a.dx_bl, abs=1e-9)
    assert b.dy_bl == pytest.approx(a.dy_bl, abs=1e-9)
    assert b.dtheta_rad == pytest.approx(-a.dtheta_rad, abs=1e-9)
    assert abs(r.pair_predicted.dtheta_rad) < 1e-9
    assert r.pair_predicted == a.compose(b)


@pytest.mark.parametrize("seed", range(6))
def test_a_rotation_cancelling_pair_starts_with_its_counterclockwise_gait_whatever_the_rounding(
        hexapod, monkeypatch, seed):
    """The gait and its partner are mirror images (equal gains up to rounding): which comes first (A B B A) is
    the one turning counterclockwise, not the one the table's rounding favours (noise of 1e-7 relative here;
    without the rule the order follows the noise's sign)."""
    from contact_planner.planning import planner as planner_module

    exact = planner_module.displacement_table
    rng = np.random.default_rng(seed)

    def noisy(atlas, path, field="potential"):
        d = exact(atlas, path, field)
        return d * (1 + 1e-7 * rng.standard_normal(d.shape))

    monkeypatch.setattr(planner_module, "displacement_table", noisy)
    fresh = planner_module.Planner(hexapod.robot, atlas=hexapod.atlas)  # no table in memory: the noisy one
    r = fresh.plan(PlanRequest(direction="lateral", contact_switches=4, pair=True))
    ref = hexapod.plan(PlanRequest(direction="lateral", contact_switches=4, pair=True))
    assert r.gait.predicted.dtheta_rad > 0.05 > -0.05 > r.partner.predicted.dtheta_rad
    assert r.gait.labels == ref.gait.labels and r.partner.labels == ref.partner.labels
    assert r.gait.objective == pytest.approx(r.partner.objective, rel=1e-5)


def test_centipede_rotation_map_from_its_basis():
    robot = load_robot("centipede")
    t = rotation_partner_shape_map(robot)
    r = np.array([0.3, -0.2])
    alpha = robot.basis @ r
    assert np.allclose(robot.basis @ (t @ r), -alpha[::-1])  # alpha'_q = -alpha_{n-1-q}
    assert np.linalg.det(t) == pytest.approx(-1.0)


def test_objective_is_best_sum_of_gains_over_k_arcs(hexapod):
    req = PlanRequest(direction="forward", contact_switches=3, samples=12)
    g = hexapod.gains(req)
    r = hexapod.plan(req)
    assert r.gait.objective == pytest.approx(ring_dp.solve_k(g, 3).objective)
    # brute force on a case it can afford: the 4 patterns of largest total gain on 7 samples (4^7 labellings)
    small = PlanRequest(direction="forward", contact_switches=3, samples=7)
    g7 = hexapod.gains(small)
    top = np.argsort(g7.sum(1))[-4:]
    for arcs in (1, 2, 3):
        assert ring_dp.solve_k(g7[top], arcs).objective == pytest.approx(
            brute.solve(g7[top], arcs=arcs).objective, abs=1e-12)


def test_gait_json_and_yaml_round_trip(hexapod, tmp_path):
    g = hexapod.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    for name in ("g.json", "g.yaml"):
        g.save(tmp_path / name)
        back = Gait.load(tmp_path / name)
        assert back.labels == g.labels and back.predicted == g.predicted
        assert back.switch_indices == g.switch_indices
    d = g.to_dict()
    assert len(d["arcs"]) == len(d["switch_indices"]) == 6
    with pytest.raises(ValueError):
        Gait.from_dict({"robot": "x"})


def _cli(*args):
    return run_cli(*args)


def test_cli_plan_json_and_dumped_problem(tmp_path):
    dump = tmp_path / "p.npz"
    proc = _cli("plan", "--robot", "hexapod", "--grid", "11", "--direction", "lateral", "--switches", "4",
                "--json", "--dump-problem", str(dump), "--verify", "none")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("objective", "predicted", "switch_indices", "arcs", "solver", "solve_time_s"):
        assert key in out
    assert set(out["predicted"]) == {"dx_bl", "dy_bl", "dtheta_rad"}
    with np.load(dump) as z:
        gains = z["gains"]
        assert gains.shape == (40, 48) and z["patterns"].shape == (40, 6) and z["shapes"].shape == (48, 2)
    # independent check of optimality from the dumped table: the C(M, K) search
    from contact_planner.solvers import domain_walls

    assert out["objective"] == pytest.approx(domain_walls.solve(gains, 4).objective, abs=1e-12)


@pytest.mark.parametrize("args,needle", [
    (("--robot", "nope", "--switches", "2"), "unknown robot"),
    (("--direction", "up", "--switches", "2"), "unknown direction"),
    (("--switches", "-1"), "contact_switches: must be in [0,"),
    (("--switches", "1"), "exactly one"),
    (("--switches", "100"), "samples"),
    (("--lambda", "nan"), "finite"),
])
def test_cli_bad_arguments(args, needle):
    proc = _cli("plan", "--grid", "11", *args)
    assert proc.returncode != 0
    assert needle in proc.stderr and "Traceback" not in proc.stderr


def test_cli_sweep_table():
    proc = _cli("sweep", "--robot", "hexapod,centipede", "--grid", "5", "--direction", "lateral", "--switches",
                "1..4", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"hexapod", "centipede"}
    rows = out["hexapod"]
    assert [r["switches"] for r in rows] == [1, 2, 3, 4]
    assert not rows[0]["feasible"]
    objs = [r["objective"] for r in rows[1:]]
    assert objs == sorted(objs)


def test_cli_plan_with_constraints():
    proc = _cli("plan", "--grid", "11", "--direction", "lateral", "--switches", "4", "--min-arc", "9", "--json",
                "--verify", "none")
    assert proc.returncode == 0, proc.stderr
    assert all(a["samples"] >= 9 for a in json.loads(proc.stdout)["arcs"])
    proc = _cli("plan", "--grid", "11", "--direction", "lateral", "--switches", "4", "--lift-first", "--json",
                "--verify", "none")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    legs = [set(a["stance_legs"]) for a in out["arcs"]]
    for a, b in zip(legs, legs[1:] + legs[:1], strict=True):
        assert len(a & b) >= 3 or a == b  # lift-first safe: 3 legs common to both patterns
    proc = _cli("plan", "--grid", "11", "--switches", "4", "--forbid-pattern", "L1,Q9")
    assert proc.returncode == 2 and "unknown legs" in proc.stderr


@pytest.mark.parametrize("name", ["hexapod", "centipede"])
def test_rotation_partner_map_at_the_body_velocity_level(name):
    # left-right + front-back mirror maps xi(r, rdot, I) to (-x, -y, theta); time reversal then flips
    # all three, giving the partner's (x, y, -theta)
    from contact_planner.core.gait import leg_map_front_back_lr
    from contact_planner.model import rft
    from contact_planner.model.kinematics import foot_kinematics

    robot = load_robot(name)
    t = rotation_partner_shape_map(robot)
    legmap = leg_map_front_back_lr(robot)
    rng = np.random.default_rng(7)
    r = rng.uniform(-0.8, 0.8, (50, 2))
    rdot = rng.normal(size=(50, 2))
    stance = robot.patterns[rng.integers(0, len(robot.patterns), 50)]

    def solve(rr, dd, st):
        fp = rft.foot_problem(foot_kinematics(robot, rr), dd, rft.equal_load(st), robot.friction)
        return rft.coulomb_solve(fp)[0]

    a = solve(r, rdot, stance)
    b = solve(r @ t.T, rdot @ t.T, stance[:, np.argsort(legmap)])
    assert np.abs(b - a * np.array([-1, -1, 1])).max() < 1e-7 * (1 + np.abs(a).max())

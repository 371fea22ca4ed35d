"""PlanRequest (defaults, ranges, field-named errors), ShapePath and Displacement values."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait
from contact_planner.core.path import ShapePath
from contact_planner.planning import request as rq
from contact_planner.planning.request import PlanningError, PlanRequest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def hexapod_planner(planner):
    return planner


def test_defaults_live_in_the_request():
    r = PlanRequest()
    assert (r.cycle_period_s, r.switch_duration_s, r.trajectory_dt) == (4.0, 0.4, 0.02)
    assert r.cycles == 1 and PlanRequest(pair=True).cycles == 4  # one A B B A sequence
    assert r.direction == "forward" and r.contact_switches == 6 and r.switch_penalty is None


@pytest.mark.parametrize("fields,name", [
    (dict(samples=10**6), "samples"), (dict(samples=2**31 - 1), "samples"), (dict(samples=3), "samples"),
    (dict(cycles=10**5), "cycles"), (dict(cycles=2**31 - 1), "cycles"), (dict(cycles=-5), "cycles"),
    (dict(cycle_period_s=1e6), "cycle_period_s"), (dict(switch_duration_s=1e9), "switch_duration_s"),
    (dict(cycle_period_s=float("nan")), "cycle_period_s"),
    (dict(max_rotation=1e-12), "max_rotation"), (dict(max_rotation=0.01), "max_rotation"),
    (dict(max_rotation=float("nan")), "max_rotation"), (dict(samples=240, max_rotation=0.05), "samples"),
    (dict(max_rotation=-1.0), "max_rotation"), (dict(max_drift=-0.1), "max_drift"),
    (dict(switch_penalty=float("nan")), "switch_penalty"), (dict(switch_penalty=-1.0), "switch_penalty"),
    (dict(contact_noise=0.3), "contact_noise"), (dict(contact_noise=-0.1), "contact_noise"),
    (dict(contact_switches=1), "contact_switches"), (dict(contact_switches=-1), "contact_switches"),
    (dict(contact_switches=True), "contact_switches"),
    (dict(field_model="exact"), "field_model"), (dict(load_model="heavy"), "load_model"),
    (dict(objective="per-hour"), "objective"), (dict(budget_s=-1.0), "budget_s"),
    (dict(stable_margin=2.0), "stable_margin"), (dict(trajectory_dt=0.0), "trajectory_dt"),
    (dict(direction="up"), "direction"), (dict(direction=""), "direction"),
    (dict(path="square:3"), "path"), (dict(path="circle:nan"), "path"),
    (dict(max_drift=0.1, direction="turn"), "max_drift"),
    (dict(cycles=200, cycle_period_s=100.0, trajectory_dt=0.001), "cycles"),  # the set-point cap
    (dict(min_arc=0), "min_arc"), (dict(constraint_method="fast"), "constraint_method"),
])
def test_out_of_range_fields_are_refused_by_name(fields, name):
    with pytest.raises(PlanningError) as exc:
        PlanRequest(**fields)
    assert str(exc.value).startswith(f"{name}:"), str(exc.value)
    assert "--" not in str(exc.value)  # field names, not CLI flags


def test_long_strings_are_bounded_and_quoted_short():
    with pytest.raises(PlanningError) as exc:
        PlanRequest(direction="x" * 1_000_000)
    assert len(str(exc.value)) < 200 and str(exc.value).startswith("direction:")
    with pytest.raises(PlanningError) as exc:
        PlanRequest(robot="r" * (rq.MAX_STRING_CHARS + 1))
    assert len(str(exc.value)) < 200


def test_from_fields_treats_zero_and_empty_as_default():
    class Msg:  # a ROS request / goal with every field at its zero value
        robot = direction = field_model = path = load_model = objective = ""
        contact_switches = samples = cycles = 0
        switch_penalty = max_rotation = max_drift = contact_noise = cycle_period_s = switch_duration_s = 0.0
        stable_margin = budget_s = 0.0
        pair = stable = from_library = publish = full_response = False
        gait_json = ""

    r = PlanRequest.from_fields(Msg())
    assert r == PlanRequest()  # the empty request is the default gait, not a 0-switch plan
    m0 = Msg()
    m0.direction = "lateral"
    assert PlanRequest.from_fields(m0).contact_switches == 0  # named fields: 0 switches is one pattern all round
    assert PlanRequest.from_fields(Msg(), {"cycles": rq.DEFAULT_EXECUTE_CYCLES}).cycles == 5
    m = Msg()
    m.switch_penalty, m.direction = -1.0, "lateral"
    with pytest.raises(PlanningError, match="^switch_penalty:"):
        PlanRequest.from_fields(m)  # refused, not planned as if absent
    m.switch_penalty, m.max_rotation = 0.0, float("nan")
    with pytest.raises(PlanningError, match="^max_rotation:"):
        PlanRequest.from_fields(m)
    got = PlanRequest.from_fields({"direction": "lateral", "contact_switches": 4, "pair": True, "cycles": 0})
    assert (got.direction, got.contact_switches, got.pair, got.cycles) == ("lateral", 4, True, 4)


def test_circle_path_samples_and_velocity():
    p = ShapePath.circle(0.5, 8)
    tau = np.array([0.0, np.pi / 2])
    assert np.allclose(p.shapes(tau), [[0.0, 0.5], [0.5, 0.0]])  # r = R (sin tau, cos tau)
    assert np.allclose(p.velocity(tau), [[0.5, 0.0], [0.0, -0.5]])
    assert p.shapes().shape == (8, 2) and p.is_centred_circle
    assert np.allclose(p.max_abs(), [0.5, 0.5])


@pytest.mark.parametrize("path", [
    ShapePath.circle(0.4, 12, (0.1, -0.2)), ShapePath.ellipse(0.5, 0.3, 16, (0.0, 0.1), 0.4),
    ShapePath.fourier([(0.1, 0.3, 0.2, -0.1), (0.05, 0.0, 0.0, 0.02)], 20),
])
def test_velocity_is_the_derivative_and_dicts_round_trip(path):
    tau = np.linspace(0, 2 * np.pi, 50)
    h = 1e-6
    num = (path.shapes(tau + h) - path.shapes(tau - h)) / (2 * h)
    assert np.abs(num - path.velocity(tau)).max() < 1e-8
    assert ShapePath.from_dict(json.loads(json.dumps(path.to_dict()))) == path
    dense = path.shapes(np.linspace(0, 2 * np.pi, 20001))
    assert np.allclose(path.max_abs(), np.abs(dense).max(0), atol=1e-6)
    assert not path.is_centred_circle


def test_ellipse_spec_in_degrees():
    e = ShapePath.from_spec("ellipse:60,30,10,0,90", 24)
    tau = np.array([0.0, np.pi / 2])
    # Rot(90 deg) (a sin, b cos) + c: tau 0 -> (-b, 0) + c, tau pi/2 -> (0, a) + c
    expect = np.radians([[-30 + 10, 0.0], [10, 60]])
    assert np.allclose(e.shapes(tau), expect)
    assert ShapePath.from_spec("circle:60", 48) == ShapePath.circle(math.radians(60), 48)
    with pytest.raises(ValueError):
        ShapePath.from_spec("circle:60,1", 48)


def test_fourier_spec_inline_and_from_a_gait_file(tmp_path):
    """fourier:C1,S1,C2,S2[,...][;c1,c2] (degrees) and, on the command line, fourier:FILE naming a gait file:
    the path is the file's, resampled to the request's samples; a request never reads a file."""
    f = ShapePath.from_spec("fourier:10,50,40,-5,0,8,3,0;5,-2", 36)
    assert f.kind == "fourier" and f.samples == 36
    assert np.allclose(np.degrees(f.harmonics), [[10, 50, 40, -5], [0, 8, 3, 0]]) and np.allclose(
        np.degrees(f.centre), [5, -2])
    for p in (f, ShapePath.circle(math.radians(55), 48, (0.1, -0.05)),
              ShapePath.ellipse(0.9, 0.4, 24, (0.0, 0.1), 0.3)):
        q = ShapePath.from_spec(p.to_spec(), p.samples)
        assert q.kind == p.kind and np.allclose(q.shapes(), p.shapes(), atol=1e-10)
    gait_file = ROOT / "config" / "gaits" / "hexapod-lateral-free.json"
    stored = ShapePath.from_dict(json.loads(gait_file.read_text())["path"])
    spec = ShapePath.spec_from_file(f"fourier:{gait_file}")
    assert spec.startswith("fourier:") and len(spec) <= rq.MAX_PATH_CHARS
    assert np.allclose(ShapePath.from_spec(spec, stored.samples).shapes(), stored.shapes(), atol=1e-10)
    assert ShapePath.spec_from_file("circle:60") == "circle:60"  # not a file spec: unchanged
    bad = tmp_path / "nopath.yaml"
    bad.write_text("just: text\n")
    with pytest.raises(ValueError, match="missing or malformed|no path"):
        ShapePath.spec_from_file(f"fourier:{bad}")
    with pytest.raises(ValueError):  # the planner side: a file name is not a spec
        ShapePath.from_spec(f"fourier:{gait_file}", 48)
    with pytest.raises(ValueError):
        ShapePath.from_spec("fourier:10,50,40", 48)  # not 4 numbers per harmonic


def test_displacement_compose_is_the_se2_product():
    def mat(d):
        c, s = math.cos(d.dtheta_rad), math.sin(d.dtheta_rad)
        return np.array([[c, -s, d.dx_bl], [s, c, d.dy_bl], [0, 0, 1]])

    a, b = Displacement(0.3, -0.1, 0.7), Displacement(-0.2, 0.25, -0.4)
    ab = a.compose(b)
    m = mat(a) @ mat(b)
    assert np.allclose([ab.dx_bl, ab.dy_bl], m[:2, 2]) and ab.dtheta_rad == pytest.approx(1.1 - 0.8)
    assert np.allclose(mat(a.compose(a.inverse())), np.eye(3))
    assert Displacement.from_dict(ab.to_dict()) == ab


def test_old_gait_files_with_radius_still_load(tmp_path):
    old = {"robot": "hexapod", "direction": "lateral", "field_model": "potential", "samples": 4,
           "radius_rad": 1.0, "legs": ["L1"], "patterns": [[True]], "labels": [0, 0, 0, 0],
           "predicted": {"dx_bl": 0.1, "dy_bl": 0.2, "dtheta_rad": 0.0}, "objective": 0.1, "solver": "x",
           "solve_time_s": 0.0}
    g = Gait.from_dict(old)
    assert g.path == ShapePath.circle(1.0, 4) and g.predicted == Displacement(0.1, 0.2, 0.0)
    back = Gait.from_dict(json.loads(g.to_json()))
    assert back.path == g.path and back.to_dict()["radius_rad"] == 1.0


@pytest.mark.parametrize("seed", range(5))
def test_every_fourier_spec_fits_a_request_and_longer_paths_are_refused(seed):
    rng = np.random.default_rng(seed)
    scale = rng.choice([1e-7, 1e-3, 1.0], size=(8, 4))  # tiny and large coefficients: the longest numbers
    p = ShapePath.fourier(-rng.uniform(0.1, 1.0, (8, 4)) * scale, 48, (-1e-6, -0.3))
    spec = p.to_spec()
    assert len(spec) <= rq.MAX_PATH_CHARS
    assert PlanRequest(path=spec).path == spec
    with pytest.raises(PlanningError, match=f"at most {rq.MAX_PATH_CHARS} characters"):
        PlanRequest(path=spec + "," + "1" * (rq.MAX_PATH_CHARS - len(spec)))


@pytest.mark.parametrize("fields,name", [
    (dict(direction="1e300"), "direction"), (dict(direction="1e2"), "direction"), (dict(direction="３０"), "direction"),
    (dict(direction="٣٠"), "direction"), (dict(direction="3_0"), "direction"), (dict(direction="inf"), "direction"),
    (dict(direction="nan"), "direction"), (dict(direction="400"), "direction"), (dict(direction="0x1e"), "direction"),
    (dict(path="circle:٦٠"), "path"), (dict(path="circle:6_0"), "path"), (dict(path="circle:1e300"), "path"),
    (dict(path="circle:６０"), "path"), (dict(path="circle:6e1"), "path"), (dict(path="circle:infinity"), "path"),
    (dict(path="ellipse:60,30,0,0,1e3"), "path"), (dict(path="circle:60,٠,0"), "path"),
    (dict(path="fourier:1,2,3,4;1e1,0"), "path"), (dict(path="circle:361"), "path"),
])
def test_numbers_in_strings_are_plain_ascii_decimals_within_range(fields, name):
    with pytest.raises(PlanningError, match=f"^{name}:"):
        PlanRequest(**fields)


def test_plain_decimals_are_read_as_before():
    from contact_planner.core.direction import direction_weights

    for text, deg in (("30", 30.0), ("-12.5", -12.5), (" +.5 ", 0.5), ("360", 360.0), ("heading:45.", 45.0)):
        w = direction_weights(text)
        assert w[0] == pytest.approx(math.cos(math.radians(deg))) and w[1] == pytest.approx(math.sin(math.radians(deg)))
    assert ShapePath.from_spec("circle:60.5,-1,+2", 8) == ShapePath.circle(math.radians(60.5), 8,
                                                                           (math.radians(-1), math.radians(2)))


@pytest.mark.parametrize("seed", range(8))
def test_to_spec_writes_plain_decimals_that_read_back(seed):
    rng = np.random.default_rng(seed)
    p = ShapePath.fourier(rng.normal(0, 1, (3, 4)) * rng.choice([1e-9, 1e-4, 1.0], size=(3, 4)), 24,
                          tuple(rng.normal(0, 0.1, 2)))
    spec = p.to_spec()
    assert "e" not in spec.split(":", 1)[1]  # 1e-09 would be refused by the strict reader
    back = ShapePath.from_spec(spec, 24)
    assert np.abs(back.shapes() - p.shapes()).max() < 1e-9


def test_one_set_point_cap_the_drivers_checked_before_any_work():
    from hexapod_driver.motion import DEFAULT_MAX_POINTS

    assert rq.MAX_TRAJECTORY_POINTS == DEFAULT_MAX_POINTS == 100_000
    # issue 20's request: about 198 000 set-points passed the former 200 000 cap and the driver refused it
    fields = dict(cycles=99, cycle_period_s=40.0, trajectory_dt=0.02, contact_switches=0)
    with pytest.raises(PlanningError, match="^cycles: .*driver's cap is 100000"):
        PlanRequest(**fields)
    assert PlanRequest(**{**fields, "cycles": 49}).max_trajectory_points() <= DEFAULT_MAX_POINTS


@pytest.mark.parametrize("seed", range(6))
def test_the_set_point_bound_is_an_upper_bound_of_the_trajectory(seed, hexapod_planner):
    from contact_planner.execution.executed_plan import build_execution

    rng = np.random.default_rng(seed)
    req = PlanRequest(direction=str(rng.choice(["forward", "lateral", "30"])),
                      contact_switches=int(rng.choice([0, 2, 4, 6])), cycles=int(rng.integers(1, 6)),
                      pair=bool(rng.integers(2)), cycle_period_s=float(rng.uniform(0.5, 6)),
                      switch_duration_s=float(rng.choice([0.0, 0.13, 0.4, 1.1])),
                      trajectory_dt=float(rng.uniform(0.005, 0.1)), report_true_model=False)
    ex = build_execution(hexapod_planner.robot, hexapod_planner.plan(req))
    n = len(ex.trajectory.times)
    assert n <= req.max_trajectory_points() <= n + 2 * req.cycles * (req.contact_switches + 1) * (
        2 * max(1, math.ceil(req.switch_duration_s / 2 / req.trajectory_dt)) + 1)


def test_the_work_of_a_request_is_bounded_before_computing(hexapod_planner):
    import time

    t0 = time.perf_counter()
    with pytest.raises(PlanningError, match="^contact_noise: .*64 stance sets.*at most 240 samples"):
        hexapod_planner.plan(PlanRequest(contact_noise=0.2, samples=720))  # measured 50.8 s and 230 MB before
    with pytest.raises(PlanningError, match="^samples: 794 contact patterns x 720 samples.*at most 75 samples"):
        rq.check_work(PlanRequest(samples=720), 794, 720)  # the centipede
    assert time.perf_counter() - t0 < 2.0
    rq.check_work(PlanRequest(samples=720), 40, 720)  # the hexapod's whole range stays open
    rq.check_work(PlanRequest(), 794, 60)  # the centipede's default

"""The true model's physical defaults: static loads, the stability margin, the rotation bound, indeterminate
stances avoided, and search budgets that count evaluations (issue 18, plans the physics confirms)."""

import math
import multiprocessing
import os
import signal
import time
from dataclasses import replace

import numpy as np
import pytest

from contact_planner.core.gait import Gait, robot_labels
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotConfigError, load_robot, robot_from_dict
from contact_planner.model import indeterminate as ind
from contact_planner.model import loads
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning import path_refine
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import DEFAULT_MAX_ROTATION, PlanningError, PlanRequest
from contact_planner.planning.true_dispatch import true_settings
from contact_planner.planning.true_model import TrueModelPlanner
from hexapod_driver.robot_file import config_dir, read_yaml

LATERAL_FREE = config_dir() / "gaits" / "hexapod-lateral-free.json"
VALLEY_STANCE = ("L1", "R1", "L3", "R3")
VALLEY_ARC = range(44, 48)  # the stored lateral free gait's arc 40-51 of L1 R1 L3 R3: its flat valley


@pytest.fixture(scope="module")
def robot():
    return load_robot("hexapod")


@pytest.fixture()
def library_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTACT_PLANNER_CACHE", str(tmp_path))
    return tmp_path


def pattern(robot, names):
    row = np.array([n in names for n in robot.leg_names])
    return int(np.flatnonzero((robot.patterns == row).all(1))[0])


# ------------------------------------------------------------------ static loads
@pytest.mark.parametrize("load", ["static", "equal", None])
def test_robot_yaml_accepts_static_and_equal_loads_and_static_is_the_default(load):
    data = read_yaml(config_dir() / "hexapod.yaml")
    if load is None:
        data.pop("load")
    else:
        data["load"] = load
    assert robot_from_dict(data).load_model == (load or "static")


def test_robot_yaml_refuses_an_unknown_load_model_naming_both():
    data = read_yaml(config_dir() / "hexapod.yaml")
    data["load"] = "heavy"
    with pytest.raises(RobotConfigError, match="load.*'static'.*'equal'.*'heavy'"):
        robot_from_dict(data)


def test_the_true_model_plans_with_static_loads_by_default_and_equal_on_request(planner, library_dir):
    base = dict(direction="lateral", contact_switches=4, field_model="true", samples=16)
    assert load_robot("hexapod").load_model == "static"  # the shipped YAML says so
    default = planner.plan(PlanRequest(**base)).gait
    equal = planner.plan(PlanRequest(**base, load_model="equal")).gait
    assert default.notes["true_model"]["loads"] == "static"
    assert equal.notes["true_model"]["loads"] == "equal"
    # each gait's prediction is its own load model's simulation (simulate --gait replays with the gait's loads)
    for g in (default, equal):
        replay = Gait.from_dict(g.to_dict())
        sim = simulate_gait(planner.robot, replay, cycles=1).info["cycle_single"]
        assert sim.dy_bl == pytest.approx(g.predicted.dy_bl, abs=1e-4)
    assert simulate_gait(planner.robot, replace(Gait.from_dict(default.to_dict()), notes={}),
                         cycles=1).info["cycle_single"].dy_bl != pytest.approx(default.predicted.dy_bl, abs=1e-3)
    # the fast models stay the paper's: equal loads (their atlas), no static request there
    assert "loads" not in planner.plan(PlanRequest(direction="lateral", contact_switches=4)).gait.notes["true_model"]


def test_cli_load_model_flag_still_reaches_the_true_model(capsys, library_dir):
    import json

    from contact_planner import cli

    for flag in ("equal", "static"):
        rc = cli.main(["plan", "--model", "true", "--direction", "lateral", "--switches", "4", "--samples", "16",
                       "--grid", "11", "--load-model", flag, "--verify", "none", "--json"])
        assert rc == 0
        out = json.loads(capsys.readouterr().out)
        assert out["notes"]["true_model"]["loads"] == flag
        assert "verified" not in out  # --verify none


@pytest.mark.parametrize("seed", range(3))
def test_static_shares_used_by_the_planner_sum_to_the_weight_and_balance_the_moment(robot, seed):
    """load_shares (what the friction balance gets) on statically stable stances: the balance itself, and no
    foot pulls (the minimum-norm shares of four or more feet can be negative with the CoM inside)."""
    from contact_planner.model.kinematics import foot_kinematics

    rng = np.random.default_rng(seed)
    pos = foot_kinematics(robot, rng.uniform(-1.0, 1.0, size=(200, 2))).pos
    stance = robot.patterns[rng.integers(len(robot.patterns), size=200)]
    ok = loads.stability_margin(pos, stance) > 1e-3
    assert ok.sum() > 50
    w = loads.balanced_loads(pos[ok], stance[ok])
    assert np.abs(w.sum(-1) - 1).max() < 1e-9
    assert np.abs((w[..., None] * pos[ok]).sum(-2)).max() < 1e-9
    assert w.min() >= -1e-12 and np.all(w[~stance[ok]] == 0)
    assert (loads.static_loads(pos[ok], stance[ok]).min(-1) < -1e-3).any()  # what the active set fixes
    # the friction balance's shares: the same, each stance foot kept at least TIPPING_SHARE
    shares = loads.load_shares(robot, pos[ok], stance[ok], "static")
    assert np.abs(shares.sum(-1) - 1).max() < 1e-9
    assert np.abs(shares - w).max() <= 2 * loads.TIPPING_SHARE


# ------------------------------------------------------------------ the stability margin
def test_default_margin_is_the_documented_formula_of_the_mujoco_geometry(robot):
    """margin = 0.5 z_c h_lift / track; the foot lift is the MuJoCo world's own (its foot lifted by the swing)."""
    import mujoco

    from contact_planner.physics.mjcf import robot_mjcf

    model = mujoco.MjModel.from_xml_string(robot_mjcf(robot)[0])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    foot = model.geom("foot_L2").id
    z_down = data.geom_xpos[foot][2]
    data.qpos[model.jnt_qposadr[model.joint("leg_L2").id]] = math.radians(35.0)
    mujoco.mj_forward(model, data)
    lift = data.geom_xpos[foot][2] - z_down
    assert loads.foot_lift_m(robot) == pytest.approx(lift, abs=1e-6)
    z_c = robot.physics.foot_radius_m + robot.physics.leg_drop_m
    assert loads.default_margin(robot) == pytest.approx(0.5 * z_c * lift / (2 * robot.leg_length), abs=1e-4)
    assert 0.009 <= loads.default_margin(robot) <= 0.013  # about 1 cm for the hexapod
    data = read_yaml(config_dir() / "hexapod.yaml")
    data["stable_margin_m"] = 0.02
    assert loads.default_margin(robot_from_dict(data)) == 0.02  # the YAML parameter


def _tripods(tmp_margin=None):
    """The hexapod with only its two tripods (mirror pair), and a YAML margin."""
    data = read_yaml(config_dir() / "hexapod.yaml")
    data["contacts"]["patterns"] = [["L1", "R2", "L3"], ["R1", "L2", "R3"]]
    if tmp_margin is not None:
        data["stable_margin_m"] = float(tmp_margin)
    return robot_from_dict(data)


@pytest.mark.parametrize("side", [-1, +1])
def test_a_stance_on_the_margins_edge_is_kept_inside_and_refused_outside_by_default(side):
    """Tripods on a small circle: their CoM margin is m0 (to 1e-4 m) all along. With the robot's margin a
    hair below m0 the default true plan keeps them; a hair above, the same request is refused."""
    robot = _tripods()
    path = ShapePath.circle(math.radians(2.0), 8)
    seg = loads.segment_margins(robot, path)
    lo, hi = float(seg.min()), float(seg.max())
    assert hi - lo < 1e-3 and lo > 0.02  # both tripods sit at the same margin, about 2.5 cm
    edge = _tripods(lo - 1e-5 if side < 0 else hi + 1e-5)
    req = PlanRequest(direction="lateral", contact_switches=2, field_model="true", samples=8, path="circle:2")
    assert true_settings(edge, req).stable == pytest.approx(edge.stable_margin_m)  # the default applies
    p = Planner(edge, grid=11)
    if side < 0:
        g = p.plan(req).gait
        assert g.notes["true_model"]["stability"]["min_margin_m"] >= edge.stable_margin_m - 1e-4
    else:
        with pytest.raises(PlanningError, match="statically stable with margin"):
            p.plan(req)
        off = p.plan(req.with_(stable=False))  # the check switched off: planned
        assert off.gait.notes["true_model"]["stable_margin_m"] is None


def test_stable_zero_and_off_keep_their_meaning(robot):
    base = PlanRequest(direction="lateral", field_model="true")
    assert true_settings(robot, base).stable == loads.default_margin(robot)
    assert true_settings(robot, base.with_(stable=True, stable_margin=0.0)).stable == 0.0
    assert true_settings(robot, base.with_(stable=False)).stable is None
    # the messages: false is the default, stable_off switches it off, stable true with margin 0 is margin 0
    assert PlanRequest.from_fields({"stable": False}).stable is None
    assert PlanRequest.from_fields({"stable_off": True}).stable is False
    assert PlanRequest.from_fields({"stable": True, "stable_margin": 0.0}).stable_margin == 0.0
    assert PlanRequest.from_fields({"stable_margin": 0.0}).stable_margin is None


# ------------------------------------------------------------------ the rotation bound
def test_rotation_bound_defaults_for_travel_directions_on_both_request_paths(robot):
    for d in ("forward", "lateral", "30"):
        assert true_settings(robot, PlanRequest(direction=d)).max_rotation == DEFAULT_MAX_ROTATION
        # /plan_gait and the actions: max_rotation 0 is the default
        assert true_settings(robot, PlanRequest.from_fields({"direction": d, "max_rotation": 0.0})).max_rotation \
            == DEFAULT_MAX_ROTATION
    assert true_settings(robot, PlanRequest(direction="turn")).max_rotation is None  # a rotation target
    assert true_settings(robot, PlanRequest(direction="lateral", max_rotation=2 * math.pi)).max_rotation is None
    assert true_settings(robot, PlanRequest(direction="lateral", max_rotation=0.1)).max_rotation == 0.1


def test_a_straight_request_without_a_bound_stays_within_it_and_2pi_is_unbounded(planner, library_dir):
    """Lateral K 6 on the default circle, equal loads and no stability check (the old physics): unbounded it
    turns more than 0.05 rad per cycle; by default it is bounded (simulated), and 2 pi gives the unbounded plan."""
    base = dict(direction="lateral", contact_switches=6, field_model="true", samples=24, load_model="equal",
                stable=False)
    default = planner.plan(PlanRequest(**base)).gait
    sim = simulate_gait(planner.robot, default, cycles=1).info["cycle_single"]
    assert abs(sim.dtheta_rad) <= DEFAULT_MAX_ROTATION
    free = planner.plan(PlanRequest(**base, max_rotation=2 * math.pi)).gait
    tp = TrueModelPlanner(planner.robot)
    unbounded = tp.plan(planner.path(PlanRequest(**base)), "lateral", 6, None, loads="equal")
    assert np.array_equal(robot_labels(planner.robot, free), unbounded.labels)  # the same gait
    assert free.predicted.dtheta_rad == pytest.approx(unbounded.simulated["dtheta_rad"], abs=1e-9)
    assert abs(free.predicted.dtheta_rad) > DEFAULT_MAX_ROTATION
    assert free.notes["true_model"]["rotation_bound"] is None
    assert default.notes["true_model"]["rotation_bound"] == DEFAULT_MAX_ROTATION


# ------------------------------------------------------------------ indeterminate stances
def test_the_four_foot_valley_of_the_stored_lateral_gait_is_detected_and_resolved(robot):
    """L1 R1 L3 R3 over segments 44-47 of config/gaits' lateral free path: under equal loads a flat valley
    (the issue measured dx -0.050..+0.055 BL, rotation 0.003..0.064 rad over the arc); both ends of the valley
    dissipate as little as the solver's answer (to 1e-6); static loads leave at most a fifth of it."""
    from contact_planner.model import rft
    from contact_planner.model.kinematics import foot_kinematics

    g = Gait.load(LATERAL_FREE)
    path = g.path
    k = pattern(robot, VALLEY_STANCE)
    assert all(robot_labels(robot, g)[j] == k for j in VALLEY_ARC)
    labels = np.full(path.samples, k)
    eq = ind.label_valleys(robot, path, labels, "equal")
    st = ind.label_valleys(robot, path, labels, "static")
    arc = list(VALLEY_ARC)
    assert eq[arc, 0].sum() > 0.08 and eq[arc, 2].sum() > 0.04  # BL, rad over the arc
    assert ind.indeterminate_mask(eq[arc]).all()
    assert st[arc, 0].sum() < 0.2 * eq[arc, 0].sum() and st[arc, 2].sum() < 0.2 * eq[arc, 2].sum()
    # the valley is real: its ends balance the forces as well as the solution does (exact dissipation)
    tau = np.array([2 * np.pi * (45 + 0.5) / path.samples])
    kin = foot_kinematics(robot, path.shapes(tau))
    stance = robot.patterns[k][None]
    fp = rft.foot_problem(kin, path.velocity(tau), loads.load_shares(robot, kin.pos, stance, "equal"), robot.friction)
    xi, _ = rft.coulomb_solve(fp)
    lo, hi = ind.valley(fp, xi, robot.body_length / 2)
    d = [float(ind.dissipation_exact(fp, x)[0]) for x in (xi, lo, hi)]
    assert max(d) <= d[0] * (1 + 1.01 * ind.VALLEY_TOL)
    assert np.abs(hi - lo).max() > 10 * np.abs(xi).max() * 1e-2
    # a determinate stance (tripod L1 R2 L3) has no valley
    tri = ind.label_valleys(robot, path, np.full(path.samples, pattern(robot, ("L1", "R2", "L3"))), "equal")
    assert not ind.indeterminate_mask(tri[arc]).any()


def test_planning_avoids_the_indeterminate_cells_never_leaving_them_to_the_tie_break(robot):
    g = Gait.load(LATERAL_FREE)
    k = pattern(robot, VALLEY_STANCE)
    tp = TrueModelPlanner(robot)
    old = tp.plan(g.path, "lateral", 6, 0.05, loads="equal", determinate=False)  # the stored gait's plan
    assert all(old.labels[j] == k for j in VALLEY_ARC)
    new = tp.plan(g.path, "lateral", 6, 0.05, loads="equal")
    rep = new.info["indeterminate"]
    assert {(k, j) for j in VALLEY_ARC} <= {tuple(c) for c in rep["cells_avoided"]}
    assert not rep["left"] and not any(new.labels[j] == k for j in VALLEY_ARC)
    assert not ind.indeterminate_mask(ind.label_valleys(robot, new.path, new.labels, "equal")).any()
    static = tp.plan(g.path, "lateral", 6, 0.05, loads="static")  # the default load model: nothing to avoid
    assert not static.info["indeterminate"]["left"]


# ------------------------------------------------------------------ budgets in evaluations
def _search_outcome(plan, rep) -> tuple:
    """What must not depend on the machine's load: the evaluations used, the cap, the travel, labels and path."""
    return (rep["evaluations_used"], rep["capped"], plan.along_bl, plan.labels.tolist(),
            np.concatenate(plan.path.coefficients()).tolist())


def _search_child(robot, kw, conn) -> None:
    t0 = time.perf_counter()
    plan, rep = path_refine.optimise(TrueModelPlanner(robot), **kw)
    conn.send((_search_outcome(plan, rep), time.perf_counter() - t0))
    conn.close()


def test_the_same_evaluation_budget_gives_the_same_gait_on_an_idle_and_a_loaded_machine(robot):
    """The loaded search runs in a process stopped (SIGSTOP) for 0.15 s in every 0.3 s: its wall clock is about
    twice the idle search's, its gait must be the same. (Stalls, not busy loops beside it: the search loses
    real time at random points of its work, and no CPU is burnt beside the other tests.)"""
    kw = dict(direction="lateral", switches=4, max_rotation=0.05, stable=loads.default_margin(robot),
              loads="static", samples=16, budget=12, progress=False)
    t0 = time.perf_counter()
    idle = _search_outcome(*path_refine.optimise(TrueModelPlanner(robot), **kw))
    t_idle = time.perf_counter() - t0
    ours, theirs = multiprocessing.Pipe(duplex=False)
    child = multiprocessing.Process(target=_search_child, args=(robot, kw, theirs), daemon=True)
    child.start()
    stalled = 0.0
    try:
        while not ours.poll(0.15) and child.is_alive():
            os.kill(child.pid, signal.SIGSTOP)
            time.sleep(0.15)
            os.kill(child.pid, signal.SIGCONT)
            stalled += 0.15
        loaded, t_loaded = ours.recv()
    finally:
        if child.is_alive():
            os.kill(child.pid, signal.SIGCONT)
        child.join(30)
        if child.is_alive():
            child.kill()
    assert idle[0] == loaded[0] <= 12 and not idle[1] and not loaded[1]
    assert loaded == idle
    assert stalled > max(1.0, 0.2 * t_loaded)  # the loaded search did lose real time (about half its wall clock)
    print(f"\nthe search: {t_idle:.1f} s idle, {t_loaded:.1f} s with {stalled:.1f} s of stalls")


def test_a_wall_clock_cap_stops_the_search_and_says_so(robot):
    tp = TrueModelPlanner(robot)
    _, rep = path_refine.optimise(tp, "lateral", 4, 0.05, loads="static", samples=16, budget=10_000, budget_s=1e-3,
                                  progress=False)
    assert rep["capped"] and rep["evaluations_used"] < 10_000

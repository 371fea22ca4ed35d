"""physics.refine: a gait's path tuned on MuJoCo rollouts (labels kept), and `plan --refine mujoco`."""

import json
import math

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, robot_labels
from contact_planner.core.limits import admissibility
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import load_robot
from contact_planner.physics import refine as mjr
from contact_planner.physics.rollout import CycleMetrics, PhysicsRun
from contact_planner.planning.path_refine import stance_margins
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanningError, PlanRequest
from contact_planner.reports.true_model_report import gaits_dir

pytest.importorskip("mujoco")

LATERAL = math.pi / 2


def _run(dx, dy, dtheta, tilt=1.0, lifted=0.0, tipped=False) -> PhysicsRun:
    d = Displacement(dx, dy, dtheta)
    c = CycleMetrics(displacement=d, max_tilt_deg=tilt, lifted_loaded_share=lifted, lifted_load_mean=0.0,
                     belly_contact_share=0.0, slip_mm_s=0.0, saturation_share=0.0, load_error_equal=0.0,
                     load_error_static=0.0, tipped=tipped)
    return PhysicsRun(cycles=[c], per_cycle=d, track=np.zeros((1, 4)), ideal=False, wall_s=0.0, physics_steps=0)


def test_outcome_measures_travel_against_the_request():
    o = mjr.outcome(_run(0.1, 0.5, -0.02), LATERAL)
    assert o.along_bl == pytest.approx(0.5) and o.off_bl == pytest.approx(-0.1)
    assert o.heading_error_deg == pytest.approx(math.degrees(math.atan2(0.5, 0.1)) - 90)
    assert mjr.outcome(_run(0.6, -0.06, 0.0), 0.0).heading_error_deg == pytest.approx(
        math.degrees(math.atan2(-0.06, 0.6)))


@pytest.mark.parametrize("change, meets", [
    ({}, True), ({"dtheta": 0.049}, True), ({"dtheta": -0.051}, False), ({"dx": 0.5 * math.tan(math.radians(5.2))},
                                                                           False),
    ({"dx": 0.5 * math.tan(math.radians(4.8))}, True), ({"tilt": 4.9}, True), ({"tilt": 5.1}, False),
    ({"lifted": 0.01}, False), ({"tipped": True}, False)])
def test_meets_every_bound_of_the_targets_on_both_sides(change, meets):
    kw = {"dx": 0.0, "dy": 0.5, "dtheta": 0.0, **change}
    o = mjr.outcome(_run(kw.pop("dx"), kw.pop("dy"), kw.pop("dtheta"), **kw), LATERAL)
    assert o.meets(0.05) is meets


def test_score_is_the_travel_within_the_goals_and_less_beyond():
    straight = mjr.outcome(_run(0.0, 0.5, 0.01, tilt=1.0), LATERAL)
    assert mjr.score(straight, 0.05) == pytest.approx(0.5)  # inside every goal: the travel itself
    turning = mjr.outcome(_run(0.0, 0.5, 0.08), LATERAL)
    off = mjr.outcome(_run(0.5 * math.tan(math.radians(8)), 0.5, 0.0), LATERAL)
    tilted = mjr.outcome(_run(0.0, 0.5, 0.0, tilt=4.0), LATERAL)
    loaded = mjr.outcome(_run(0.0, 0.5, 0.0, lifted=0.1), LATERAL)
    for worse in (turning, off, tilted, loaded):
        assert mjr.score(worse, 0.05) < mjr.score(straight, 0.05)
    assert mjr.score(turning, 0.05) == pytest.approx(0.5 - mjr.W_ROTATION * (0.08 - mjr.ROTATION_SHARE * 0.05))


@pytest.fixture(scope="module")
def hexapod():
    return load_robot("hexapod")


@pytest.fixture(scope="module")
def start_gait(hexapod):
    """A statically stable free-path gait (the start of the stored forward MuJoCo gait)."""
    g = Gait.load(gaits_dir() / "hexapod-forward-mujoco.json")
    return mjr.with_path(g, ShapePath.from_dict(g.notes["true_model"]["mujoco_refine"]["start_path"]))


def test_refine_is_deterministic_never_worse_and_inside_the_limits(hexapod, start_gait):
    kw = {"max_rotation": 0.05, "stable": 0.01, "evaluations": 3, "popsize": 2}
    a, ra = mjr.refine(hexapod, start_gait, 0.0, progress=False, **kw)
    b, rb = mjr.refine(hexapod, start_gait, 0.0, progress=False, **kw)
    assert ra["rollouts"] == 3 and ra["scores"] == rb["scores"]
    assert a.path.to_dict() == b.path.to_dict()  # same start, seed and budget: the same gait
    assert ra["result_score"] >= ra["start_score"]
    assert a.labels == start_gait.labels and a.patterns == start_gait.patterns
    assert admissibility(hexapod, a.path, 4.0, limit_margin_deg=0.0)["ok"]
    labels = robot_labels(hexapod, a)
    floor = min(float(stance_margins(hexapod, [start_gait.path], labels).min()), 0.01) - mjr.MARGIN_GIVE * 0.01
    assert float(stance_margins(hexapod, [a.path], labels).min()) >= floor - 1e-9


def test_refine_refuses_a_budget_that_is_not_a_positive_count(hexapod, start_gait):
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="evaluation"):
            mjr.refine(hexapod, start_gait, 0.0, evaluations=bad, progress=False)


def test_refine_refuses_what_it_cannot_refine(capsys):
    base = ["plan", "--direction", "forward", "--switches", "4", "--grid", "11"]
    for argv in (base + ["--refine", "mujoco"],  # a fast-model gait
                 base + ["--model", "true", "--refine", "mujoco", "--refine-evaluations", "0"],
                 base + ["--model", "true", "--refine-evaluations", "5"]):  # a budget without --refine
        assert cli.main(argv) == 2
        assert "--refine" in capsys.readouterr().err
    planner = Planner("hexapod", grid=11)
    request = PlanRequest(direction="forward", contact_switches=4)
    with pytest.raises(PlanningError, match="true-model plans"):
        mjr.refine_result(planner, request, planner.plan(request))
    with pytest.raises(PlanningError, match="expected one of"):
        mjr.refine_result(planner, request, planner.plan(request), mode="cma")


def test_plan_refine_mujoco_returns_the_refined_gait_as_mujoco_plays_it(capsys):
    rc = cli.main(["plan", "--model", "true", "--direction", "forward", "--switches", "4", "--stable", "0.01",
                   "--load-model", "static", "--max-rotation", "0.05", "--refine", "mujoco",
                   "--refine-evaluations", "2", "--verify", "check", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    mr = out["notes"]["true_model"]["mujoco_refine"]
    assert out["solver"].endswith("+mujoco") and mr["rollouts"] == 2
    # the gait returned is the one the refinement measured: --verify replays it to the same numbers
    v = out["verified"]["per_cycle"]
    o = mjr.outcome(_run(v["dx_bl"], v["dy_bl"], v["dtheta_rad"]), 0.0)
    assert o.along_bl == pytest.approx(mr["result"]["along_bl"], abs=1e-9)
    assert o.rotation_rad == pytest.approx(mr["result"]["rotation_rad"], abs=1e-9)
    assert out["notes"]["true_model"]["stability"]["min_margin_m"] >= 0.01 * (1 - mjr.MARGIN_GIVE) - 1e-9


def test_variants_score_a_candidate_by_its_worst_world(hexapod, start_gait):
    import dataclasses

    _, rep = mjr.refine(hexapod, start_gait, 0.0, stable=0.01, evaluations=1, variants=({"mu": 0.41},),
                        progress=False)
    assert rep["candidates"] == 1 and rep["rollouts"] == 2 and rep["variants"] == [{"mu": 0.41}]
    slippery = dataclasses.replace(hexapod, physics=dataclasses.replace(hexapod.physics, mu=0.41))
    own = mjr.outcome(mjr.play(hexapod, start_gait, 5, 4.0, 0.4, 0.02), 0.0)
    other = mjr.outcome(mjr.play(slippery, start_gait, 5, 4.0, 0.4, 0.02), 0.0)
    assert other.along_bl != own.along_bl  # the variant is another world
    assert rep["result"]["along_bl"] == own.along_bl and rep["result_variants"][0]["along_bl"] == other.along_bl
    assert rep["scores"][0] == min(mjr.score(own, 0.05), mjr.score(other, 0.05))
    assert rep["meets_bounds"] is (own.meets(0.05) and other.meets(0.05))


def test_robust_variants_are_the_papers_friction_spread_and_a_softer_servo(hexapod):
    mu = 0.5 * (hexapod.friction.along + hexapod.friction.across)
    assert mu == pytest.approx(0.35)  # the paper's hard floor, from the robot YAML
    low, high, soft = mjr.robust_variants(hexapod)
    assert low["mu"] == pytest.approx(mu - 0.06) and high["mu"] == pytest.approx(mu + 0.06)
    assert soft["servo_kp_nm_per_rad"] == pytest.approx(hexapod.physics.servo_kp_nm_per_rad / 2)

"""physics.repair: `plan` (verified in MuJoCo by default) returns plans that MuJoCo finds straight and upright."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.core.gait import Gait
from contact_planner.core.limits import admissibility
from contact_planner.core.robot import load_robot
from contact_planner.physics import repair
from contact_planner.physics.refine import HEADING_BOUND_DEG, TILT_BOUND_DEG
from contact_planner.physics.verify import verify
from contact_planner.planning.request import DEFAULT_MAX_ROTATION, PlanRequest

pytest.importorskip("mujoco")


def _plan(capsys, *argv: str) -> dict:
    assert cli.main(["plan", "--switches", "6", "--grid", "11", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def _straight_and_upright(out: dict, heading_deg: float) -> None:
    """The plan's JSON: `expected` (MuJoCo's cycle, replayed again here) beside `predicted`, inside the bounds."""
    v, e = out["verified"], out["expected"]
    assert set(e) == {"dx_bl", "dy_bl", "dtheta_rad"} and set(out["predicted"]) == set(e)
    assert e == v["per_cycle"] and v["meets_bounds"] and v["problems"] == []
    assert abs(e["dtheta_rad"]) <= DEFAULT_MAX_ROTATION and v["bounds"]["rotation_rad"] == DEFAULT_MAX_ROTATION
    assert not v["tipped"] and v["max_tilt_deg"] < TILT_BOUND_DEG
    assert all(c["lifted_loaded_share"] == 0 for c in v["cycle_metrics"])
    err = math.degrees(math.remainder(math.atan2(e["dy_bl"], e["dx_bl"]) - math.radians(heading_deg), 2 * math.pi))
    assert abs(err) <= HEADING_BOUND_DEG and math.hypot(e["dx_bl"], e["dy_bl"]) > 0.1
    again = verify(load_robot("hexapod"), [Gait.from_dict(out)] * 1, 4.0, 0.4, 0.02)  # the returned gait, replayed
    assert again["per_cycle"] == pytest.approx(e, abs=1e-9)


def test_default_fast_lateral_plan_goes_sideways_upright_in_mujoco(capsys):
    """The fast model's lateral K 6 tips and turns in MuJoCo (0.5 rad per cycle); the default plan is repaired:
    re-planned with the stability margin, then straightened on MuJoCo rollouts, the first plan in the notes."""
    checked = _plan(capsys, "--direction", "lateral", "--verify", "check")
    first = checked["verified"]
    assert not first["meets_bounds"] and first["tipped"] and abs(first["per_cycle"]["dtheta_rad"]) > 0.1
    assert "mujoco_repair" not in checked["notes"]
    out = _plan(capsys, "--direction", "lateral")
    _straight_and_upright(out, 90.0)
    assert out["field_model"] == "potential" and out["solver"].endswith("+mujoco")
    rep = out["notes"]["mujoco_repair"]
    assert rep["repaired"] and rep["meets_bounds"] and rep["original"]["mujoco"] == first["per_cycle"]
    assert [s["step"] for s in rep["steps"]] == ["stable re-plan", "mujoco refine"]
    assert rep["steps"][1]["candidates"] <= repair.REPAIR_EVALUATIONS
    assert out["notes"]["true_model"]["stability"]["stable_fraction"] == 1.0


def test_default_true_lateral_plan_turns_no_more_than_the_bound_in_mujoco(capsys):
    """The true model's lateral plan stays upright but turns -0.11 rad per cycle in MuJoCo: straightened, its
    stances and margin kept, the true model's simulation of the new path as its prediction."""
    out = _plan(capsys, "--direction", "lateral", "--model", "true")
    _straight_and_upright(out, 90.0)
    rep = out["notes"]["mujoco_repair"]
    assert rep["original"]["problems"] and [s["step"] for s in rep["steps"]] == ["mujoco refine"]
    tm = out["notes"]["true_model"]
    assert out["predicted"]["dy_bl"] == pytest.approx(tm["simulated"]["dy_bl"])
    assert tm["stability"]["min_margin_m"] >= 0.7 * tm["stable_margin_m"]


def test_an_explicit_free_rotation_keeps_the_unbounded_plan(capsys):
    """`--max-rotation 6.283` (2 pi) means no rotation bound: the true model's plan is returned as planned
    (the one --verify none gives), verified, turning 0.1 rad per cycle in MuJoCo, nothing repaired."""
    free = ["--direction", "lateral", "--model", "true", "--max-rotation", "6.283"]
    plain = _plan(capsys, *free, "--verify", "none")
    out = _plan(capsys, *free)
    assert "verified" not in plain and "mujoco_repair" not in out["notes"]
    assert out["labels"] == plain["labels"] and out["path"] == plain["path"]
    assert abs(out["expected"]["dtheta_rad"]) > 2 * DEFAULT_MAX_ROTATION  # turns in MuJoCo: a bound would repair it
    assert out["verified"]["bounds"]["rotation_rad"] is None and out["verified"]["meets_bounds"]


def test_rotation_bound_and_problems():
    req = PlanRequest(direction="lateral")
    assert repair.rotation_bound(req) == DEFAULT_MAX_ROTATION
    assert repair.rotation_bound(req.with_(max_rotation=0.2)) == 0.2
    assert repair.rotation_bound(req.with_(max_rotation=2 * math.pi)) is None
    assert repair.rotation_bound(req.with_(max_rotation=6.283)) is None
    assert repair.rotation_bound(PlanRequest(direction="turn")) is None
    cyc = [{"lifted_loaded_share": 0.0}]
    ok = {"tipped": False, "max_tilt_deg": 1.0, "cycle_metrics": cyc,
          "per_cycle": {"dx_bl": 0.0, "dy_bl": 0.3, "dtheta_rad": 0.049}}
    assert repair.problems(ok, req) == []
    turned = {**ok, "per_cycle": {"dx_bl": 0.0, "dy_bl": 0.3, "dtheta_rad": -0.051}}
    assert [p.split()[0] for p in repair.problems(turned, req)] == ["rotation"]
    assert repair.problems(turned, req.with_(max_rotation=2 * math.pi)) == []
    off = {**ok, "per_cycle": {"dx_bl": 0.03, "dy_bl": 0.3, "dtheta_rad": 0.0}}  # 5.7 deg off the request
    assert [p.split()[0] for p in repair.problems(off, req)] == ["heading"]
    assert repair.problems(off, req.with_(max_rotation=0.2)) == []  # an explicit bound: the user's, not straight
    tipped = {**ok, "tipped": True, "max_tilt_deg": 12.0, "cycle_metrics": [{"lifted_loaded_share": 0.3}]}
    assert [p.split()[0] for p in repair.problems(tipped, req)] == ["tipped", "a"]


def test_a_plan_inside_the_bounds_is_returned_as_planned(capsys):
    """The true forward plan is straight and upright in MuJoCo as planned: verified, not changed."""
    out = _plan(capsys, "--direction", "forward", "--model", "true")
    assert out["verified"]["meets_bounds"] and "mujoco_repair" not in out["notes"]
    assert out["solver"] == "se2_dp"


def test_a_repair_without_rollouts_says_what_it_still_misses(capsys):
    """--repair-evaluations 0: the tipping fast lateral plan is only re-planned stable, which is upright but
    still turns in MuJoCo; the answer says so (meets_bounds false, the problems left) instead of hiding it."""
    out = _plan(capsys, "--direction", "lateral", "--repair-evaluations", "0")
    v, rep = out["verified"], out["notes"]["mujoco_repair"]
    assert not v["tipped"] and not v["meets_bounds"] and v["problems"][0].startswith("rotation")
    assert [s["step"] for s in rep["steps"]] == ["stable re-plan"] and "still misses" in rep["note"]
    assert out["expected"] == v["per_cycle"] and abs(out["expected"]["dtheta_rad"]) > DEFAULT_MAX_ROTATION
    assert cli.main(["plan", "--switches", "6", "--repair-evaluations", "-1"]) == 2
    assert "--repair-evaluations" in capsys.readouterr().err


def test_a_search_result_is_repaired_from_the_runner_up_mujoco_ranks_first():
    """A free-path search's plan that misses the bounds is played beside the search's runners-up and the best in
    MuJoCo is kept (refine.score): here the true model's default lateral plan (-0.11 rad per cycle in MuJoCo)
    with the stored MuJoCo-confirmed lateral gait as its runner-up; inside the bounds, nothing is refined."""
    from contact_planner.planning.planner import Planner
    from contact_planner.planning.result import PlanResult
    from contact_planner.reports.true_model_report import gaits_dir

    planner = Planner("hexapod", grid=11)
    req = PlanRequest(direction="lateral", contact_switches=6, field_model="true", verify=True)
    first = planner.plan(req)
    stored = Gait.load(gaits_dir() / "hexapod-lateral-mujoco.json")
    first.alternatives = [PlanResult(req, stored)]
    assert not repair.is_search_request(req)  # a fixed path: the straightening would stop at its first success
    out = repair.verify_and_repair(planner, first, evaluations=4)
    choice = out.gait.notes["mujoco_repair"]["steps"][0]
    assert choice["step"] == "mujoco choice" and choice["candidates"] == 2 and choice["chosen"] == 1, choice
    assert choice["scores"][1] > choice["scores"][0] and choice["problems"] == []
    assert out.gait is stored and out.verified["meets_bounds"] and len(out.gait.notes["mujoco_repair"]["steps"]) == 1
    assert out.verified["per_cycle"]["dy_bl"] == pytest.approx(stored.notes["physics"]["mujoco"]["along_bl"], rel=0.02)
    json.dumps(out.to_dict(), allow_nan=False)  # the scores are JSON (None for a tipped option, never -inf)
    # without runners-up the same plan is straightened instead
    first.alternatives = []
    again = repair.verify_and_repair(planner, planner.plan(req), evaluations=1)
    assert [s["step"] for s in again.gait.notes["mujoco_repair"]["steps"]] == ["mujoco refine"]


def test_only_a_search_request_plays_the_whole_straightening_budget():
    assert repair.is_search_request(PlanRequest(direction="lateral", field_model="true", path="optimise"))
    assert not repair.is_search_request(PlanRequest(direction="lateral", field_model="true", path="circle:60"))


RUNNER_UP = Path(__file__).parent / "data" / "hexapod-lateral-search-runner-up.json"


def test_a_search_plan_off_course_in_mujoco_is_corrected_on_its_model_and_keeps_its_speed():
    """A free-path search's plan that MuJoCo turns off course (the default lateral search's runner-up: 0.428 BL per
    cycle, -0.098 rad, -11.6 deg) is re-optimised on the true model corrected by MuJoCo, not only straightened:
    two rollouts (one SLSQP between them) bring it inside the bounds and farther than it came, its stances kept."""
    from contact_planner.planning.planner import Planner
    from contact_planner.planning.result import PlanResult

    planner = Planner("hexapod", grid=11)
    req = PlanRequest(direction="lateral", contact_switches=6, field_model="true", verify=True, path="optimise")
    start = Gait.load(RUNNER_UP)
    out = repair.verify_and_repair(planner, PlanResult(req, start), evaluations=2, progress=False)
    rep = out.gait.notes["mujoco_repair"]
    assert rep["original"]["problems"] and [s["step"] for s in rep["steps"]] == ["mujoco correction"], rep["steps"]
    assert rep["original"]["mujoco"]["dy_bl"] == pytest.approx(0.428, abs=0.005)
    corr = out.gait.notes["true_model"]["mujoco_correction"]
    assert corr["rollouts"] == 2 and corr["chosen"] == 1 and corr["meets_bounds"] and "log" not in corr
    assert corr["start"]["heading_error_deg"] < -HEADING_BOUND_DEG  # the start is off course; the result is not
    assert out.verified["meets_bounds"] and out.verified["per_cycle"]["dy_bl"] > 0.46, out.verified["per_cycle"]
    assert out.verified["per_cycle"]["dy_bl"] == pytest.approx(corr["result"]["along_bl"], abs=1e-9)
    assert out.gait.labels == start.labels and out.gait.solver.endswith("+mujoco")
    margin = out.gait.notes["true_model"]["stability"]["min_margin_m"]
    assert margin >= out.gait.notes["true_model"]["stable_margin_m"] - 1e-6  # the stance margin is kept
    adm = admissibility(load_robot("hexapod"), out.gait.path, 4.0, limit_margin_deg=0.0, dense=20000)
    assert adm["violation"] <= 1e-9, adm  # inside the joint limits and the servo speed


def test_a_correction_of_one_rollout_returns_the_start_and_bad_budgets_are_refused():
    from contact_planner.physics import corrected

    robot = load_robot("hexapod")
    start = Gait.load(RUNNER_UP)
    same, report = corrected.correct(robot, start, math.pi / 2, stable=0.0115, iterations=1, progress=False)
    assert report["rollouts"] == 1 and report["chosen"] == 0 and not report["meets_bounds"]
    tau = np.linspace(0, 2 * np.pi, 97)
    assert np.allclose(same.path.shapes(tau), start.path.shapes(tau), atol=1e-12) and "slsqp" not in report["log"][0]
    off = report["log"][0]["offset_bl"]  # MuJoCo less the model: what the next SLSQP run adds to its cycles
    assert off[2] == pytest.approx(report["start"]["rotation_rad"] - report["log"][0]["model_bl"][2], abs=1e-12)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="at least one iteration"):
            corrected.correct(robot, start, math.pi / 2, iterations=bad, progress=False)
    with pytest.raises(ValueError, match="max_rotation"):
        corrected.correct(robot, start, math.pi / 2, max_rotation=0.0, progress=False)

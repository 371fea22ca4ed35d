"""The gaits of config/gaits replay to their recorded values within the limits.

Every gait replays on the quasi-static model to its recorded value. The gaits offered as the planner's best
(notes.offered, found with `plan --refine mujoco` or by `plan`'s default MuJoCo repair) replay in MuJoCo
(`simulate --engine mujoco --gait FILE --cycles 5`) to their stored MuJoCo value within 2 % and meet the
targets' bounds (|rotation| <= 0.05 rad per cycle, heading within 5 deg, tilt below 5 deg, no lifted foot
loaded); every other gait's notes say whether physics confirms it, with the MuJoCo numbers that show it
(the older ones: it does not).
"""

import json
import math

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.core.gait import Gait, robot_labels
from contact_planner.core.robot import load_robot
from contact_planner.model import loads
from contact_planner.reports.true_model_report import gaits_dir, replay

FILES = sorted(gaits_dir().glob("*.json"))
PHYSICS = {f.name: Gait.load(f).notes.get("physics", {}) for f in FILES}
OFFERED = [f for f in FILES if Gait.load(f).notes.get("offered") is True]
OLDER = [f for f in FILES if f not in OFFERED]
REPLAY_TOL = 0.02  # share of the stored MuJoCo travel


def test_the_measured_cases_are_there():
    names = {f.name for f in FILES}
    for direction in ("lateral", "forward"):
        for case in ("circle-60", "circle-90", "free", "free-stable-0"):
            assert f"hexapod-{direction}-{case}.json" in names


@pytest.mark.parametrize("file", FILES, ids=[f.stem for f in FILES])
def test_gait_replays_to_its_recorded_value(file):
    gait = Gait.load(file)
    robot = load_robot(gait.robot)
    r = replay(robot, gait)
    assert r["along_bl"] == pytest.approx(r["recorded_bl"], abs=1e-4)
    assert r["admissible"]
    if file not in OFFERED:  # planned straight on the quasi-static model; the offered ones are straight in physics
        assert abs(r["rotation_rad"]) <= 0.05 and abs(r["direction_error_deg"]) <= 2.0
    assert len(gait.switch_indices) <= 6
    if gait.notes["true_model"].get("stable_margin_m") is not None:  # every stance statically stable
        stance = robot.patterns[robot_labels(robot, gait)]
        assert loads.gait_stability(robot, gait.path, stance)["min_margin_m"] >= -1e-12
        assert np.all(stance.sum(1) >= 3)


def test_the_planners_best_gaits_are_offered():
    names = {f.name for f in OFFERED}
    assert {"hexapod-lateral-mujoco.json", "hexapod-forward-mujoco.json"} <= names
    older = {f.name for f in OLDER}
    for direction in ("lateral", "forward"):
        for case in ("circle-60", "circle-90", "free", "free-stable-0"):
            assert f"hexapod-{direction}-{case}.json" in older
    for f in OFFERED:
        notes = Gait.load(f).notes
        found = notes["found_by"]
        assert found.startswith("contact-planner plan ") and ("--refine mujoco" in found or "mujoco_repair" in notes)


def test_the_planner_finds_the_forward_target_with_its_defaults():
    """hexapod-forward-default: `plan --model true --direction forward --switches 6 --path optimise` and nothing
    else (the default search budget, the default MuJoCo verification and repair) meets the forward target."""
    gait = Gait.load(gaits_dir() / "hexapod-forward-default.json")
    assert gait.notes["found_by"].startswith("contact-planner plan --model true --direction forward --switches 6 "
                                             "--path optimise (")
    assert gait.notes["mujoco_repair"]["meets_bounds"] and len(gait.switch_indices) <= 6
    m = PHYSICS["hexapod-forward-default.json"]["mujoco"]
    assert m["along_bl"] >= 0.65 and _meets_bounds(m)  # replayed to it by the test above


def test_the_planner_finds_the_lateral_target_with_its_defaults():
    """hexapod-lateral-default: the same defaults sideways meet the lateral target: chosen among the search's
    plans by MuJoCo, then its path re-optimised on the true model corrected by MuJoCo (physics.corrected)."""
    gait = Gait.load(gaits_dir() / "hexapod-lateral-default.json")
    assert gait.notes["found_by"].startswith("contact-planner plan --model true --direction lateral --switches 6 "
                                             "--path optimise (")
    rep = gait.notes["mujoco_repair"]
    assert rep["meets_bounds"] and [s["step"] for s in rep["steps"]] == ["mujoco choice", "mujoco correction"]
    assert len(gait.switch_indices) <= 6
    m = PHYSICS["hexapod-lateral-default.json"]["mujoco"]
    assert m["along_bl"] >= 0.50 and _meets_bounds(m)  # replayed to it by test_offered_gait_replays_in_mujoco...


def _meets_bounds(m: dict) -> bool:
    return (abs(m["rotation_rad"]) <= 0.05 and abs(m["heading_error_deg"]) <= 5.0 and m["max_tilt_deg"] < 5.0
            and m["lifted_loaded_share"] == 0.0 and not m["tipped"])


def _mujoco_replay(file, capsys) -> dict:
    """`simulate --engine mujoco --gait FILE --cycles 5`: along, off the request, rotation, heading, tilt."""
    # --grid 11: the planner's atlas (unused by a gait file's replay) is built small in the tests' private cache
    assert cli.main(["simulate", "--engine", "mujoco", "--gait", str(file), "--cycles", "5", "--grid", "11",
                     "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["mujoco"]
    d = out["per_cycle"]
    heading = {"forward": 0.0, "lateral": math.pi / 2}[Gait.load(file).direction]
    along = d["dx_bl"] * math.cos(heading) + d["dy_bl"] * math.sin(heading)
    err = math.degrees(math.remainder(math.atan2(d["dy_bl"], d["dx_bl"]) - heading, 2 * math.pi))
    return {"along_bl": along, "rotation_rad": d["dtheta_rad"], "heading_error_deg": err,
            "max_tilt_deg": out["max_tilt_deg"], "tipped": out["tipped"],
            "lifted_loaded_share": float(np.mean([c["lifted_loaded_share"] for c in out["cycles"]]))}


@pytest.mark.parametrize("file", OFFERED, ids=[f.stem for f in OFFERED])
def test_offered_gait_replays_in_mujoco_to_its_stored_value_within_the_bounds(file, capsys):
    stored = PHYSICS[file.name]["mujoco"]
    got = _mujoco_replay(file, capsys)
    assert got["along_bl"] == pytest.approx(stored["along_bl"], rel=REPLAY_TOL)
    assert got["rotation_rad"] == pytest.approx(stored["rotation_rad"], abs=REPLAY_TOL * abs(stored["along_bl"]))
    assert _meets_bounds(stored) and _meets_bounds(got)


@pytest.mark.parametrize("file", OLDER, ids=[f.stem for f in OLDER])
def test_the_other_gaits_say_whether_physics_confirms_them(file):
    ph = PHYSICS[file.name]
    assert ph["confirmed"] is _meets_bounds(ph["mujoco"])  # the stored MuJoCo numbers show why
    assert ("physics does not confirm" in ph["note"]) is not ph["confirmed"]
    if "-free-static" not in file.name:  # issue 11's gaits: planned before the physics
        assert ph["confirmed"] is False
    assert ph["command"] == f"contact-planner simulate --engine mujoco --gait config/gaits/{file.name} --cycles 5"


def test_the_gaits_tuned_in_mujoco_say_how():
    """core.gait.mujoco_tunings: the report (`reproduce`) judges these in physics, not on the quasi-static bounds."""
    from contact_planner.core.gait import mujoco_tunings

    def tunings(name: str) -> set[str]:
        return set(mujoco_tunings(Gait.load(gaits_dir() / name).notes.get("true_model")))

    assert tunings("hexapod-lateral-default.json") == {"mujoco_correction"}
    assert tunings("hexapod-lateral-mujoco.json") == {"mujoco_refine"}
    assert tunings("hexapod-forward-default.json") == set() == tunings("hexapod-lateral-free-static.json")
    assert mujoco_tunings(None) == {} == mujoco_tunings({"mujoco_refine": "not a report"})

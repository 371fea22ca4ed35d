"""The gaits of config/gaits (issue 11's measured cases) replay to their recorded values within the limits."""

import numpy as np
import pytest

from contact_planner.core.gait import Gait, robot_labels
from contact_planner.core.robot import load_robot
from contact_planner.model import loads
from contact_planner.reports.true_model_report import gaits_dir, replay

FILES = sorted(gaits_dir().glob("*.json"))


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
    assert r["admissible"] and abs(r["rotation_rad"]) <= 0.05 and abs(r["direction_error_deg"]) <= 2.0
    assert len(gait.switch_indices) <= 6
    if gait.notes["true_model"].get("stable_margin_m") is not None:  # every stance statically stable
        stance = robot.patterns[robot_labels(robot, gait)]
        assert loads.gait_stability(robot, gait.path, stance)["min_margin_m"] >= -1e-12
        assert np.all(stance.sum(1) >= 3)

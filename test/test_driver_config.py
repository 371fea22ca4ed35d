"""The driver's own configuration: only the robot YAML's `joints` section is read."""

import math

import pytest
import yaml

from contact_planner.core.robot import RobotConfigError, load_robot
from hexapod_driver.config import (
    DEFAULT_MAX_SPEED_DEG_S,
    DriverConfigError,
    driver_config_from_dict,
    load_driver_config,
)
from hexapod_driver.robot_file import resolve_robot_path


def test_hexapod_servo_map():
    cfg = load_driver_config("hexapod")
    assert [c.servo_id for c in cfg.joints] == list(range(1, 9))
    assert cfg.joints[3].name == "leg_R1" and cfg.joints[3].direction == -1
    assert cfg.max_speed == pytest.approx([math.radians(DEFAULT_MAX_SPEED_DEG_S)] * 8)
    lo, hi = cfg.limits_rad()
    assert lo[0] == pytest.approx(math.radians(-90)) and hi[2] == pytest.approx(math.radians(60))
    with pytest.raises(DriverConfigError, match="joints"):
        load_driver_config("centipede")  # no servo map


def test_broken_planning_sections_do_not_stop_the_driver(tmp_path):
    data = yaml.safe_load(resolve_robot_path("hexapod").read_text())
    data["gait"]["radius_deg"] = "wide"
    data["friction"]["mu_across"] = -3
    del data["contacts"]
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RobotConfigError):
        load_robot(path)  # the planner refuses it
    cfg = load_driver_config(path)  # the driver does not care
    assert len(cfg.joints) == 8


def test_joint_limits_speed_and_errors_name_the_key():
    base = {"name": "j", "servo_id": 1, "min_deg": -10, "max_deg": 10}
    cfg = driver_config_from_dict({"joints": [dict(base, max_speed_deg_s=90, max_accel_deg_s2=180)]}, "x.yaml")
    assert cfg.max_speed[0] == pytest.approx(math.pi / 2) and cfg.max_accel[0] == pytest.approx(math.pi)
    bad = [
        ({"joints": [dict(base, servo_id=300)]}, r"joints\[0\].servo_id"),
        ({"joints": [dict(base, max_speed_deg_s=0)]}, r"joints\[0\].max_speed_deg_s"),
        ({"joints": [dict(base, min_deg="low")]}, r"joints\[0\].min_deg"),
        ({"joints": [dict(base, min_deg=-200, max_deg=200)]}, "300 degree range"),
        ({"joints": [base, dict(base, name="k")]}, "duplicate servo ids"),
        ({"joints": [base, dict(base, servo_id=2)]}, "duplicate joint names"),
        ({"joints": []}, "non-empty list"),
        ({"body": {}}, "no 'joints'"),
    ]
    for data, needle in bad:
        with pytest.raises(DriverConfigError, match=needle) as exc:
            driver_config_from_dict(data, "x.yaml")
        assert str(exc.value).startswith("x.yaml")


def test_duplicate_keys_and_unknown_files_are_refused_naming_the_file(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("joints:\n  - {name: a, servo_id: 1, min_deg: -10, max_deg: 10}\njoints: []\n")
    with pytest.raises(DriverConfigError, match="dup.yaml.*duplicate key"):
        load_driver_config(path)
    with pytest.raises(DriverConfigError, match="unknown robot"):
        load_driver_config("no_such_robot")


def test_leg_joints_give_their_stance_angle_for_the_staged_approach():
    cfg = load_driver_config("hexapod")
    st = cfg.stance()
    assert math.isnan(st[0]) and math.isnan(st[1])  # body joints
    assert st[2:] == pytest.approx([0.0] * 6)  # the legs' stance_deg: 0
    base = {"name": "j", "servo_id": 1, "min_deg": -10, "max_deg": 60, "kind": "leg"}
    assert driver_config_from_dict({"joints": [dict(base, stance_deg=30)]}).stance()[0] == pytest.approx(
        math.radians(30))
    for item, needle in ((base, r"joints\[0\].stance_deg: missing"),
                         (dict(base, stance_deg=90), "outside the joint limits")):
        with pytest.raises(DriverConfigError, match=needle):
            driver_config_from_dict({"joints": [item]}, "x.yaml")

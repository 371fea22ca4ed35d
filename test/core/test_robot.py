"""Robot models: pattern rules, mirror map, kinematics, and clear errors for bad YAML."""

import copy

import numpy as np
import pytest
import yaml

from contact_planner.core.robot import RobotConfigError, load_robot, robot_from_dict
from contact_planner.model.kinematics import foot_kinematics, segment_headings
from hexapod_driver.robot_file import resolve_robot_path


@pytest.fixture(scope="module")
def hexapod_yaml():
    return yaml.safe_load(resolve_robot_path("hexapod").read_text())


def test_pattern_counts():
    assert len(load_robot("hexapod").patterns) == 40
    assert len(load_robot("centipede").patterns) == 794


@pytest.mark.parametrize("name", ["hexapod", "centipede"])
def test_mirror_map_is_an_involution(name):
    robot = load_robot(name)
    m = robot.mirror_patterns()
    assert np.array_equal(m[m], np.arange(len(m)))
    assert np.array_equal(robot.patterns[m], robot.patterns[:, robot.mirror_legs])
    assert not np.array_equal(m, np.arange(len(m)))  # it does swap something


def test_unilateral_rule_counts(hexapod_yaml):
    data = copy.deepcopy(hexapod_yaml)
    data["contacts"]["exclude_unilateral"] = False
    assert len(robot_from_dict(data).patterns) == 42
    data["contacts"].update(min_stance=3, max_stance=3, exclude_unilateral=False)
    assert len(robot_from_dict(data).patterns) == 20  # the paper's C(6, 3)
    data["contacts"]["patterns"] = [["L1", "R2", "L3"], ["R1", "L2", "R3"]]
    assert len(robot_from_dict(data).patterns) == 2


def test_kinematics_jacobian_matches_finite_differences():
    for name in ("hexapod", "centipede"):
        robot = load_robot(name)
        r = np.array([0.4, -0.7])
        k = foot_kinematics(robot, r)
        h = 1e-6
        for a in range(2):
            d = np.zeros(2)
            d[a] = h
            fd = (foot_kinematics(robot, r + d).pos - foot_kinematics(robot, r - d).pos) / (2 * h)
            assert np.abs(fd - k.jac[..., a]).max() < 1e-8


def test_body_frame_conventions():
    robot = load_robot("hexapod")
    r = np.array([0.5, -0.3])
    h = segment_headings(robot, r)
    assert abs(h.mean()) < 1e-15
    assert np.allclose([h[0] - h[1], h[1] - h[2]], r)  # joint = heading ahead minus heading behind
    k = foot_kinematics(robot, np.zeros(2))
    assert np.allclose(k.pos.mean(0), 0)  # origin at the geometric centre
    assert k.pos[0, 0] > 0 and k.pos[0, 1] > 0  # L1 is front left


def _broken(data, path, value):
    data = copy.deepcopy(data)
    node = data
    for part in path[:-1]:
        node = node[part]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path,value,needle",
    [
        (("body", "segment_length_m"), KeyError, "body.segment_length_m"),
        (("body", "segment_length_m"), "long", "body.segment_length_m"),
        (("body", "leg_length_m"), -0.1, "body.leg_length_m"),
        (("shape", "grid"), 2.5, "shape.grid"),
        (("friction", "model"), "sand", "friction.model"),
        (("contacts", "min_stance"), 7, "contacts.min_stance"),
        (("shape", "range_deg"), 120, "shape.range_deg"),
        (("legs",), [{"name": "L1", "segment": 9, "side": "left"}], "legs[0].segment"),
        (("legs",), [{"name": "L1", "segment": 1, "side": "left"}], "legs"),
        (("contacts", "exclude"), [["L9"]], "contacts.exclude[0]"),
        (("servo", "speed_margin"), 1.5, "servo.speed_margin"),
        (("servo", "no_load_rpm"), 0, "servo.no_load_rpm"),
        (("body", "com_offset_m"), 0.15, "body.com_offset_m"),  # at the head's tip: outside the body
        (("body", "com_offset_m"), -0.2, "body.com_offset_m"),
        (("body", "com_offset_m"), "ahead", "body.com_offset_m"),
        (("body", "com_offset_m"), True, "body.com_offset_m"),
        (("body", "com_offset_m"), float("nan"), "body.com_offset_m"),
    ],
)
def test_malformed_yaml_names_the_key(hexapod_yaml, path, value, needle):
    with pytest.raises(RobotConfigError) as err:
        robot_from_dict(_broken(hexapod_yaml, path, value), source="bad.yaml")
    assert f"'{needle}'" in str(err.value) and "bad.yaml" in str(err.value)


def test_servo_speed_limit_comes_from_the_yaml(hexapod_yaml):
    robot = robot_from_dict(hexapod_yaml)
    assert robot.servo_speed_limit == pytest.approx(59 * 2 * np.pi / 60 * 0.5)  # config/hexapod.yaml
    faster = robot_from_dict(_broken(hexapod_yaml, ("servo", "speed_margin"), 0.8))
    assert faster.servo_speed_limit == pytest.approx(robot.servo_speed_limit * 1.6)


def test_rules_that_leave_no_pattern(hexapod_yaml):
    data = _broken(hexapod_yaml, ("contacts", "min_stance"), 3)
    data["contacts"].update(max_stance=3, exclude_unilateral=True)
    data["contacts"]["exclude"] = [list(p) for p in _all_triples_with_both_sides()]
    with pytest.raises(RobotConfigError, match="no contact pattern"):
        robot_from_dict(data)


def _all_triples_with_both_sides():
    import itertools

    legs = ["L1", "R1", "L2", "R2", "L3", "R3"]
    for t in itertools.combinations(legs, 3):
        if any(n[0] == "L" for n in t) and any(n[0] == "R" for n in t):
            yield t


def test_unknown_robot_and_bad_file(tmp_path):
    with pytest.raises(RobotConfigError, match="unknown robot 'nope'"):
        load_robot("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(RobotConfigError, match="not valid YAML"):
        load_robot(bad)


def test_the_centre_of_mass_offset_is_read_from_the_yaml_and_checked(hexapod_yaml):
    """body.com_offset_m: default 0 (the body origin), read in m, refused outside the body with the reason."""
    assert robot_from_dict(_broken(hexapod_yaml, ("body", "com_offset_m"), KeyError)).com_offset_m == 0.0
    robot = robot_from_dict(_broken(hexapod_yaml, ("body", "com_offset_m"), -0.012))
    assert robot.com_offset_m == -0.012
    assert robot.cache_key() != robot_from_dict(hexapod_yaml).cache_key()  # the true model's tables move
    with pytest.raises(RobotConfigError, match=r"outside the body \(within \+-0.15 m"):
        robot_from_dict(_broken(hexapod_yaml, ("body", "com_offset_m"), 0.15), source="bad.yaml")

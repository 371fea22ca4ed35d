"""Exact seconds <-> (sec, nanosec), and JointTrajectory <-> arrays, as every node uses them."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from hexapod_driver.config import load_driver_config
from hexapod_driver.motion import validate_trajectory
from hexapod_driver.trajectory_msg import (
    cdr_point_count,
    cdr_to_arrays,
    duration_from_seconds,
    from_msg,
    msg_id,
    seconds_from_duration,
    to_msg,
)

times = st.floats(0.0, 1e6, allow_nan=False, allow_infinity=False)


@given(times)
@example(1.9999999999999998)
@example(0.9999999999999999)
@example(0.0009765625)  # 976562.5 ns: a tie, to even
def test_duration_is_the_nearest_nanosecond(t):
    sec, ns = duration_from_seconds(t)
    assert 0 <= ns < 1_000_000_000
    err = Fraction(sec * 1_000_000_000 + ns) - Fraction(t) * 1_000_000_000
    assert abs(err) <= Fraction(1, 2)
    back = seconds_from_duration(sec, ns)
    assert abs(back - t) <= 0.5e-9 + abs(t) * 2.3e-16


@given(times, times)
def test_conversion_keeps_the_order(a, b):
    a, b = sorted((a, b))
    assert duration_from_seconds(a) <= duration_from_seconds(b)


def test_the_issue_case():
    assert duration_from_seconds(1.9999999999999998) == (2, 0)
    assert duration_from_seconds(2.5e-9)[1] in (2, 3)
    with pytest.raises(ValueError):
        duration_from_seconds(float("nan"))


@given(st.lists(st.integers(0, 10**7), min_size=1, max_size=50, unique=True))
def test_message_round_trip(ns_list):
    t = np.sort(np.array(ns_list)) * 1e-6  # ms-ish times, strictly increasing
    q = np.outer(t, [1.0, -2.0])
    msg = to_msg(["a", "b"], t, q, stamp=(3, 7))
    names, t2, q2 = from_msg(msg)
    assert names == ["a", "b"] and np.all(np.diff(t2) > 0) and np.abs(t2 - t).max() <= 1e-9
    assert np.array_equal(q2, q) and msg_id(msg) == "3.000000007"


def test_cdr_point_count_reads_the_size_without_deserializing():
    from rclpy.serialization import serialize_message

    for n in (0, 1, 17, 3000):
        msg = to_msg(["body_joint_1", "x" * 7], np.arange(1, n + 1) * 0.01, np.zeros((n, 2)), frame_id="abc")
        assert cdr_point_count(serialize_message(msg)) == n
    assert cdr_point_count(b"\x00\x01\x00\x00\x05") is None


def test_every_planned_trajectory_passes_the_driver_after_the_message_round_trip():
    from contact_planner.execution.trajectory import plan_trajectory
    from contact_planner.planning.planner import Planner
    from contact_planner.planning.request import PlanRequest

    cfg = load_driver_config("hexapod")
    planner = Planner("hexapod")
    checked = 0
    for direction in ("forward", "lateral", "turn"):
        for k in (2, 3, 4, 5, 6):
            for period in (3.0, 4.0, 5.0):
                req = PlanRequest(robot="hexapod", direction=direction, contact_switches=k, cycle_period_s=period)
                tr = plan_trajectory(planner.robot, planner.plan(req))
                names, t, q = from_msg(to_msg(tr.joint_names, tr.times, tr.positions))
                assert np.abs(t - tr.times).max() <= 0.5e-9
                validate_trajectory(names, t, q, cfg)  # raises on a refused trajectory
                checked += 1
    assert checked == 45


@given(st.integers(1, 9), st.integers(0, 12), st.text(max_size=9), st.booleans(), st.data())
def test_strided_cdr_parse_equals_the_deserialized_message(j, n, frame, velocities, data):
    from rclpy.serialization import serialize_message

    t = np.cumsum(data.draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))) if n else np.zeros(0)
    q = np.arange(n * j, dtype=float).reshape(n, j) * 0.01
    msg = to_msg([f"joint{'_' * k}" for k in range(j)], t, q, stamp=(5, 6), frame_id=frame)
    if velocities:
        for pt in msg.points:
            pt.velocities = [0.5] * j
    got = cdr_to_arrays(serialize_message(msg))
    names, t_ref, q_ref = from_msg(msg)
    assert got is not None and got[0] == (5, 6) and got[1] == names
    assert np.array_equal(got[2], t_ref) and np.array_equal(got[3], q_ref)


def test_strided_cdr_parse_declines_mixed_points_and_names_a_size_mismatch():
    from rclpy.serialization import serialize_message

    msg = to_msg(["a", "b"], [1.0, 2.0, 3.0, 4.0, 5.0], np.zeros((5, 2)))
    msg.points[3].velocities = [1.0, 2.0]
    assert cdr_to_arrays(serialize_message(msg)) is None  # the node deserializes this one
    msg = to_msg(["a", "b"], [1.0], np.zeros((1, 2)))
    msg.points[0].positions = [0.0]
    with pytest.raises(ValueError, match="1 positions for 2 joint names"):
        cdr_to_arrays(serialize_message(msg))

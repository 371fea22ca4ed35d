"""Driver core on the in-memory bus: validation, interpolation, start-up, faults, recovery, budget."""

import math

import numpy as np
import pytest

from contact_planner.robot import load_robot
from hexapod_driver import ax12
from hexapod_driver.bus import MockBus, read_bytes, sync_write_bytes
from hexapod_driver.driver import DriverCore, TrajectoryError, bus_budget, interpolate, validate_trajectory


@pytest.fixture()
def cals():
    return ax12.calibrations_from_robot(load_robot("hexapod"))


@pytest.fixture()
def core(cals):
    bus = MockBus([c.servo_id for c in cals])
    c = DriverCore(bus, cals, "hold", log=lambda m: None, recovery_period_s=0.0)
    assert c.startup() == []
    return c


def test_validation_rejects_bad_trajectories(cals):
    cal = {c.name: c for c in cals}
    ok = validate_trajectory(["body_joint_1"], [0.5, 1.0], [[0.1], [0.2]], cal)
    assert ok.positions.shape == (2, 1)
    bad = [
        (["nope"], [1.0], [[0.0]], "unknown joints"),
        (["body_joint_1"], [1.0, 1.0], [[0.0], [0.1]], "increasing"),
        (["body_joint_1"], [1.0], [[float("nan")]], "non-finite"),
        (["body_joint_1"], [1.0], [[math.radians(91)]], "outside"),
        (["body_joint_1", "body_joint_1"], [1.0], [[0.0, 0.0]], "duplicate"),
        (["body_joint_1"], [], np.zeros((0, 1)), "no points"),
        (["body_joint_1"], [1.0], [[0.0, 1.0]], "shape"),
    ]
    for names, t, q, needle in bad:
        with pytest.raises(TrajectoryError, match=needle):
            validate_trajectory(names, t, q, cal)


def test_interpolation_from_hold_and_between_points(cals):
    cal = {c.name: c for c in cals}
    tr = validate_trajectory(["body_joint_1"], [1.0, 2.0], [[0.4], [0.0]], cal)
    sp, done = interpolate(tr, 0.5, {"body_joint_1": 0.0})
    assert sp["body_joint_1"] == pytest.approx(0.2) and not done
    sp, done = interpolate(tr, 1.5, {})
    assert sp["body_joint_1"] == pytest.approx(0.2)
    sp, done = interpolate(tr, 3.0, {})
    assert sp["body_joint_1"] == pytest.approx(0.0) and done


def test_control_step_sends_calibrated_goals(core, cals):
    cal = {c.name: c for c in cals}
    tr = validate_trajectory(["leg_R1", "body_joint_2"], [0.1, 0.2], [[0.3, -0.5], [0.3, -0.5]], cal)
    core.accept(tr, now=100.0)
    sent = core.control_step(100.5)
    r1 = cal["leg_R1"]
    assert sent[r1.servo_id][0] == r1.to_ticks(0.3) == ax12.deg_to_ticks(-math.degrees(0.3))
    assert sent[2][0] == ax12.deg_to_ticks(math.degrees(-0.5))
    assert ax12.deg_to_ticks(0) == sent[1][0]  # untouched joints hold
    assert core.bus.tables[4][30] | core.bus.tables[4][31] << 8 == sent[4][0]


def test_vanished_servo_leads_to_safe_state_and_recovery(core):
    core.bus.missing.add(5)
    for k in range(3 * 8):
        core.feedback_step(float(k))
    assert core.safe and "stopped answering" in core.safe_reason
    assert core.health["leg_L2"].missing
    with pytest.raises(TrajectoryError, match="safe state"):
        core.accept(core.trajectory or validate_trajectory(["body_joint_1"], [1.0], [[0.0]], core.cal), 0.0)
    core.bus.missing.clear()
    core.feedback_step(100.0)
    assert not core.safe and not core.health["leg_L2"].missing


def test_overload_alarm_shutdown_is_recovered(core):
    core.bus.error_bits[3] = 32
    core.bus.tables[3][34] = core.bus.tables[3][35] = 0  # alarm shutdown dropped the torque limit
    for k in range(8):
        core.feedback_step(float(k))
    assert core.safe and "overload" in core.safe_reason
    core.bus.error_bits.clear()
    core.feedback_step(50.0)
    assert not core.safe
    assert core.bus.tables[3][34] | core.bus.tables[3][35] << 8 == 1023
    assert core.health["leg_L1"].recoveries == 1


def test_torque_off_policy_and_shutdown(cals):
    bus = MockBus([c.servo_id for c in cals])
    core = DriverCore(bus, cals, "torque_off", log=lambda m: None)
    core.startup()
    assert all(t[24] == 1 for t in bus.tables.values())
    core.enter_safe("test")
    assert all(t[24] == 0 for t in bus.tables.values())
    core.shutdown("torque_off")


def test_missing_servo_at_startup_is_reported(cals):
    bus = MockBus([c.servo_id for c in cals if c.servo_id != 7])
    core = DriverCore(bus, cals, "hold", log=lambda m: None)
    core.startup()
    assert core.safe and "leg_L3 (id 7)" in core.safe_reason


def test_bus_budget_numbers():
    assert sync_write_bytes(8, 2) == 32 and sync_write_bytes(8, 4) == 48 and read_bytes(8) == 22
    ok = bus_budget(8, 50, 10, 1_000_000, read_time_ms=1.2, latency_timer_ms=1, return_delay_us=0)
    assert ok.bytes_per_s == 50 * 48 + 10 * 8 * 22 and not ok.warnings
    slow = bus_budget(8, 100, 50, 1_000_000, read_time_ms=34.0, latency_timer_ms=16, return_delay_us=500)
    assert len(slow.warnings) == 3 and slow.busy_fraction > 1

"""AX-12A units, calibration and error decoding."""

import math

import pytest

from hexapod_driver import ax12
from hexapod_driver.ax12 import JointCalibration, JointLimitError


def test_position_conversions_both_ways():
    assert ax12.deg_to_ticks(0) == 512
    assert ax12.deg_to_ticks(149.9) == 1023 and ax12.deg_to_ticks(-149.9) == 1
    for ticks in (0, 100, 512, 777, 1023):
        assert ax12.deg_to_ticks(ax12.ticks_to_deg(ticks)) == ticks
    assert ax12.DEG_PER_TICK == pytest.approx(0.2933, abs=1e-4)


def test_calibration_offset_direction_and_limits():
    c = JointCalibration("leg_R1", 4, zero_offset_deg=10.0, direction=-1, min_deg=-10, max_deg=60)
    t = c.to_ticks(math.radians(30))
    assert t == ax12.deg_to_ticks(-30 + 10)
    assert c.from_ticks(t) == pytest.approx(math.radians(30), abs=math.radians(ax12.DEG_PER_TICK))
    with pytest.raises(JointLimitError):
        c.to_ticks(math.radians(61))
    with pytest.raises(JointLimitError):
        c.to_ticks(float("nan"))
    lo, hi = c.tick_limits()
    assert lo == ax12.deg_to_ticks(-60 + 10) and hi == ax12.deg_to_ticks(10 + 10)
    with pytest.raises(ValueError):
        JointCalibration("x", 1, zero_offset_deg=140, min_deg=-10, max_deg=20)  # beyond 150 deg


def test_speed_load_voltage_and_errors():
    assert ax12.signed_10bit(0x400 | 100) == -100 and ax12.signed_10bit(100) == 100
    assert ax12.load_fraction(1023) == pytest.approx(1.0)
    assert ax12.speed_rad_s(0x400 | 10) < 0
    assert ax12.speed_units_from_rad_s(2 * math.pi / 60 * 11.1) == 100  # 11.1 rpm
    assert ax12.voltage_v(121) == pytest.approx(12.1)
    assert ax12.decode_errors(32 | 4) == ["overheating", "overload"]
    assert ax12.decode_errors(0) == []

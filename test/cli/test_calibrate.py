"""contact-planner calibrate on the pty emulator through the real dynamixel-sdk."""

import math

import pytest
import yaml

from contact_planner.cli import main
from hexapod_driver import ax12
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EmulatedBus


def test_calibrate_reads_the_zero_pose_into_a_copy_and_turns_torque_off(tmp_path, capsys):
    cals = list(load_driver_config("hexapod").joints)
    present = {c.servo_id: 512 + 7 * (c.servo_id - 4) for c in cals}  # a zero pose a few ticks off centre
    out = tmp_path / "hexapod_calibrated.yaml"
    with EmulatedBus(list(present), present=present) as emu:
        for sid in present:
            emu.servos[sid].set(ax12.TORQUE_ENABLE, 1)
        rc = main(["calibrate", "--port", emu.device, "--out", str(out), "--no-wait", "--latency-timer-ms", "4"])
        torque = {sid: emu.register(sid, ax12.TORQUE_ENABLE) for sid in present}
    text = capsys.readouterr().out
    assert rc == 0, text
    assert set(torque.values()) == {0}
    new = {c.name: c for c in list(load_driver_config(out).joints)}
    for c in cals:  # the joint now reads 0 where the servo stood (offsets written to 0.01 deg)
        assert math.degrees(new[c.name].from_ticks(present[c.servo_id])) == pytest.approx(0.0, abs=0.006)
    assert "# " in out.read_text()  # comments kept: the joint lines were edited in place
    assert yaml.safe_load(out.read_text())["joints"][0]["zero_offset_deg"] == round(ax12.ticks_to_deg(present[1]), 2)


def test_calibrate_flags_servo_limits_narrower_than_the_joint_limits(tmp_path, capsys):
    cals = list(load_driver_config("hexapod").joints)
    ids = [c.servo_id for c in cals]
    with EmulatedBus(ids) as emu:
        emu.servos[3].set(ax12.CW_ANGLE_LIMIT, 500)  # leg_L1 may not go below ~-3.5 deg
        rc = main(["calibrate", "--port", emu.device, "--out", str(tmp_path / "c.yaml"), "--no-wait",
                   "--latency-timer-ms", "4"])
    text = capsys.readouterr().out
    assert rc == 1 and "leg_L1: servo angle limits [500, 1023] ticks are narrower" in text

"""The real dynamixel-sdk against the Protocol 1.0 emulator on a pty."""

import time

import dynamixel_sdk as sdk
import pytest

from hexapod_driver import ax12
from hexapod_driver.bus import BusError, DynamixelBus
from hexapod_driver.emulator import EmulatedBus, parse_ids


@pytest.fixture()
def chain():
    emu = EmulatedBus([1, 2, 3]).start()
    bus = DynamixelBus(emu.device, latency_timer_ms=4.0, retries=1, status_retries=1)
    bus.open()
    yield emu, bus
    bus.close()
    emu.stop()


def test_ping_read_write_and_checksums(chain):
    emu, bus = chain
    assert [bus.ping(i) for i in (1, 2, 3)] == [12, 12, 12]
    assert bus.write(2, ax12.RETURN_DELAY_TIME, 0) == 0
    assert emu.register(2, ax12.RETURN_DELAY_TIME) == 0
    assert bus.read(2, ax12.CCW_ANGLE_LIMIT) == (1023, 0)
    # a raw instruction packet with a wrong checksum gets the checksum error bit
    port, ph = bus.port, bus.packet
    tx = [0xFF, 0xFF, 1, 4, ax12.INST_READ, 36, 2, 0]
    tx[-1] = (~sum(tx[2:-1]) & 0xFF) ^ 0x01
    port.clearPort()
    port.writePort(tx)
    port.setPacketTimeout(8)
    rx, result = ph.rxPacket(port)
    assert result == sdk.COMM_SUCCESS and rx[4] & 16
    with pytest.raises(BusError):
        bus.ping(9)  # no such servo


def test_sync_write_and_goal_tracking(chain):
    emu, bus = chain
    bus.sync_write_goals({1: (600, 100), 2: (400, 0), 3: (512, 0)})
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and bus.read_status(1).position != 600:
        time.sleep(0.02)
    assert emu.goal(1) == 600 and emu.goal(2) == 400
    assert bus.read_status(1).position == 600  # tracked at moving speed 100 (about 66 deg/s)
    assert emu.packets[-1][4] == ax12.INST_READ
    # the sync write went to the broadcast id with 4 data bytes per servo
    sync = [p for p in emu.packets if p[2] == ax12.BROADCAST_ID][-1]
    assert sync[4] == ax12.INST_SYNC_WRITE and sync[5] == 30 and sync[6] == 4 and len(sync) == 8 + 3 * 5


def test_goal_outside_angle_limits_is_refused(chain):
    emu, bus = chain
    bus.write(3, ax12.CCW_ANGLE_LIMIT, 700)
    err = bus.write(3, ax12.GOAL_POSITION, 800)
    assert "angle_limit" in ax12.decode_errors(err) and emu.goal(3) != 800


def test_status_return_level_and_reg_write(chain):
    emu, bus = chain
    ph, port = bus.packet, bus.port
    ph.write1ByteTxOnly(port, 1, ax12.STATUS_RETURN_LEVEL[0], 1)  # replies to ping and read only
    time.sleep(0.02)
    assert emu.register(1, ax12.STATUS_RETURN_LEVEL) == 1
    ph.regWriteTxOnly(port, 1, 30, 2, [0x58, 0x02])
    time.sleep(0.02)
    assert emu.goal(1) == 512  # registered, not applied
    ph.action(port, 1)
    time.sleep(0.05)
    assert emu.goal(1) == 0x258
    assert bus.read(1, ax12.GOAL_POSITION)[0] == 0x258
    with pytest.raises(BusError):
        bus.write(1, ax12.MOVING_SPEED, 10)  # no status packet for a write at level 1
    assert emu.register(1, ax12.MOVING_SPEED) == 10  # but the write happened


def test_fault_injection(chain):
    emu, bus = chain
    emu.inject(2, error_bits=32)
    st = bus.read_status(2)
    assert st.faults == ["overload"] and bus.read(2, ax12.TORQUE_LIMIT)[0] == 0  # alarm shutdown
    emu.inject(3, corrupt=True)
    with pytest.raises(BusError, match="Incorrect status packet"):
        bus.read_status(3)
    emu.inject(3, corrupt=False, gone=True)
    with pytest.raises(BusError, match="no status packet"):
        bus.ping(3)
    emu.inject(1, no_reply=True)
    t0 = time.perf_counter()
    with pytest.raises(BusError):
        bus.read_status(1)
    assert time.perf_counter() - t0 < 0.2  # 2 attempts x (2 x 4 ms + 2 ms) plus overheads
    emu.inject(1, no_reply=False)
    assert bus.read_status(1).servo_id == 1


def test_parse_ids():
    assert parse_ids("1..4") == [1, 2, 3, 4] and parse_ids("3,7") == [3, 7]
    with pytest.raises(ValueError):
        parse_ids("1,1")

"""DynamixelBus reply parsing through the real dynamixel-sdk: every malformed status reply is a BusError.

A scripted port stands in for the serial device: each instruction the SDK writes is answered with the bytes
a test chose (valid packets, truncated ones, other ids, other lengths, bad checksums, garbage between them).
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_driver.bus import BusError, DynamixelBus, ServoStatus, parse_status

SID = 5
STATUS = bytes([0x10, 0x02, 0x20, 0x00, 0x05, 0x04, 120, 38])  # position 528, speed 32, load 1029, 12.0 V, 38 C


def packet(sid: int, data: bytes, error: int = 0, length: int | None = None, bad_checksum: bool = False) -> bytes:
    """A Protocol 1.0 status packet; `length` overrides the length byte (a lie about the data)."""
    out = bytearray([0xFF, 0xFF, sid, len(data) + 2 if length is None else length, error, *data])
    out.append((~sum(out[2:]) & 0xFF) ^ (0x5A if bad_checksum else 0))
    return bytes(out)


class ScriptedPort:
    """The SDK's port interface over scripted replies: the n-th instruction written gets replies[n]."""

    def __init__(self, replies: list[bytes]):
        self.replies = list(replies)
        self.buf = bytearray()
        self.is_open, self.is_using = True, False
        self.written: list[bytes] = []

    def clearPort(self):  # noqa: N802 - the SDK's names
        self.buf.clear()

    def writePort(self, pkt):  # noqa: N802
        self.written.append(bytes(pkt))
        self.buf.extend(self.replies.pop(0) if self.replies else b"")
        return len(pkt)

    def readPort(self, n):  # noqa: N802
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out

    def setPacketTimeout(self, _n):  # noqa: N802
        pass

    def isPacketTimeout(self):  # noqa: N802 - nothing more will arrive once the script is read
        return not self.buf

    def closePort(self):  # noqa: N802
        self.is_open = False


def bus_with(replies: list[bytes], status_retries: int = 0) -> tuple[DynamixelBus, ScriptedPort]:
    bus = DynamixelBus("/dev/null-scripted", status_retries=status_retries)
    port = ScriptedPort(replies)
    bus.port = port  # type: ignore[assignment]
    return bus, port


def test_a_valid_reply_is_decoded():
    bus, _ = bus_with([packet(SID, STATUS)])
    s = bus.read_status(SID)
    assert (s.position, s.speed_raw, s.load_raw, s.voltage_raw, s.temperature_c) == (528, 32, 1029, 120, 38)


@pytest.mark.parametrize("reply, why", [
    (packet(SID, STATUS[:4]), "too short, checksum right"),
    (packet(SID, b""), "no data"),
    (packet(SID, STATUS + b"\x00\x01"), "too long"),
    (packet(SID, STATUS[:3], length=10), "length byte promises more than arrives"),
    (packet(SID, STATUS, bad_checksum=True), "bad checksum"),
    (packet(SID + 1, STATUS), "another servo's id"),
    (packet(SID, STATUS)[:7], "truncated"),
    (b"", "no reply"),
    (b"\x00\x13\x37\xfe", "garbage only"),
])
def test_each_malformed_reply_is_a_bus_error(reply, why):
    bus, _ = bus_with([reply])
    with pytest.raises(BusError) as err:
        bus.read_status(SID)
    assert err.value.servo_id == SID, why


def test_a_short_reply_then_a_good_one_on_the_retry():
    bus, port = bus_with([packet(SID, STATUS[:4]), packet(SID, STATUS)], status_retries=1)
    assert bus.read_status(SID).position == 528 and len(port.written) == 2


def test_parse_status_refuses_any_other_length():
    assert isinstance(parse_status(SID, STATUS, 0), ServoStatus)
    for n in (0, 1, 7, 9):
        with pytest.raises(BusError, match=f"{n} data bytes, expected 8"):
            parse_status(SID, bytes(n), 0)


chunk = st.one_of(
    st.builds(lambda d, e: packet(SID, d, e), st.binary(max_size=12), st.integers(0, 0x7F)),  # any data length
    st.builds(lambda d: packet(SID, d, bad_checksum=True), st.binary(min_size=8, max_size=8)),
    st.builds(lambda i, d: packet(i, d), st.integers(0, 0xFD).filter(lambda i: i != SID), st.binary(max_size=10)),
    st.builds(lambda d, n: packet(SID, d)[:n], st.binary(max_size=10), st.integers(0, 12)),  # truncated
    st.builds(lambda d, n: packet(SID, d, length=n), st.binary(max_size=10), st.integers(0, 255)),  # lying length
    st.binary(max_size=16),  # garbage between packets (may hold 0xFF 0xFF)
)


@settings(max_examples=400, deadline=None)
@given(st.lists(chunk, max_size=5), st.booleans())
def test_fuzzed_replies_give_a_status_or_a_bus_error(chunks, retry):
    """Whatever arrives, read_status returns a status of this servo with 8 data bytes, or raises BusError."""
    bus, _ = bus_with([b"".join(chunks), packet(SID, STATUS)], status_retries=int(retry))
    try:
        s = bus.read_status(SID)
    except BusError as exc:
        assert exc.servo_id == SID
    else:
        assert s.servo_id == SID and 0 <= s.position <= 0xFFFF and s.error_bits <= 0x7F


@settings(max_examples=200, deadline=None)
@given(st.lists(chunk, max_size=4), st.sampled_from([(24, 1), (30, 2)]))
def test_fuzzed_replies_to_a_register_read_give_its_value_or_a_bus_error(chunks, reg):
    """The same for one register (torque enable: 1 byte, goal position: 2 bytes)."""
    bus, _ = bus_with([b"".join(chunks)])
    try:
        value, error = bus.read(SID, reg)
    except BusError as exc:
        assert exc.servo_id == SID
    else:
        assert 0 <= value < 256 ** reg[1] and error <= 0x7F


def test_a_register_reply_of_the_wrong_length_is_refused():
    bus, _ = bus_with([packet(SID, b"\x01\x02\x03")])  # 3 bytes to a 1-byte read
    with pytest.raises(BusError):
        bus.read(SID, (24, 1))
    bus, _ = bus_with([packet(SID, b"\x10\x02")])
    assert bus.read(SID, (30, 2)) == (0x0210, 0)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=20).filter(lambda g: b"\xff" not in g), st.binary(min_size=8, max_size=8),
       st.lists(st.integers(0, 0xFD).filter(lambda i: i != SID), max_size=2))
def test_a_valid_reply_after_garbage_and_other_ids_is_found(garbage, data, others):
    """Garbage without a header, then replies of other servos, then ours: ours is decoded exactly."""
    stream = garbage + b"".join(packet(i, data) for i in others) + packet(SID, data)
    bus, _ = bus_with([stream])
    s = bus.read_status(SID)
    assert s.position == data[0] | data[1] << 8 and s.temperature_c == data[7]


"""Exact float seconds <-> (sec, nanosec) and JointTrajectory <-> (names, times, positions) arrays.

`duration_from_seconds` rounds a float number of seconds to the nearest
nanosecond exactly (integer arithmetic on the float's binary value, ties to
even), so t = 1.9999999999999998 becomes (2, 0), never (1, 0) or
(1, 1000000000). `seconds_from_duration` is the correctly rounded inverse.
The pure functions import nothing from ROS; the message helpers import the
message types only when called. Used by driver_node, planner_node and the
evaluation, so every component reads a trajectory's times alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

NS_PER_S = 1_000_000_000


def duration_from_seconds(t: float) -> tuple[int, int]:
    """(sec, nanosec) with 0 <= nanosec < 1e9 nearest to t seconds (exact; ties to even); t finite."""
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t}")
    num, den = float(t).as_integer_ratio()
    q, r = divmod(num * NS_PER_S, den)
    if 2 * r > den or (2 * r == den and q & 1):
        q += 1
    sec, nsec = divmod(q, NS_PER_S)
    return int(sec), int(nsec)


def seconds_from_duration(sec: int, nanosec: int) -> float:
    """The float nearest to sec + nanosec * 1e-9 (correctly rounded integer division)."""
    return (int(sec) * NS_PER_S + int(nanosec)) / NS_PER_S


def stamp_id(sec: int, nanosec: int) -> str:
    """Trajectory / gait id from a header stamp: '<sec>.<nanosec:09d>'."""
    return f"{int(sec)}.{int(nanosec):09d}"


# ------------------------------------------------------------------ messages (lazy ROS imports)
def to_msg(joint_names: Sequence[str], times: Sequence[float], positions: Any, stamp: tuple[int, int] | None = None,
           frame_id: str = "") -> Any:
    """trajectory_msgs/JointTrajectory from names, times (T,) s and positions (T, J) rad."""
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    q = np.asarray(positions, dtype=float)
    msg = JointTrajectory()
    msg.joint_names = [str(n) for n in joint_names]
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = Time(sec=int(stamp[0]), nanosec=int(stamp[1]))
    points = []
    for t, row in zip(times, q, strict=True):
        pt = JointTrajectoryPoint()
        pt.positions = row.tolist()
        sec, nsec = duration_from_seconds(float(t))
        pt.time_from_start = Duration(sec=sec, nanosec=nsec)
        points.append(pt)
    msg.points = points
    return msg


def from_msg(msg: Any) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, times (T,) s, positions (T, J) rad) of a JointTrajectory; ValueError if a point's size differs."""
    names = list(msg.joint_names)
    n = len(names)
    times = np.empty(len(msg.points))
    positions = np.empty((len(msg.points), n))
    for k, pt in enumerate(msg.points):
        d = pt.time_from_start
        times[k] = seconds_from_duration(d.sec, d.nanosec)
        if len(pt.positions) != n:
            raise ValueError(f"point {k} has {len(pt.positions)} positions for {n} joint names")
        positions[k] = pt.positions
    return names, times, positions


def msg_id(msg: Any) -> str:
    """The trajectory id of a JointTrajectory: its header stamp as '<sec>.<nanosec:09d>'."""
    return stamp_id(msg.header.stamp.sec, msg.header.stamp.nanosec)


class _Cdr:
    """A cursor over a CDR (XCDR1) body; offsets and alignment relative to the byte after the 4-byte header."""

    def __init__(self, data: bytes):
        if len(data) < 4 or data[1] not in (0, 1):
            raise IndexError
        self.order = "<" if data[1] == 1 else ">"
        self.body = memoryview(data)[4:]
        self.pos = 0

    def align(self, n: int) -> None:
        self.pos = (self.pos + n - 1) // n * n

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.body):
            raise IndexError
        v = int.from_bytes(self.body[self.pos:self.pos + 4], "little" if self.order == "<" else "big")
        self.pos += 4
        return v

    def skip_string(self) -> str:
        n = self.u32()
        if self.pos + n > len(self.body):
            raise IndexError
        text = bytes(self.body[self.pos:self.pos + max(n - 1, 0)]).decode("utf-8", "replace")
        self.pos += n
        return text

    def skip_doubles(self) -> tuple[int, int]:
        """(count, offset of the first double)."""
        n = self.u32()
        if n:
            self.align(8)
        start = self.pos
        self.pos += 8 * n
        if self.pos > len(self.body):
            raise IndexError
        return n, start


def _header(c: _Cdr) -> tuple[tuple[int, int], list[str], int]:
    sec, nsec = c.u32(), c.u32()
    sec = sec - (1 << 32) if sec >= 1 << 31 else sec  # int32
    c.skip_string()  # frame_id
    names = [c.skip_string() for _ in range(c.u32())]
    return (sec, nsec), names, c.u32()


def cdr_peek(data: bytes) -> tuple[tuple[int, int], int] | None:
    """(header stamp, number of points) of a serialized JointTrajectory without deserializing it, or None."""
    try:
        c = _Cdr(data)
        stamp, _, n = _header(c)
        return stamp, n
    except IndexError:
        return None


def cdr_point_count(data: bytes) -> int | None:
    """Number of points of a serialized (CDR) JointTrajectory, read without deserializing it; None if the
    bytes do not parse. Lets a subscriber refuse a huge trajectory before building its Python objects."""
    got = cdr_peek(data)
    return None if got is None else got[1]


def _point_layout(c: _Cdr) -> tuple[list[int], list[int], int, int]:
    """Walk one JointTrajectoryPoint: (the 4 sequence sizes, offsets of their size fields, offset of the
    first position, offset of time_from_start); the cursor ends after the point."""
    counts, count_offs, first = [], [], 0
    for i in range(4):  # positions, velocities, accelerations, effort
        c.align(4)
        count_offs.append(c.pos)
        k, off = c.skip_doubles()
        counts.append(k)
        if i == 0:
            first = off
    c.align(4)
    t_off = c.pos
    c.pos += 8
    return counts, count_offs, first, t_off


def cdr_to_arrays(data: bytes) -> tuple[tuple[int, int], list[str], np.ndarray, np.ndarray] | None:
    """(stamp, names, times (T,) s, positions (T, J) rad) straight from a serialized JointTrajectory, with
    numpy gathers instead of one Python object per point (100,000 points in milliseconds).

    Needs every point laid out alike (the same sizes of positions, velocities, accelerations and
    effort): returns None otherwise, or if the bytes do not parse (deserialize the message instead).
    Raises ValueError if the positions do not match the names.
    """
    try:
        c = _Cdr(data)
        stamp, names, n = _header(c)
        if n == 0:
            return stamp, names, np.zeros(0), np.zeros((0, len(names)))
        starts, layouts = [], []
        for _ in range(min(n, 3)):  # a layout depends only on the offset mod 8: it repeats within 2 points
            starts.append(c.pos)
            layouts.append(_point_layout(c))
        if c.pos > len(c.body):
            return None
    except IndexError:
        return None
    counts = layouts[0][0]
    j = len(names)
    if counts[0] != j:
        raise ValueError(f"point 0 has {counts[0]} positions for {j} joint names")
    if any(lay[0] != counts for lay in layouts):
        return None
    # A point's size depends only on its offset mod 8 (the doubles' padding): after at most one point
    # the offsets repeat with period 1 or 2. Points [0, head) are read from their own layouts; point k >= head
    # is in class r = head + (k - head) % period, at offset starts[r] + (k - r) // period * stride.
    if n <= 3:
        head, period, stride = n, 1, 0
    else:
        head, period = next((h, q) for h in (0, 1) for q in (1, 2) if (starts[h + q] - starts[h]) % 8 == 0)
        stride = starts[head + period] - starts[head]
    body = np.frombuffer(c.body, dtype=np.uint8)
    f64, i32, u32 = np.dtype(c.order + "f8"), np.dtype(c.order + "i4"), np.dtype(c.order + "u4")

    def gather(off: int, count: int, size: int) -> np.ndarray:
        """(count, size) bytes: `size` bytes at off, off + stride, ... (a strided copy, no index arrays)."""
        return np.lib.stride_tricks.as_strided(body[off:], shape=(count, size), strides=(stride, 1)).copy()

    times = np.empty(n)
    positions = np.empty((n, j))
    classes = [(np.array([k]), k) for k in range(head)] + [
        (np.arange(r, n, period), r) for r in range(head, min(head + period, n))]
    for idx, r in classes:
        m = len(idx)
        _, count_offs, first, t_off = layouts[r]
        if t_off + 8 + (m - 1) * stride > len(body):
            return None
        for k, off in zip(counts, count_offs, strict=True):
            if np.any(gather(off, m, 4).view(u32)[:, 0] != k):
                return None  # a point of another shape: not one stride
        positions[idx] = gather(first, m, 8 * j).view(f64).reshape(m, j)
        tb = gather(t_off, m, 8)
        ns = tb[:, :4].copy().view(i32)[:, 0].astype(np.int64) * NS_PER_S + tb[:, 4:].copy().view(u32)[:, 0]
        times[idx] = ns.astype(np.float64) / NS_PER_S  # one rounding of an exact value (below 104 days)
    return stamp, names, times, positions

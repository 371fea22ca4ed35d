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
from collections.abc import Iterable, Sequence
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


def durations_from_seconds(times: Iterable[float]) -> list[tuple[int, int]]:
    return [duration_from_seconds(float(t)) for t in times]


def seconds_from_durations(pairs: Iterable[tuple[int, int]]) -> np.ndarray:
    return np.array([seconds_from_duration(s, n) for s, n in pairs], dtype=float)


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


def cdr_point_count(data: bytes) -> int | None:
    """Number of points of a serialized (CDR) JointTrajectory, read without deserializing it; None if the
    bytes do not parse. Lets a subscriber refuse a huge trajectory before building its Python objects."""
    try:
        if len(data) < 4 or data[1] not in (0, 1):
            return None
        order = "little" if data[1] == 1 else "big"
        body = memoryview(data)[4:]
        pos = 8  # header.stamp: int32 sec, uint32 nanosec

        def u32() -> int:
            nonlocal pos
            pos = (pos + 3) & ~3
            if pos + 4 > len(body):
                raise IndexError
            v = int.from_bytes(body[pos:pos + 4], order)
            pos += 4
            return v

        size = u32()  # frame_id (length includes the terminating NUL)
        pos += size
        for _ in range(u32()):  # joint_names
            size = u32()
            pos += size
        n = u32()
        return n if pos <= len(body) else None
    except IndexError:
        return None

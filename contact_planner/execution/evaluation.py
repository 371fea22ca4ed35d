"""Displacement per gait cycle from motion-capture poses (ROS-agnostic core).

A pose is a world position (m) and orientation quaternion (x, y, z, w) of the
robot's rigid body (geometric centre, forward axis = the body's local x).
`up` names the world's vertical axis: 'z' (ROS, vrpn_mocap) or 'y' (OptiTrack
Motive default). The ground plane keeps a right-handed (forward, left) pair:
(x, y) for z-up, (z, x) for y-up.

A run is one executed trajectory: it starts at the driver's start stamp and is
cut into cycles at the gait's cycle times (s from the start). Each cycle's
displacement is the geometric centre's motion from the cycle's start to its
end, in the body frame at the cycle's start (x forward, y left; BL) and the
rotation (rad, unwrapped). Boundary poses are interpolated between the poses
around them. A cycle is reported invalid, with the reason, when the poses it
uses have a gap longer than `max_gap_s`, a jump between consecutive poses,
a NaN pose or an out-of-order stamp inside it, when it has no poses, or when
the run ended during it. Given the servos' reported joint angles (add_joints, the driver's
joint_states) and `min_servo_motion_rad`, a cycle is also invalid when no joint state came during it
or none for JOINT_GAP_S (the driver stopped reporting), or no joint travelled that far in it (the servos
did not move: a frozen or dead driver, whose poses would otherwise read as a valid zero displacement);
the check applies once joint states have been heard. Every planned cycle that began is reported once;
work per pose is bounded by the cycles it completes (never by its stamp).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from contact_planner.core import se2

UP_AXES = ("z", "y")
JOINT_GAP_S = 1.0  # with the servo check: a cycle with a longer interval without joint states is invalid (s)
NAN3 = (math.nan, math.nan, math.nan)
DEFAULT_MIN_SERVO_MOTION_RAD = 0.02  # evaluation_node's servo check (rad): a cycle with less joint travel is invalid


def parse_up_axis(value) -> str:
    """'z' or 'y' from a parameter value; True is 'y' (a ROS command line reads `up_axis:=y` as YAML true)."""
    v = "y" if value is True else str(value).strip().lower()
    if v not in UP_AXES:
        raise ValueError(f"up axis must be one of {UP_AXES}, got {value!r}")
    return v


def planar_pose(position, quaternion, up: str = "z") -> tuple[float, float, float]:
    """(u, v, yaw) in the ground plane from a 3-D pose; yaw of the body's x axis about `up`."""
    if up not in UP_AXES:
        raise ValueError(f"up axis must be one of {UP_AXES}, got {up!r}")
    x, y, z, w = (float(c) for c in quaternion)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0 and all(math.isfinite(c) for c in (x, y, z, w))):
        raise ValueError("invalid orientation quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])  # R e_x
    p = np.asarray(position, float)
    if not np.isfinite(p).all():
        raise ValueError("invalid position")
    if up == "z":
        return float(p[0]), float(p[1]), math.atan2(fwd[1], fwd[0])
    return float(p[2]), float(p[0]), math.atan2(fwd[0], fwd[2])


def tilt_angle(quaternion, up: str = "z") -> float:
    """Angle (rad) of the rigid body's up axis (its local z) from the world's vertical `up` axis."""
    x, y, z, w = (float(c) for c in quaternion)
    n = x * x + y * y + z * z + w * w
    if not n > 0:
        return math.nan
    if up == "z":
        c = 1 - 2 * (x * x + y * y) / n  # (R e_z) . e_z
    else:
        c = 2 * (y * z - x * w) / n  # (R e_z) . e_y
    return math.acos(max(-1.0, min(1.0, c)))


def quaternion_product(a, b):
    """Hamilton product a b of quaternions given as (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def spatial_pose(u: float, v: float, yaw: float, up: str = "z", height: float = 0.0):
    """Inverse of planar_pose: world position (3,) m and quaternion (x, y, z, w) of a planar pose."""
    if up not in UP_AXES:
        raise ValueError(f"up axis must be one of {UP_AXES}, got {up!r}")
    h = 0.5 * yaw
    if up == "z":
        return (u, v, height), (0.0, 0.0, math.sin(h), math.cos(h))
    # y up: body x -> world z, body y -> world x, body z -> world y, then the yaw about world y
    return (v, height, u), quaternion_product((0.0, math.sin(h), 0.0, math.cos(h)), (-0.5, -0.5, -0.5, 0.5))


@dataclass(frozen=True)
class EvaluationLimits:
    """What makes a cycle invalid, and how long to wait for its poses (s, m, rad)."""

    max_gap_s: float = 0.1  # longest allowed interval without a pose
    max_jump_m: float = 0.05  # largest position change between consecutive poses
    max_jump_rad: float = 0.5  # largest heading change between consecutive poses
    max_clock_offset_s: float = 1.0  # poses stamped further from the node's clock are rejected
    settle_s: float = 0.5  # a cycle whose end no pose has reached yet is reported once the stream has been
    # silent this long after its end (a stream that is alive but late is waited for up to max_clock_offset_s)
    max_tilt_rad: float = math.radians(5.0)  # a cycle whose rigid body tilts more is marked tipped (still valid:
    # it is a measurement; define the rigid body level, its z axis the robot's up)

    def __post_init__(self):
        for k, v in self.__dict__.items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be positive, got {v}")


@dataclass
class CycleReport:
    """One cycle: stamps (s, driver clock), displacement (BL, rad) in the cycle's start body frame."""

    gait_id: str
    index: int
    start: float
    end: float
    dx_bl: float
    dy_bl: float
    dtheta_rad: float
    predicted: tuple[float, float, float]
    valid: bool
    reason: str = ""
    max_tilt_rad: float = math.nan  # largest tilt of the rigid body's up axis from the world's in the cycle
    tipped: bool = False  # max_tilt_rad above the limits' max_tilt_rad


@dataclass
class _GaitRun:
    gait_id: str
    edges: np.ndarray  # (K + 1,) absolute s
    predicted: list[tuple[float, float, float]]
    body_length: float
    next_cycle: int = 0
    stop_t: float | None = None
    stop_reason: str = ""
    reports: list[CycleReport] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.next_cycle >= self._n_cycles()

    def _n_cycles(self) -> int:
        k = len(self.edges) - 1
        if self.stop_t is not None:  # cycles that had not begun when the run ended are not reported
            k = min(k, int(np.searchsorted(self.edges[:-1], self.stop_t, side="left")))
        return k


class RunEvaluator:
    """Motion-capture poses in, one CycleReport per executed cycle out.

    Call add_pose for every pose (in arrival order), start_run / stop_run on
    the driver's status, and tick(now) periodically so that cycles whose poses
    never come are still reported.
    """

    def __init__(self, body_length: float, up: str = "z", limits: EvaluationLimits | None = None,
                 keep_s: float = 2.0, min_servo_motion_rad: float = 0.0):
        if not (body_length > 0 and math.isfinite(body_length)):
            raise ValueError(f"body length must be positive, got {body_length}")
        planar_pose((0, 0, 0), (0, 0, 0, 1), up)  # validates up
        self.body_length, self.up = body_length, up
        self.limits = limits or EvaluationLimits()
        self.keep_s = max(keep_s, 2 * self.limits.max_gap_s)
        self._t: list[float] = []
        self._p: list[tuple[float, float, float]] = []  # u, v (m), unwrapped yaw (rad)
        self._tilt: list[float] = []  # rad, the rigid body's up axis from the world's
        self._jumps: list[tuple[float, float, str]] = []  # (t0, t1] between consecutive poses
        self._points: list[tuple[float, str]] = []  # NaN poses and out-of-order stamps
        self._arrival = -math.inf  # node-clock time the last pose inside the clock window arrived (s)
        self.run: _GaitRun | None = None
        self.rejected = {"clock": 0, "order": 0, "nan": 0}
        if not (math.isfinite(min_servo_motion_rad) and min_servo_motion_rad >= 0):
            raise ValueError(f"min_servo_motion_rad must be >= 0, got {min_servo_motion_rad}")
        self.min_servo_motion_rad = float(min_servo_motion_rad)
        self._jt: list[float] = []  # joint-state stamps (s) and positions (rad), in arrival order
        self._jq: list[np.ndarray] = []

    def add_joints(self, t: float, positions) -> None:
        """A joint state of the servos (stamp s, positions rad); ignored unless finite and in order."""
        q = np.asarray(positions, float)
        if not math.isfinite(t) or q.ndim != 1 or not q.size or not np.isfinite(q).all():
            return
        if self._jt and q.shape != self._jq[-1].shape:  # another set of joints: a new history
            self._jt, self._jq = [], []
        if self._jt and t <= self._jt[-1]:
            return
        self._jt.append(t)
        self._jq.append(q)
        if len(self._jt) >= 1024:  # keep what the pending cycles can need (amortised: trims in chunks)
            pending = t if self.run is None else min(t, float(self.run.edges[self.run.next_cycle]))
            i = bisect.bisect_left(self._jt, pending - self.keep_s)
            if i > 512:
                del self._jt[:i], self._jq[:i]

    def _servo_reason(self, a: float, end: float) -> str:
        """'' or why the servos' joint states say this cycle did not move (see the module doc)."""
        if not self.min_servo_motion_rad or not self._jt:
            return ""
        lo, hi = bisect.bisect_left(self._jt, a), bisect.bisect_right(self._jt, end)
        if hi <= lo:
            last = self._jt[-1]
            when = f"the last {end - last:.2f} s before the cycle's end" if last < end else "the cycle"
            return f"no joint_states during the cycle (none in {when}: the driver stopped reporting)"
        t = np.array([a, *self._jt[lo:hi], end])
        gaps = np.diff(t)
        k = int(np.argmax(gaps))
        if gaps[k] > JOINT_GAP_S:
            return (f"joint_states stopped for {gaps[k]:.2f} s at {t[k] - a:+.2f} s into the cycle (the driver stopped "
                    f"reporting)")
        q = np.stack(self._jq[lo:hi])
        travel = float((q.max(0) - q.min(0)).max())
        if travel < self.min_servo_motion_rad:
            return (f"no servo motion in the cycle (largest joint travel {travel:.3f} rad < "
                    f"{self.min_servo_motion_rad:g} rad: servos frozen or the driver stopped)")
        return ""

    # -- runs -------------------------------------------------------------------------------------------------
    def start_run(self, gait_id: str, start: float, cycle_start_s, predicted=None,
                  body_length: float | None = None) -> list[CycleReport]:
        """Start a run at `start` (s) with cycle edges start + cycle_start_s (K + 1 values, increasing).

        predicted: K (dx_bl, dy_bl, dtheta_rad) or None. Returns the reports a
        running run still owed (it ends at this start).
        """
        edges = np.asarray(cycle_start_s, float)
        if edges.ndim != 1 or len(edges) < 2 or not np.isfinite(edges).all() or np.any(np.diff(edges) <= 0):
            raise ValueError("cycle times must be at least two increasing finite values")
        if not math.isfinite(start):
            raise ValueError("invalid start stamp")
        pred: list[tuple[float, float, float]] = (
            [(float(p[0]), float(p[1]), float(p[2])) for p in predicted] if predicted is not None else [])
        if predicted is not None and len(pred) != len(edges) - 1:
            raise ValueError(f"{len(pred)} predictions for {len(edges) - 1} cycles")
        pred += [NAN3] * (len(edges) - 1 - len(pred))
        out = []
        if self.run is not None:  # the old run ends here, and reports now what it has
            self.stop_run(self.run.gait_id, start, f"replaced by {gait_id}")
            out = self._complete(force=True)
        self.run = _GaitRun(gait_id, start + edges, pred, body_length or self.body_length)
        return out

    def stop_run(self, gait_id: str, t: float | None = None, reason: str = "") -> list[CycleReport]:
        """End the run `gait_id` at t (None: where it was planned to end); later cycles are not reported."""
        run = self.run
        if run is None or run.gait_id != gait_id:
            return []
        if t is not None and math.isfinite(t) and t < run.edges[-1]:
            run.stop_t, run.stop_reason = t, reason
        return self._complete()

    # -- poses ------------------------------------------------------------------------------------------------
    def add_pose(self, t: float, position, quaternion, now: float | None = None) -> tuple[list[CycleReport], str]:
        """Add a pose stamped t (s); returns the cycles it completes and why it was rejected ('' if used).

        The reason starts with its kind: 'clock:', 'order:', 'nan:' or 'stamp:'.
        """
        if not math.isfinite(t):
            return [], "stamp: not finite"
        if now is not None and abs(t - now) > self.limits.max_clock_offset_s:
            self.rejected["clock"] += 1
            return [], (f"clock: pose stamped {t - now:+.3f} s from the node's clock "
                        f"(limit {self.limits.max_clock_offset_s} s)")
        self._arrival = t if now is None else now
        if self._t and t <= self._t[-1]:
            self.rejected["order"] += 1
            self._points.append((self._t[-1], "out-of-order stamp"))
            return [], f"order: out-of-order stamp ({t - self._t[-1]:+.4f} s after the previous pose)"
        try:
            u, v, yaw = planar_pose(position, quaternion, self.up)
        except ValueError as exc:
            self.rejected["nan"] += 1
            self._points.append((t, "NaN pose"))
            return [], f"nan: {exc}"
        if self._t:
            pu, pv, pyaw = self._p[-1]
            dyaw = math.remainder(yaw - pyaw, 2 * math.pi)
            yaw = pyaw + dyaw
            dist = math.hypot(u - pu, v - pv)
            near = t - self._t[-1] <= self.limits.max_gap_s  # across a gap the gap itself is the finding
            if near and (dist > self.limits.max_jump_m or abs(dyaw) > self.limits.max_jump_rad):
                self._jumps.append((self._t[-1], t, f"jump of {dist:.3f} m, {dyaw:+.2f} rad"))
        self._t.append(t)
        self._p.append((u, v, yaw))
        self._tilt.append(tilt_angle(quaternion, self.up))
        out = self._complete()
        self._trim()
        return out, ""

    def tick(self, now: float) -> list[CycleReport]:
        """Report the cycles no pose has completed: once `now` is settle_s past a cycle's end and no pose has
        arrived for settle_s (the stream stopped), or max_clock_offset_s past it (the stream is too late)."""
        return self._complete(now=now)

    # -- internals --------------------------------------------------------------------------------------------
    def _complete(self, now: float | None = None, force: bool = False) -> list[CycleReport]:
        run = self.run
        if run is None:
            return []
        out = []
        latest = self._t[-1] if self._t else -math.inf
        while not run.done:
            k = run.next_cycle
            end = run.edges[k + 1] if run.stop_t is None else min(run.edges[k + 1], run.stop_t)
            ready = latest >= end or force or (now is not None and self._given_up(end, now))
            if not ready:
                break
            out.append(self._report(run, k, end))
            run.next_cycle += 1
        run.reports += out
        if run.done:
            self.run = None
        return out

    def _given_up(self, end: float, now: float) -> bool:
        """No pose can still complete a cycle that ended at `end` (node clock `now`, s)."""
        lim = self.limits
        silent = now - self._arrival >= lim.settle_s
        return now >= end + lim.settle_s and (silent or now >= end + max(lim.settle_s, lim.max_clock_offset_s))

    def _pose_at(self, t_arr: np.ndarray, t: float) -> tuple[float, float, float] | None:
        """Interpolated pose at t, or the nearest pose within max_gap_s when t is not bracketed."""
        n = len(t_arr)
        i = bisect.bisect_left(self._t, t)
        if i < n and t_arr[i] == t:
            return self._p[i]
        if 0 < i < n:
            w = (t - t_arr[i - 1]) / (t_arr[i] - t_arr[i - 1])
            a, b = np.asarray(self._p[i - 1]), np.asarray(self._p[i])
            return tuple(a + w * (b - a))
        j = i - 1 if i == n else i
        if 0 <= j < n and abs(t_arr[j] - t) <= self.limits.max_gap_s:
            return self._p[j]
        return None

    def _report(self, run: _GaitRun, k: int, end: float) -> CycleReport:
        a, b = float(run.edges[k]), float(run.edges[k + 1])
        reasons = []
        if end < b:
            reasons.append(f"run ended {end - a:.2f} s into the cycle" + (f" ({run.stop_reason})"
                                                                          if run.stop_reason else ""))
        t_arr = np.asarray(self._t)
        n = len(t_arr)
        lo = bisect.bisect_right(self._t, a) - 1  # last pose at or before a
        hi = bisect.bisect_left(self._t, end)  # first pose at or after end
        used = t_arr[max(lo, 0):min(hi, n - 1) + 1]  # the poses this cycle rests on
        pa, pb = self._pose_at(t_arr, a), self._pose_at(t_arr, end)
        if not ((used >= a) & (used <= end)).any():
            reasons.append("no motion-capture poses in the cycle")
        else:
            cand = [(float(g), float(t0)) for g, t0 in zip(np.diff(used), used[:-1], strict=True)]
            if lo < 0:
                cand.append((float(used[0] - a), a))
            if hi >= n:
                cand.append((float(end - used[-1]), float(used[-1])))
            g, t0 = max(cand) if cand else (0.0, a)
            if g > self.limits.max_gap_s:
                reasons.append(f"motion-capture gap of {g:.3f} s at {t0 - a:+.2f} s")
            jumps = [j for j in self._jumps if j[0] >= used[0] and j[1] <= used[-1]]
            if jumps:
                reasons.append(jumps[0][2] + (f" (and {len(jumps) - 1} more)" if len(jumps) > 1 else ""))
        for kind in ("NaN pose", "out-of-order stamp"):
            n = sum(1 for t, r in self._points if r == kind and a <= t < end)
            if n:
                reasons.append(f"{n} {kind}{'s' if n > 1 else ''}")
        servo = self._servo_reason(a, end)
        if servo:
            reasons.append(servo)
        if pa is None or pb is None:
            d = NAN3
            if not reasons:
                reasons.append("no pose at the cycle's start or end")
        else:
            rel = se2.relative(np.asarray(pa[:3], float), np.asarray(pb[:3], float))
            d = (rel[0] / run.body_length, rel[1] / run.body_length, rel[2])
        dx, dy, dth = (float(v) for v in d)
        inside = self._tilt[max(lo, 0):min(hi, len(self._tilt) - 1) + 1]  # the poses the cycle rests on
        tilt = max(inside) if inside else math.nan
        return CycleReport(run.gait_id, k, a, end, dx, dy, dth, predicted=run.predicted[k],
                           valid=not reasons, reason="; ".join(reasons), max_tilt_rad=tilt,
                           tipped=bool(tilt > self.limits.max_tilt_rad))

    def _trim(self) -> None:
        """Forget poses and events no pending cycle needs (amortised: trims in chunks)."""
        if len(self._t) < 512:
            return
        horizon = self._t[-1] - self.keep_s
        if self.run is not None:
            horizon = min(horizon, float(self.run.edges[self.run.next_cycle]) - self.keep_s)
        i = bisect.bisect_left(self._t, horizon)
        if i > 256:
            del self._t[:i], self._p[:i], self._tilt[:i]
            self._jumps = [j for j in self._jumps if j[1] >= horizon]
            self._points = [p for p in self._points if p[0] >= horizon]


def mean_valid(reports: list[CycleReport]) -> dict[str, float]:
    """Mean displacement per cycle over the valid reports (NaN if none), and their count."""
    ok = [r for r in reports if r.valid]
    if not ok:
        return {"dx_bl": math.nan, "dy_bl": math.nan, "dtheta_rad": math.nan, "cycles": 0}
    a = np.array([(r.dx_bl, r.dy_bl, r.dtheta_rad) for r in ok])
    m = a.mean(0)
    return {"dx_bl": float(m[0]), "dy_bl": float(m[1]), "dtheta_rad": float(m[2]), "cycles": len(ok)}

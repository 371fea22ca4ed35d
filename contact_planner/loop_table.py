"""The loop's report: per gait, predicted, offline-simulated and measured displacement per cycle
(body frame of each cycle's start; BL, BL, rad), their means, and the measured-vs-simulated agreement."""

from __future__ import annotations

import math
from typing import Any


def _row(c) -> tuple[float, float, float]:
    return (c.dx_bl, c.dy_bl, c.dtheta_rad)


def _fmt3(v) -> str:
    return "   ".join(f"{x:+7.3f}" for x in v) if v is not None else f"{'-':>7}   {'-':>7}   {'-':>7}"


MIN_MOTION_SHARE = 0.2  # a run whose measured mean cycle is below this share of the simulated one did not move
MIN_SIMULATED_BL = 0.005  # simulated mean cycle (BL) above which the motion check applies


def measured_share(sim_mean, meas_mean) -> float:
    """|measured| / |simulated| of the mean cycle's planar displacement (BL): 1 is the simulated distance."""
    ds = math.hypot(sim_mean[0], sim_mean[1])
    return math.hypot(meas_mean[0], meas_mean[1]) / ds if ds > 0 else math.inf


def _means(simulated, measured):
    sim = [_row(s) for s in simulated]
    meas = [_row(m) for m in measured if m.valid]
    mean = lambda rows: tuple(sum(v[i] for v in rows) / len(rows) for i in range(3)) if rows else None  # noqa: E731
    return mean(sim), mean(meas)


def motion_check(simulated, measured) -> str:
    """'' or why a run whose measured motion is near zero while the simulation moves is a failure."""
    s_mean, m_mean = _means(simulated, measured)
    if s_mean is None or m_mean is None or math.hypot(s_mean[0], s_mean[1]) < MIN_SIMULATED_BL:
        return ""
    share = measured_share(s_mean, m_mean)
    if share >= MIN_MOTION_SHARE:
        return ""
    return (f"the measured mean cycle moved {math.hypot(m_mean[0], m_mean[1]):.4f} BL, {share:.1%} of the "
            f"simulated {math.hypot(s_mean[0], s_mean[1]):.4f} BL (below {MIN_MOTION_SHARE:.0%}): the capture did "
            f"not see the robot move (is the motion-capture topic the robot's rigid body, is it tracking, did the "
            f"servos move?)")


def agreement(sim_mean, meas_mean) -> float:
    """|measured - simulated| / |simulated| of the mean cycle's planar displacement (BL)."""
    ds = math.hypot(sim_mean[0], sim_mean[1])
    return math.hypot(meas_mean[0] - sim_mean[0], meas_mean[1] - sim_mean[1]) / ds if ds > 0 else math.inf


def table(out: Any) -> tuple[str, float | None]:
    """One table per gait: predicted, offline-simulated and measured per cycle and mean; the agreement."""
    r = out.result
    sim = list(r.simulated)
    meas = {int(m.cycle_index): m for m in r.measured}
    n = len(sim)
    head = "          predicted (BL, BL, rad)       simulated (BL, BL, rad)       measured (BL, BL, rad)"
    sub = "  cycle    dx        dy        dth         dx        dy        dth         dx        dy        dth"
    lines = [head, sub]
    for k, s in enumerate(sim):
        pred = (s.predicted_dx_bl, s.predicted_dy_bl, s.predicted_dtheta_rad)
        m = meas.get(k)
        mv = _row(m) if m is not None else None
        flag = "" if m is None or m.valid else f"  invalid: {m.reason}"
        lines.append(f"  {k + 1:>5}  {_fmt3(pred)}   {_fmt3(_row(s))}   {_fmt3(mv)}{flag}")
    mean = lambda rows: tuple(sum(v[i] for v in rows) / len(rows) for i in range(3)) if rows else None  # noqa: E731
    p_mean = mean([(s.predicted_dx_bl, s.predicted_dy_bl, s.predicted_dtheta_rad) for s in sim])
    s_mean = mean([_row(s) for s in sim])
    valid = [_row(m) for m in meas.values() if m.valid]
    m_mean = mean(valid)
    lines.append(f"  {'mean':>5}  {_fmt3(p_mean)}   {_fmt3(s_mean)}   {_fmt3(m_mean)}")
    agree = None
    if m_mean is not None and s_mean is not None and len(valid) == n:
        agree = agreement(s_mean, m_mean)
        lines.append(f"  measured mean cycle: {measured_share(s_mean, m_mean):.1%} of the simulated distance; "
                     f"|difference| = {agree:.1%} of the simulated "
                     f"displacement ({math.hypot(m_mean[0] - s_mean[0], m_mean[1] - s_mean[1]):.4f} BL)")
    elif n:
        lines.append(f"  measured {len(valid)} valid of {n} cycles")
    return "\n".join(lines), agree

"""The loop's report: per gait, predicted, offline-simulated (quasi-static, and MuJoCo where the loop ran
its world) and measured displacement per cycle (body frame of each cycle's start; BL, BL, rad), their
means, and the agreement of the measured mean cycle with the offline run of the world it was measured in."""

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
    phys = getattr(out, "physics", None) or None
    head = "          predicted (BL, BL, rad)       quasi-static (BL, BL, rad)    "
    head += "MuJoCo offline (BL, BL, rad)  " if phys else ""
    head += "measured (BL, BL, rad)"
    sub = "  cycle" + "    dx        dy        dth      " * (4 if phys else 3)
    lines = [head, sub.rstrip()]
    for k, s in enumerate(sim):
        pred = (s.predicted_dx_bl, s.predicted_dy_bl, s.predicted_dtheta_rad)
        m = meas.get(k)
        mv = _row(m) if m is not None else None
        flag = "" if m is None or m.valid else f"  invalid: {m.reason}"
        cols = [_fmt3(pred), _fmt3(_row(s))]
        if phys:
            p = phys[k] if k < len(phys) else None
            cols.append(_fmt3((p["dx_bl"], p["dy_bl"], p["dtheta_rad"]) if p else None))
            if p:
                flag += f"  tilt {p['max_tilt_deg']:.1f} deg" + (" TIPPED" if p["tipped"] else "")
        lines.append(f"  {k + 1:>5}  " + "   ".join(cols) + f"   {_fmt3(mv)}{flag}")
    mean = lambda rows: tuple(sum(v[i] for v in rows) / len(rows) for i in range(3)) if rows else None  # noqa: E731
    p_mean = mean([(s.predicted_dx_bl, s.predicted_dy_bl, s.predicted_dtheta_rad) for s in sim])
    s_mean = mean([_row(s) for s in sim])
    ph_mean = mean([(p["dx_bl"], p["dy_bl"], p["dtheta_rad"]) for p in phys]) if phys else None
    valid = [_row(m) for m in meas.values() if m.valid]
    m_mean = mean(valid)
    cols = [_fmt3(p_mean), _fmt3(s_mean)] + ([_fmt3(ph_mean)] if phys else [])
    lines.append(f"  {'mean':>5}  " + "   ".join(cols) + f"   {_fmt3(m_mean)}")
    agree = None
    ref, ref_name = (ph_mean, "MuJoCo offline") if ph_mean is not None else (s_mean, "quasi-static")
    if m_mean is not None and ref is not None and len(valid) == n:
        agree = agreement(ref, m_mean)
        lines.append(f"  measured mean cycle: {measured_share(ref, m_mean):.1%} of the {ref_name} distance; "
                     f"|difference| = {agree:.1%} of the {ref_name} "
                     f"displacement ({math.hypot(m_mean[0] - ref[0], m_mean[1] - ref[1]):.4f} BL)")
    elif n:
        lines.append(f"  measured {len(valid)} valid of {n} cycles")
    return "\n".join(lines), agree

"""Static normal loads of the stance feet and the static stability margin.

Body frame (x forward, y left), origin at the mean of the segment midpoints,
which is the centre of mass for segments of equal mass (legs massless); the
robot YAML's body.com_offset_m moves it along the body x axis (a payload, a
heavier head: centre_of_mass), and the static loads and the stability margin
are taken about that point.
Static load model: the stance feet's normal loads N_i (shares of the weight W)
balance the weight and its moments about the centre of mass,
    sum N_i = W,   sum N_i p_i = W c   (c = 0, the CoM),
exactly for 3 non-collinear feet, as the minimum-norm solution for more. A
negative load means the robot tips: that stance is not statically stable at
that shape. The stability margin (m) is the signed distance of the CoM from
the support polygon's edges (the convex hull of the stance feet): positive
inside (the distance to the nearest edge), negative outside (the largest
violation of an edge line); two feet or fewer give no polygon (margin <= 0).
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from contact_planner.core.path import as_path
from contact_planner.core.robot import LegJoint, RobotModel, joint_specs
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.model.rft import equal_load, solve_sym3

LOAD_MODELS = ("equal", "static")  # a request may also say "": the model's default (planning.request)
MARGIN_SHARE = 0.5  # share of the roll that lands a lifted foot the default margin covers (default_margin)
TIPPING_SHARE = 1e-3  # share of the weight a tipping (negative-load) stance foot keeps in the friction balance


def static_loads(pos: np.ndarray, stance: np.ndarray, com: np.ndarray | None = None) -> np.ndarray:
    """Normal-load shares (..., F) of the weight: force and moment balance, minimum norm; zero in swing.

    pos (..., F, 2) foot positions (m) in the body frame; stance (..., F) bool;
    com (2,) centre of mass (default the body origin). Shares sum to 1 and
    balance the moment about the CoM; negative shares mean tipping. Fewer
    than 3 non-collinear stance feet: the least-squares shares.
    """
    s = np.asarray(stance, float)
    c = np.zeros(2) if com is None else np.asarray(com, float)
    p = np.asarray(pos, float) - c
    p = p / max(float(np.abs(p).max()), 1e-300)  # unit length scale: the balance is scale-free
    a = np.stack([np.ones_like(p[..., 0]), p[..., 0], p[..., 1]], -2) * s[..., None, :]  # (..., 3, F)
    h = np.einsum("...if,...jf->...ij", a, a)
    # the minimum-norm solution N = A^T (A A^T)^-1 e1; a tiny ridge keeps collinear stance finite
    ridge = 1e-14 * (h[..., 0, 0] + h[..., 1, 1] + h[..., 2, 2])[..., None, None] * np.eye(3)
    y = solve_sym3(h + ridge, np.broadcast_to(np.array([1.0, 0.0, 0.0]), h.shape[:-1]))
    return np.einsum("...if,...i->...f", a, y)


def centre_of_mass(robot: RobotModel) -> np.ndarray:
    """The centre of mass (2,) m in the body frame: body.com_offset_m along x, on the axis (y = 0)."""
    return np.array([float(robot.com_offset_m), 0.0])


def balanced_loads(pos: np.ndarray, stance: np.ndarray, com: np.ndarray | None = None) -> np.ndarray:
    """Static loads (..., F) that no foot pulls where the balance allows it: static_loads, then, while a foot
    would pull and at least three feet remain, the pulling feet unloaded and the balance solved again over the
    rest (an active set: four or more feet are statically indeterminate, and the minimum-norm shares of a stance
    with its CoM inside can still be negative). Balanced exactly wherever three non-collinear feet remain;
    negative only where the stance tips. com (2,): the centre of mass (default the body origin)."""
    st = np.array(np.broadcast_to(np.asarray(stance, bool), np.shape(pos)[:-1]))
    w = static_loads(pos, st, com)
    for _ in range(max(0, st.shape[-1] - 3)):
        neg = (w < -1e-12) & st
        rows = neg.any(-1) & ((st & ~neg).sum(-1) >= 3)
        if not rows.any():
            break
        st = np.where(rows[..., None], st & ~neg, st)
        w = np.where(rows[..., None], static_loads(pos, st, com), w)
    return w


def stability_margin(pos: np.ndarray, stance: np.ndarray, com: np.ndarray | None = None) -> np.ndarray:
    """Signed distance (...,) m of the CoM from the support polygon of the stance feet (see module doc)."""
    p = np.asarray(pos, float) - (np.zeros(2) if com is None else np.asarray(com, float))
    st = np.asarray(stance, bool)
    f = p.shape[-2]
    pairs = np.array(list(combinations(range(f), 2)))
    pi, pj = p[..., pairs[:, 0], :], p[..., pairs[:, 1], :]  # (..., P, 2)
    d = pj - pi
    length = np.linalg.norm(d, axis=-1)
    nrm = np.stack([-d[..., 1], d[..., 0]], -1) / np.maximum(length, 1e-300)[..., None]
    side = np.einsum("...pd,...fd->...pf", nrm, p) - (nrm * pi).sum(-1)[..., None]  # other feet's side
    both = st[..., pairs[:, 0]] & st[..., pairs[:, 1]]  # (..., P)
    tol = 1e-12
    others = st[..., None, :] & ~np.eye(f, dtype=bool)[pairs[:, 0]] & ~np.eye(f, dtype=bool)[pairs[:, 1]]
    pos_side = np.where(others, side > tol, False).any(-1)
    neg_side = np.where(others, side < -tol, False).any(-1)
    edge = both & ~(pos_side & neg_side) & (length > 0)
    sigma = np.where(pos_side, 1.0, np.where(neg_side, -1.0, 0.0))  # inner side; 0: collinear stance
    com_side = -(nrm * pi).sum(-1)  # n . (0 - p_i)
    dist = np.where(sigma != 0, sigma * com_side, -np.abs(com_side))
    dist = np.where(edge, dist, np.inf)
    out = dist.min(-1)
    return np.where(np.isfinite(out), out, -np.inf)  # no edge at all (fewer than 2 feet): no support


def load_shares(robot: RobotModel, pos: np.ndarray, stance: np.ndarray, model: str = "equal") -> np.ndarray:
    """Load shares (..., F) for the friction balance under a load model ('equal' | 'static').

    Static: the balance shares about the robot's centre of mass (balanced_loads, centre_of_mass) with
    negative (tipping) loads raised to a residual TIPPING_SHARE and the rest renormalised, so the Coulomb
    dissipation stays convex and well posed (a lone loaded foot would let
    the body spin freely); where that happens the stance is not statically
    stable (see `stability_margin`) and the `stable` constraint removes it.
    """
    if model == "equal":
        return equal_load(stance)
    if model != "static":
        raise ValueError(f"unknown load model {model!r} (expected one of {', '.join(LOAD_MODELS)})")
    w = np.maximum(balanced_loads(pos, stance, centre_of_mass(robot)), TIPPING_SHARE) * np.asarray(stance, float)
    total = w.sum(-1, keepdims=True)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), equal_load(stance))


def pattern_margins(robot: RobotModel, shapes: np.ndarray, patterns: np.ndarray | None = None) -> np.ndarray:
    """Stability margin (N, ...) m of every pattern at shapes (..., 2), about the robot's centre of mass."""
    pats = robot.patterns if patterns is None else np.asarray(patterns, bool)
    kin = foot_kinematics(robot, shapes)
    pos = kin.pos  # (..., F, 2)
    com = centre_of_mass(robot)
    return np.stack([stability_margin(pos, np.broadcast_to(pt, pos.shape[:-1]), com) for pt in pats])


def segment_margins(robot: RobotModel, path, patterns: np.ndarray | None = None, steps: int = 8) -> np.ndarray:
    """Minimum stability margin (N, M) m of each pattern over each path segment (ends and `steps` points)."""
    p = as_path(path)
    m = p.samples
    tau = 2 * np.pi * (np.arange(m)[:, None] + np.arange(steps + 1)[None, :] / steps) / m  # (M, steps+1)
    return pattern_margins(robot, p.shapes(tau), patterns).min(-1)


def stable_mask(robot: RobotModel, path, margin: float, patterns: np.ndarray | None = None,
                steps: int = 8) -> np.ndarray:
    """(N, M) bool: pattern I is statically stable with at least `margin` m all along segment j."""
    if not np.isfinite(margin):
        raise ValueError(f"the stability margin must be a finite number of metres, got {margin}")
    return segment_margins(robot, path, patterns, steps) >= margin


def gait_stability(robot: RobotModel, path, stance: np.ndarray, steps: int = 8) -> dict[str, float]:
    """Minimum margin (m) and statically stable fraction of the cycle for a stance per segment (M, F)."""
    p = as_path(path)
    m = p.samples
    tau = 2 * np.pi * (np.arange(m)[:, None] + (np.arange(steps) + 0.5)[None, :] / steps) / m
    kin = foot_kinematics(robot, p.shapes(tau))
    marg = stability_margin(kin.pos, np.broadcast_to(np.asarray(stance, bool)[:, None, :], kin.pos.shape[:-1]),
                            centre_of_mass(robot))
    return {"min_margin_m": float(marg.min()), "stable_fraction": float((marg >= 0).mean())}


def foot_lift_m(robot: RobotModel) -> float:
    """Smallest height (m) a swing lifts a foot: the leg hinge's swing (joints: swing_deg - stance_deg) turning
    the foot (physics: leg_drop_m below the hinge, body.leg_length_m out) about the hinge; hexapod 35 deg: 1.84 cm."""
    ph = robot.physics
    reach = robot.leg_length - min(ph.shoulder_offset_m, robot.leg_length)  # foot out from the hinge
    lifts = [ph.leg_drop_m - (ph.leg_drop_m * math.cos(a) - reach * math.sin(a))
             for a in (math.radians(abs(s.swing_deg - s.stance_deg)) for s in joint_specs(robot)
                       if isinstance(s, LegJoint))]
    return float(min(lifts))


def default_margin(robot: RobotModel) -> float:
    """The default stability margin (m): YAML `stable_margin_m`, else

        margin = MARGIN_SHARE * z_c * h_lift / track,

    z_c the centre-of-mass height (the segments' mid-plane with every foot down: physics foot_radius_m +
    leg_drop_m), h_lift the foot lift (foot_lift_m), track the distance between the left and right feet
    (2 body.leg_length_m). h_lift / track is the roll at which a lifted foot lands when the body tips over
    the feet of one side (hexapod: 17.6 deg, the 18-40 deg tilts MuJoCo shows in statically unstable
    stances); at that roll the CoM's ground projection moves z_c h_lift / track (hexapod 2.3 cm). The
    margin keeps the CoM inside the support polygon through MARGIN_SHARE of that roll: hexapod
    0.5 x 0.075 m x 0.0184 m / 0.06 m = 11.5 mm. Sources: the geometry of physics/spec.py; the share from
    the MuJoCo runs of issue 18 (gaits planned with a 1 cm margin and static loads tilted 0.5-0.9 deg,
    those with margin 0 tipped 18-40 deg).
    """
    if robot.stable_margin_m is not None:
        return float(robot.stable_margin_m)
    ph = robot.physics
    z_c = ph.foot_radius_m + ph.leg_drop_m
    track = 2.0 * robot.leg_length
    return round(MARGIN_SHARE * z_c * foot_lift_m(robot) / track, 4)

"""Static normal loads of the stance feet and the static stability margin.

Body frame (x forward, y left), origin at the mean of the segment midpoints,
which is the centre of mass for segments of equal mass (legs massless).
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

from itertools import combinations

import numpy as np

from contact_planner.core.path import as_path
from contact_planner.core.robot import RobotModel
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.model.rft import equal_load, solve_sym3

LOAD_MODELS = ("equal", "static")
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

    Static: the balance shares with negative (tipping) loads raised to a
    residual TIPPING_SHARE and the rest renormalised, so the Coulomb
    dissipation stays convex and well posed (a lone loaded foot would let
    the body spin freely); where that happens the stance is not statically
    stable (see `stability_margin`) and the `stable` constraint removes it.
    """
    if model == "equal":
        return equal_load(stance)
    if model != "static":
        raise ValueError(f"unknown load model {model!r} (expected one of {', '.join(LOAD_MODELS)})")
    w = np.maximum(static_loads(pos, stance), TIPPING_SHARE) * np.asarray(stance, float)
    total = w.sum(-1, keepdims=True)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), equal_load(stance))


def pattern_margins(robot: RobotModel, shapes: np.ndarray, patterns: np.ndarray | None = None) -> np.ndarray:
    """Stability margin (N, ...) m of every pattern at shapes (..., 2)."""
    pats = robot.patterns if patterns is None else np.asarray(patterns, bool)
    kin = foot_kinematics(robot, shapes)
    pos = kin.pos  # (..., F, 2)
    return np.stack([stability_margin(pos, np.broadcast_to(pt, pos.shape[:-1])) for pt in pats])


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
    marg = stability_margin(kin.pos, np.broadcast_to(np.asarray(stance, bool)[:, None, :], kin.pos.shape[:-1]))
    return {"min_margin_m": float(marg.min()), "stable_fraction": float((marg >= 0).mean())}

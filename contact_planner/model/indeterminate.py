"""Indeterminate stances: where the Coulomb balance has a flat valley of body velocities.

The quasi-static body velocity minimises the Coulomb dissipation D(xi) = sum_i N_i |u_i| (rft.py), which
is convex but not always strictly: along a direction v in which every sliding foot's velocity change
G_i v is parallel to its own slip (and no sticking foot moves), D is flat, and every xi on that segment
balances the forces. The solver's tie-break (rft.DELTA, a 1e-5 viscous share) then picks the body
velocity, not the physics. Four-foot stances with the feet in left-right pairs (L1 R1 L3 R3) under
equal loads are the common case: on the stored lateral free gait's arc over segments 43-47 the valley
spans dx -0.050..+0.055 BL and rotation 0.003..0.064 rad (issue 18).

`valley` measures it per point: the flattest direction of the dissipation's curvature at the solution
(the sliding feet's Hessian sum N_i G_i^T (I - s_i s_i^T) G_i / |u_i|; a sticking foot counts with
|u_i| floored at STICK of the speed scale) and the stretch of xi along it over which D stays within
VALLEY_TOL of its minimum (bisection on the exact D), both ways. The spread (the valley's length,
xi_hi - xi_lo) is integrated over a segment like its SE(2) step (`segment_valleys`). A segment whose
valley moves the cycle by more than SPREAD_BL (or SPREAD_RAD) is indeterminate: the true model does
not plan on it by default (TrueModelPlanner.plan masks it like an unstable stance and reports how
many cells it removed); static loads (loads.balanced_loads: unequal shares on a bent body) shrink most
of these valleys to nothing, so the default load model resolves them where it can.
"""

from __future__ import annotations

import numpy as np

from contact_planner.core.path import as_path
from contact_planner.core.robot import RobotModel
from contact_planner.model import rft
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.model.loads import load_shares

VALLEY_TOL = 1e-6  # relative excess of the dissipation that still counts as its minimum
STICK = 1e-6  # |u| floor (share of the speed scale) in the curvature of a sticking foot
SPREAD_BL = 0.005  # BL per segment: a valley wider than this (along dx or dy) is indeterminate
SPREAD_RAD = 0.005  # rad per segment: or wider than this in rotation
BISECT = 40


def dissipation_exact(fp: rft.FootProblem, xi: np.ndarray) -> np.ndarray:
    """The unsmoothed Coulomb dissipation sum w |G xi + g| (...,)."""
    return rft.dissipation(fp, xi, 0.0)


def valley(fp: rft.FootProblem, xi: np.ndarray, ell: float, tol: float = VALLEY_TOL
           ) -> tuple[np.ndarray, np.ndarray]:
    """(xi_lo, xi_hi) (..., 3): the ends of the flat valley through the minimiser xi along its flattest
    direction (module doc; ell, m: the length that makes a rotation rate a speed, half the body length);
    equal to xi where the balance is determinate."""
    scale = rft.solver_scales(fp)  # (...,)
    u = np.einsum("...fai,...i->...fa", fp.G, xi) + fp.g
    speed = np.sqrt((u * u).sum(-1))  # (..., F)
    floor = STICK * scale[..., None]
    s = u / np.maximum(speed, floor)[..., None]
    proj = np.eye(2) - np.einsum("...a,...b->...ab", s, s)  # across each foot's slip
    h = np.einsum("...f,...fai,...fab,...fbj->...ij", fp.w / np.maximum(speed, floor), fp.G, proj, fp.G)
    # xi = (v_x, v_y, omega): omega times the length `ell` compares with the speeds
    d = np.array([1.0, 1.0, 1.0 / ell])  # xi = d * y
    _, vec = np.linalg.eigh(h * d[:, None] * d[None, :])
    v = vec[..., :, 0] * d  # flattest direction in xi
    v = v / np.maximum(np.linalg.norm(v[..., :2], axis=-1) + np.abs(v[..., 2]) * ell, 1e-300)[..., None]
    d0 = dissipation_exact(fp, xi)
    limit = d0 * (1 + tol) + 1e-300
    ends = []
    for sign in (-1.0, 1.0):
        lo = np.zeros_like(d0)
        hi = np.broadcast_to(4 * scale / np.maximum(np.abs(fp.G[..., :2]).max((-1, -2, -3)), 1e-300),
                             d0.shape).copy()
        for _ in range(BISECT):
            mid = 0.5 * (lo + hi)
            inside = dissipation_exact(fp, xi + sign * mid[..., None] * v) <= limit
            lo = np.where(inside, mid, lo)
            hi = np.where(inside, hi, mid)
        ends.append(xi + sign * lo[..., None] * v)
    return ends[0], ends[1]


def point_valleys(robot: RobotModel, r: np.ndarray, rdot: np.ndarray, stance: np.ndarray, loads: str
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xi, xi_lo, xi_hi) (n, 3) at shapes r (n, 2), shape velocities rdot (n, 2), stances (n, legs)."""
    kin = foot_kinematics(robot, r)
    fp = rft.foot_problem(kin, rdot, load_shares(robot, kin.pos, stance, loads), robot.friction)
    xi, _ = rft.coulomb_solve(fp)
    lo, hi = valley(fp, xi, robot.body_length / 2)
    few = stance.sum(-1) < 2
    for a in (xi, lo, hi):
        a[few] = 0.0
    return xi, lo, hi


def segment_valleys(robot: RobotModel, path, patterns: np.ndarray | None = None, loads: str = "equal",
                    steps: int = 4) -> np.ndarray:
    """(N, M, 3) the spread of each (pattern, segment)'s body motion over its valley: |xi_hi - xi_lo|
    integrated over the segment (`steps` midpoints), in BL, BL and rad per segment."""
    p = as_path(path)
    pats = robot.patterns if patterns is None else np.asarray(patterns, bool)
    m = p.samples
    edges = 2 * np.pi * np.arange(m * steps + 1) / (m * steps)
    mid = 0.5 * (edges[1:] + edges[:-1])
    r, rdot = p.shapes(mid), p.velocity(mid)
    n = len(r)
    st = np.repeat(pats, n, axis=0)
    _, lo, hi = point_valleys(robot, np.tile(r, (len(pats), 1)), np.tile(rdot, (len(pats), 1)), st, loads)
    spread = np.abs(hi - lo).reshape(len(pats), m, steps, 3).sum(2) * (2 * np.pi / (m * steps))
    spread[..., :2] /= robot.body_length
    return spread




def label_valleys(robot: RobotModel, path, labels: np.ndarray, loads: str = "equal", steps: int = 4,
                  patterns: np.ndarray | None = None) -> np.ndarray:
    """(M, 3) segment_valleys of one labelling only (its pattern on each segment): BL, BL, rad per segment."""
    p = as_path(path)
    pats = robot.patterns if patterns is None else np.asarray(patterns, bool)
    lab = np.asarray(labels, int)
    m = p.samples
    edges = 2 * np.pi * np.arange(m * steps + 1) / (m * steps)
    mid = 0.5 * (edges[1:] + edges[:-1])
    _, lo, hi = point_valleys(robot, p.shapes(mid), p.velocity(mid), pats[np.repeat(lab, steps)], loads)
    spread = np.abs(hi - lo).reshape(m, steps, 3).sum(1) * (2 * np.pi / (m * steps))
    spread[:, :2] /= robot.body_length
    return spread


def indeterminate_mask(spread: np.ndarray) -> np.ndarray:
    """(...) bool of a valley spread (..., 3) (segment_valleys, label_valleys): wider than SPREAD_BL or SPREAD_RAD."""
    return (spread[..., :2].max(-1) > SPREAD_BL) | (spread[..., 2] > SPREAD_RAD)

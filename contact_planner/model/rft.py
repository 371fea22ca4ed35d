"""Ground reaction of stance feet and the quasi-static body-velocity solve.

A stance foot i at body-frame position p_i moves with world velocity (expressed
in the body frame) v_i = [1 0 -p_y; 0 1 p_x] xi + J_i(r) rdot, where
xi = (v_x, v_y, omega) is the body velocity (m/s, m/s, rad/s) and J_i = dp_i/dr.
In the foot's segment frame (t along, n across) the scaled velocity is
u_i = diag(m_t, m_n) [t.v_i, n.v_i] = G_i xi + g_i.

- Coulomb (elliptic, anisotropic) friction: F_i = -N_i R diag(m) u_i / |u_i|,
  m = (mu_along, mu_across); the force/torque balance is the stationarity
  condition of the dissipation D(xi) = sum_i N_i |u_i|, which is convex.
- Viscous drag: F_i = -N_i R diag(c) R^T v_i, m = sqrt(c); D = 1/2 sum N_i |u_i|^2,
  minimised by one linear solve.

The Coulomb minimiser is computed batched with damped Newton on the smoothed
dissipation sum N_i sqrt(|u_i|^2 + eps^2), continuation in eps from the viscous
solution down to eps = EPS_FINAL * scale (scale: the rms foot speed at xi = 0).
Where no foot sticks the smoothing error vanishes as eps^2; a sticking foot
contributes an error of order eps in xi.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contact_planner.core.robot import Friction
from contact_planner.model.kinematics import FootKinematics

EPS_SCHEDULE = tuple(10.0 ** -k for k in range(1, 10))  # relative eps: 1e-1 .. 1e-9
# Tie-breaking viscous term (relative): Coulomb balance can be indeterminate
# (a flat valley of minimisers); DELTA picks the least-dissipating one.
DELTA = 1e-5
EPS_FINAL = EPS_SCHEDULE[-1]


@dataclass(frozen=True)
class FootProblem:
    """Affine foot velocities u = G xi + g and load shares, broadcastable.

    G: (..., F, 2, 3); g: (..., F, 2); w: (..., F) normal load shares (sum 1 over stance).
    """

    G: np.ndarray
    g: np.ndarray
    w: np.ndarray


def foot_gains(friction: Friction) -> tuple[float, float]:
    """Scale (m_t, m_n) applied to (along, across) foot velocity."""
    if friction.model == "coulomb":
        return friction.along, friction.across
    return float(np.sqrt(friction.along)), float(np.sqrt(friction.across))


def foot_problem(kin: FootKinematics, rdot: np.ndarray, weights: np.ndarray, friction: Friction) -> FootProblem:
    """Linear foot-velocity model at shapes kin (batch ...) for shape velocities rdot.

    kin arrays (B..., F, ...); rdot (D..., 2) broadcast against B; weights (W..., F).
    Batch dimensions broadcast as numpy does.
    """
    mt, mn = foot_gains(friction)
    h = kin.heading
    t = np.stack([np.cos(h), np.sin(h)], -1)  # (..., F, 2)
    n = np.stack([-np.sin(h), np.cos(h)], -1)
    p = kin.pos
    cross_t = p[..., 0] * t[..., 1] - p[..., 1] * t[..., 0]
    cross_n = p[..., 0] * n[..., 1] - p[..., 1] * n[..., 0]
    G = np.stack(
        [np.concatenate([t, cross_t[..., None]], -1) * mt, np.concatenate([n, cross_n[..., None]], -1) * mn],
        -2,
    )  # (..., F, 2, 3)
    jr = (kin.jac @ np.asarray(rdot, float)[..., None, :, None])[..., 0]  # shape-induced foot velocity
    g = np.stack([mt * (t * jr).sum(-1), mn * (n * jr).sum(-1)], -1)
    return FootProblem(G=G, g=g, w=np.asarray(weights, float))


def equal_load(stance: np.ndarray) -> np.ndarray:
    """Normal-load shares (..., F): equal over the stance feet, zero in swing."""
    stance = np.asarray(stance, float)
    return stance / np.maximum(stance.sum(-1, keepdims=True), 1.0)


def viscous_solve(fp: FootProblem) -> np.ndarray:
    """Minimiser of 1/2 sum w |G xi + g|^2: the exact viscous body velocity (..., 3)."""
    G, g, w = fp.G, fp.g, fp.w
    H = np.einsum("...f,...fai,...faj->...ij", w, G, G)
    b = -np.einsum("...f,...fai,...fa->...i", w, G, g)
    return solve_sym3(H, b)


def solve_sym3(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched solve of symmetric 3x3 systems by cofactors (..., 3, 3), (..., 3)."""
    a, bb, c = H[..., 0, 0], H[..., 0, 1], H[..., 0, 2]
    d, e, f = H[..., 1, 1], H[..., 1, 2], H[..., 2, 2]
    return _cramer(a, bb, c, d, e, f, b[..., 0], b[..., 1], b[..., 2])


def _cramer(a, b, c, d, e, f, r0, r1, r2):
    """Solve [[a b c][b d e][c e f]] x = r elementwise; returns (..., 3)."""
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    det = np.where(np.abs(det) > 0, det, np.finfo(float).tiny)
    x0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    x1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    x2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    return np.stack([x0, x1, x2], -1)


def dissipation(fp: FootProblem, xi: np.ndarray, eps: float | np.ndarray = 0.0) -> np.ndarray:
    """Smoothed Coulomb dissipation sum w sqrt(|u|^2 + eps^2) (...,)."""
    u = np.einsum("...fai,...i->...fa", fp.G, xi) + fp.g
    return (fp.w * np.sqrt((u * u).sum(-1) + np.square(eps)[..., None])).sum(-1)


def coulomb_solve(
    fp: FootProblem, eps_schedule: tuple[float, ...] = EPS_SCHEDULE, newton_per_stage: int = 30,
    tol: float = 1e-11, delta: float = DELTA, balance_tol: float = 1e-8,
) -> tuple[np.ndarray, dict]:
    """Batched quasi-static Coulomb body velocity (..., 3) by smoothed damped Newton.

    Minimises sum w (sqrt(|u|^2 + eps^2) + delta |u|^2 / (2 scale)) with explicit
    3x3 algebra over flat arrays (foot axis last); each Newton stage works only
    on the points not yet converged. Returns xi and solver info.
    """
    bshape, G, g0, g1, w = _flat_problem(fp)
    flat = len(w)
    gtg = {(i, j): G[0][i] * G[0][j] + G[1][i] * G[1][j] for i in range(3) for j in range(i, 3)}
    x, still, scale = _viscous_start(fp, bshape, w, g0, g1)
    kappa = delta / scale  # weight of the tie-breaking quadratic

    iterations = 0
    work = 0
    unconverged = np.zeros(flat, bool)
    for stage, rel in enumerate(eps_schedule):
        last = stage == len(eps_schedule) - 1
        act = np.flatnonzero(~still)
        # the active points' problem, compacted as points converge (not gathered again every step)
        Ga = [[G[a][i][act] for i in range(3)] for a in range(2)]
        ga0, ga1, wa, ka, sa = g0[act], g1[act], w[act], kappa[act][:, None], scale[act]
        gtga = {k: v[act] for k, v in gtg.items()}
        xa = [x[i][act] for i in range(3)]
        for _ in range(newton_per_stage):
            if act.size == 0:
                break
            iterations += 1
            work += act.size
            eps2 = ((rel * sa) ** 2)[:, None]
            grad, dx, decrement, f0 = _newton_step(Ga, ga0, ga1, wa, ka, eps2, xa, gtga)
            step = _armijo(Ga, ga0, ga1, wa, ka, eps2, xa, dx, decrement, f0)
            xa = [xa[i] + step * dx[i] for i in range(3)]
            for i in range(3):
                x[i][act] = xa[i]
            size = np.sqrt(dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2) * step
            xnorm = np.sqrt(sum(xa[i] ** 2 for i in range(3)))
            limit = (tol if last else 1e-2 * rel) * (xnorm + sa)
            keep = size > limit
            if last:  # also the force balance (the gradient) in stiff, sticking directions
                keep |= np.sqrt(grad[0] ** 2 + grad[1] ** 2 + grad[2] ** 2) > balance_tol
            if last:
                unconverged[:] = False
                unconverged[act[keep]] = True
            if not keep.all():
                act = act[keep]
                Ga = [[v[keep] for v in row] for row in Ga]
                ga0, ga1, wa, ka, sa = ga0[keep], ga1[keep], wa[keep], ka[keep], sa[keep]
                gtga = {k: v[keep] for k, v in gtga.items()}
                xa = [v[keep] for v in xa]
    xi = np.stack(x, -1).reshape(bshape + (3,))
    info = {"iterations": iterations, "point_iterations": work / max(flat, 1), "eps_final": eps_schedule[-1],
            "delta": delta, "unconverged": int(unconverged.sum())}
    return xi, info


def _flat_problem(fp: FootProblem):
    """The broadcast problem over flat points (foot axis last): (batch shape, G[a][i] (P, F), g0, g1, w)."""
    shape = np.broadcast_shapes(fp.G.shape[:-2], fp.g.shape[:-1], fp.w.shape)
    bshape, nf = shape[:-1], shape[-1]
    flat = int(np.prod(bshape))
    Gf = np.broadcast_to(fp.G, shape + (2, 3)).reshape(flat, nf, 2, 3)
    G = [[np.ascontiguousarray(Gf[:, :, a, i]) for i in range(3)] for a in range(2)]
    gf = np.broadcast_to(fp.g, shape + (2,)).reshape(flat, nf, 2)
    g0, g1 = np.ascontiguousarray(gf[..., 0]), np.ascontiguousarray(gf[..., 1])
    w = np.ascontiguousarray(np.broadcast_to(fp.w, shape).reshape(flat, nf))
    return bshape, G, g0, g1, w


def _viscous_start(fp: FootProblem, bshape: tuple, w: np.ndarray, g0: np.ndarray, g1: np.ndarray):
    """Newton's start: the viscous solution, zero where no stance foot moves with the shape (degree-1
    homogeneity: the body stays still); ([x0, x1, x2] flat, still, the scale: rms foot speed at xi = 0)."""
    flat = len(w)
    x0 = viscous_solve(FootProblem(fp.G, fp.g, fp.w))
    x = [np.array(np.broadcast_to(x0[..., i], bshape).reshape(flat)) for i in range(3)]
    raw = np.sqrt((w * (g0 * g0 + g1 * g1)).sum(-1))
    still = ~(raw > 0)  # no shape motion under the stance feet: the body stays still (degree-1 homogeneity)
    scale = np.where(still, 1.0, raw)  # as solver_scales
    for i in range(3):
        x[i][still] = 0.0
    return x, still, scale


def _feet_sum(a: np.ndarray) -> np.ndarray:
    """a.sum(-1) over the feet (the last axis), bit for bit: numpy adds fewer than 8 terms in order from 0, so
    the columns are added in that order (several times faster on short rows); 8 or more feet: a.sum(-1)."""
    n = a.shape[-1]
    if not 1 <= n < 8:
        return a.sum(-1)
    out = 0.0 + a[..., 0]
    for j in range(1, n):
        out += a[..., j]
    return out


def _foot_velocity(xs, Ga, ga0, ga1):
    """u = G xi + g per foot, as its two components (P, F)."""
    u0 = Ga[0][0] * xs[0][:, None] + Ga[0][1] * xs[1][:, None] + Ga[0][2] * xs[2][:, None] + ga0
    u1 = Ga[1][0] * xs[0][:, None] + Ga[1][1] * xs[1][:, None] + Ga[1][2] * xs[2][:, None] + ga1
    return u0, u1


def _newton_step(Ga, ga0, ga1, wa, ka, eps2, xa, gtg):
    """Gradient, Newton direction (3x3 Cramer), decrement and objective of the smoothed dissipation at xa."""
    u0, u1 = _foot_velocity(xa, Ga, ga0, ga1)
    uu = u0 * u0 + u1 * u1
    s = np.sqrt(uu + eps2)
    ws3 = wa / (s * s * s)
    ws = wa / s + wa * ka
    q = [Ga[0][i] * u0 + Ga[1][i] * u1 for i in range(3)]
    grad = [_feet_sum(ws * q[i]) for i in range(3)]
    wq = [ws3 * q[i] for i in range(3)]  # ws3 * q_i * q_j as (ws3 * q_i) * q_j
    h = {k: _feet_sum(ws * v) - _feet_sum(wq[k[0]] * q[k[1]]) for k, v in gtg.items()}
    reg = 1e-14 * (h[0, 0] + h[1, 1] + h[2, 2]) + 1e-300
    dx = _cramer(h[0, 0] + reg, h[0, 1], h[0, 2], h[1, 1] + reg, h[1, 2], h[2, 2] + reg,
                 -grad[0], -grad[1], -grad[2])
    dx = [dx[:, 0], dx[:, 1], dx[:, 2]]
    decrement = -(grad[0] * dx[0] + grad[1] * dx[1] + grad[2] * dx[2])
    f0 = _feet_sum(wa * (s + 0.5 * ka * uu))
    return grad, dx, decrement, f0


ARMIJO_HALVINGS = 40  # the step is halved at most this often (then taken as it is)
ARMIJO_BLOCK = 8  # halvings tried together, per pending point, after a full step failed


def _armijo(Ga, ga0, ga1, wa, ka, eps2, xa, dx, decrement, f0) -> np.ndarray:
    """Armijo backtracking on the points that need it (step halved, at most ARMIJO_HALVINGS times); differences
    below the round-off of f count as no increase. The step per point: 2^-j for the first j that passes, tried
    in order; the points a full step fails try ARMIJO_BLOCK halvings at once (the same values as one halving at
    a time: each candidate's objective is computed alone, elementwise)."""
    step = np.ones(len(f0))
    v0, v1 = _foot_velocity([xa[i] + step * dx[i] for i in range(3)], Ga, ga0, ga1)
    vv = v0 * v0 + v1 * v1
    f1 = _feet_sum(wa * (np.sqrt(vv + eps2) + 0.5 * ka * vv))
    pend = np.flatnonzero(f1 > f0 * (1 + 4e-16) - 1e-4 * step * decrement)
    first = 1
    while pend.size and first < ARMIJO_HALVINGS:
        j = np.arange(first, min(first + ARMIJO_BLOCK, ARMIJO_HALVINGS))
        trial = np.broadcast_to(np.ldexp(1.0, -j), (pend.size, j.size))
        bad = _armijo_bad([[Ga[a][i][pend] for i in range(3)] for a in range(2)], ga0[pend], ga1[pend], wa[pend],
                          ka[pend], eps2[pend], [x[pend] for x in xa], [d[pend] for d in dx], decrement[pend],
                          f0[pend], trial)
        passed = ~bad
        found = passed.any(1)
        step[pend] = np.where(found, trial[np.arange(pend.size), passed.argmax(1)], np.ldexp(1.0, -int(j[-1]) - 1))
        pend = pend[~found]
        first = int(j[-1]) + 1
    return step


def _armijo_bad(Ga, ga0, ga1, wa, ka, eps2, xa, dx, decrement, f0, trial) -> np.ndarray:
    """(P, S) True where the step trial (P, S) does not decrease the objective enough (Armijo)."""
    xs = [xa[i][:, None] + trial * dx[i][:, None] for i in range(3)]  # (P, S)
    v0 = (Ga[0][0][:, None] * xs[0][..., None] + Ga[0][1][:, None] * xs[1][..., None]
          + Ga[0][2][:, None] * xs[2][..., None] + ga0[:, None])
    v1 = (Ga[1][0][:, None] * xs[0][..., None] + Ga[1][1][:, None] * xs[1][..., None]
          + Ga[1][2][:, None] * xs[2][..., None] + ga1[:, None])
    vv = v0 * v0 + v1 * v1
    f1 = _feet_sum(wa[:, None] * (np.sqrt(vv + eps2[:, None]) + 0.5 * ka[:, None] * vv))
    return f1 > f0[:, None] * (1 + 4e-16) - 1e-4 * trial * decrement[:, None]


def solve_body_velocity(fp: FootProblem, model: str) -> np.ndarray:
    """Quasi-static body velocity (..., 3) for the friction model ('coulomb' | 'viscous')."""
    if model == "viscous":
        return viscous_solve(fp)
    return coulomb_solve(fp)[0]


def foot_forces(fp: FootProblem, xi: np.ndarray, friction: Friction, kin: FootKinematics,
                eps: np.ndarray | float = 0.0, kappa: np.ndarray | float = 0.0) -> np.ndarray:
    """Ground reaction on each foot (..., F, 2) in the body frame (N per unit total load).

    Coulomb: -N R diag(m) (u / sqrt(|u|^2 + eps^2) + kappa u); a sticking foot,
    |u| ~ eps, gets a static force inside its friction ellipse; kappa is the
    solver's tie-breaking viscous share (DELTA / scale). Viscous: -N R diag(m) u.
    """
    u = np.einsum("...fai,...i->...fa", fp.G, xi) + fp.g
    mt, mn = foot_gains(friction)
    if friction.model == "coulomb":
        norm = np.sqrt((u * u).sum(-1, keepdims=True) + np.square(eps)[..., None, None])
        u = u / norm + np.asarray(kappa)[..., None, None] * u
    local = np.stack([mt * u[..., 0], mn * u[..., 1]], -1) * -fp.w[..., None]
    h = kin.heading
    c, s = np.cos(h), np.sin(h)
    return np.stack([c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1]], -1)


def solver_scales(fp: FootProblem) -> np.ndarray:
    """The per-point speed scale (...,) that sets eps and the tie-breaking weight."""
    return np.maximum(np.sqrt((fp.w * (fp.g * fp.g).sum(-1)).sum(-1)), 1e-300)


def coulomb_solve_reference(G: np.ndarray, g: np.ndarray, w: np.ndarray,
                            eps_schedule: tuple[float, ...] = EPS_SCHEDULE, delta: float = DELTA) -> np.ndarray:
    """One point, the per-point path: scipy.optimize (trust-exact) on the same objective.

    G (F, 2, 3), g (F, 2), w (F,). Same smoothed dissipation, tie-breaking term
    and eps continuation as the batched solver, started from the viscous
    solution; used by tests and the benchmark as an independent check.
    """
    from scipy.optimize import minimize, root

    scale = float(max(np.sqrt((w * (g * g).sum(-1)).sum()), 1e-300))
    kappa = delta / scale
    eps2 = 0.0

    def fun(x):
        u = G @ x + g
        uu = (u * u).sum(-1)
        s = np.sqrt(uu + eps2)
        q = np.einsum("fai,fa->fi", G, u)
        val = (w * (s + 0.5 * kappa * uu)).sum()
        grad = ((w / s + w * kappa)[:, None] * q).sum(0)
        return val, grad

    def hess(x):
        u = G @ x + g
        s = np.sqrt((u * u).sum(-1) + eps2)
        q = np.einsum("fai,fa->fi", G, u)
        gtg = np.einsum("fai,faj->fij", G, G)
        return np.einsum("f,fij->ij", w / s + w * kappa, gtg) - np.einsum("f,fi,fj->ij", w / s**3, q, q)

    x = viscous_solve(FootProblem(G, g, w))
    for rel in eps_schedule:
        eps2 = (rel * scale) ** 2
        x = minimize(fun, x, jac=True, hess=hess, method="trust-exact",
                     options={"gtol": 1e-15 * scale, "maxiter": 500}).x
    # trust-exact stops where function values stop resolving progress (stiff, sticking feet);
    # finish with scipy's root finder on the gradient, which is resolved much more finely
    sol = root(lambda z: fun(z)[1], x, jac=hess, method="lm", tol=1e-15)
    if sol.success and np.abs(fun(sol.x)[1]).max() <= np.abs(fun(x)[1]).max():
        x = sol.x
    return x

"""Per-segment SE(2) elements of a closed shape path on the full quasi-static model.

A closed shape path sampled at M points r_0 .. r_{M-1} (tau_j = 2 pi j / M)
is cut into M segments, segment j from r_j to r_{j+1 mod M}. With contacts
switching only at samples (body still), one cycle under a labelling I(j) is
exactly the product T[I(0), 0] T[I(1), 1] ... T[I(M-1), M-1] of body-frame
SE(2) elements T[pattern, segment] = (dx, dy, dtheta) (m, m, rad): each is
the simulator's own integration (simulate.body_velocity_batch: the nonlinear
Coulomb balance at every step; core.se2.exp_steps: the exact exponential)
over `steps` equal steps of tau, for all patterns and segments in one batch.

Paths: anything with `samples`, `shapes(tau)` and `velocity(tau)` (the
circle of gains.ShapePath, a contact_planner.core.path.ShapePath), or a plain
(M, 2) array of shapes (rad), which is taken as the trigonometric
interpolant of its samples (exact for circles, ellipses and Fourier curves
with fewer than M / 2 harmonics).
"""

from __future__ import annotations

import numpy as np

from contact_planner.core.path import PathLike, as_path
from contact_planner.core.robot import RobotModel
from contact_planner.core.se2 import compose_along, exp_steps
from contact_planner.model.simulate import (
    body_velocity_batch,
    body_velocity_parts,
    doubled_until_converged,
    path_steps,
    per_cycle_bl,
)


def segment_table(robot: RobotModel, path: PathLike | np.ndarray, patterns: np.ndarray | None = None,
                  steps: int = 8, loads: str = "equal", chunk: int = 400_000) -> np.ndarray:
    """T (N, M, 3): body-frame SE(2) element (m, m, rad) of segment j under pattern I.

    Every segment is split into `steps` equal steps of tau (midpoint body
    velocity, exact exponential), as simulate.cycle_steps does; all patterns,
    segments and steps are solved in batches of at most `chunk` points.
    """
    return segment_tables(robot, [path], patterns, steps, loads, chunk)[0]


def segment_tables(robot: RobotModel, paths: list, patterns: np.ndarray | None = None, steps: int = 8,
                   loads: str = "equal", chunk: int = 400_000) -> list[np.ndarray]:
    """segment_table of several paths at once: one batched solve (the solver's cost is mostly per call)."""
    ps = [as_path(p) for p in paths]
    pats = robot.patterns if patterns is None else np.asarray(patterns, bool)
    if pats.ndim != 2 or pats.shape[1] != len(robot.leg_names):
        raise ValueError(f"patterns must be (N, {len(robot.leg_names)}) bool, got shape {pats.shape}")
    if steps < 1:
        raise ValueError(f"steps per segment must be >= 1, got {steps}")
    r_all, v_all, dt_all, sizes = [], [], [], []
    for p in ps:
        m = p.samples
        edges = 2 * np.pi * np.arange(m * steps + 1) / (m * steps)
        mid = 0.5 * (edges[1:] + edges[:-1])
        r_all.append(p.shapes(mid))
        v_all.append(p.velocity(mid))
        dt_all.append(np.diff(edges))
        sizes.append(m)
    r, rdot, dt = np.concatenate(r_all), np.concatenate(v_all), np.concatenate(dt_all)
    n_pat, n_pts = len(pats), len(r)
    xi = np.empty((n_pat, n_pts, 3))
    per = max(1, chunk // n_pts)
    for a in range(0, n_pat, per):
        b = min(n_pat, a + per)
        stance = np.repeat(pats[a:b], n_pts, axis=0)
        xi[a:b] = body_velocity_batch(robot, np.tile(r, (b - a, 1)), np.tile(rdot, (b - a, 1)), stance,
                                      loads=loads).reshape(b - a, n_pts, 3)
    st = exp_steps(xi.reshape(-1, 3), np.tile(dt, n_pat)).reshape(n_pat, n_pts, 3)
    if not np.isfinite(st).all() or np.abs(st[..., 2]).max() > np.pi:
        raise ValueError("the quasi-static balance is degenerate on this path (a step turns the body by more "
                         "than pi or diverges)")
    out, start = [], 0
    for m in sizes:
        block = st[:, start:start + m * steps].reshape(n_pat, m, steps, 3)
        out.append(compose_along(block, axis=2))
        start += m * steps
    return out


def labelled_cycles(robot: RobotModel, paths: list, patterns: np.ndarray, labels: np.ndarray, steps: int = 4,
                    loads: str = "equal") -> np.ndarray:
    """One cycle (P, 3) (m, m, rad; start frame) of each path under one labelling, in one batched solve.

    labels (M,) index `patterns` per segment; every path has M samples and is
    stepped as segment_table does (`steps` equal steps of tau per segment,
    midpoint body velocity, exact exponential).
    """
    ps = [as_path(p) for p in paths]
    lab = np.asarray(labels, int)
    m = len(lab)
    if any(p.samples != m for p in ps):
        raise ValueError(f"every path needs {m} samples (one per label)")
    edges = 2 * np.pi * np.arange(m * steps + 1) / (m * steps)
    mid = 0.5 * (edges[1:] + edges[:-1])
    stance = np.asarray(patterns, bool)[np.repeat(lab, steps)]  # (M * steps, legs)
    r = np.concatenate([p.shapes(mid) for p in ps])
    rdot = np.concatenate([p.velocity(mid) for p in ps])
    xi = body_velocity_batch(robot, r, rdot, np.tile(stance, (len(ps), 1)), loads=loads)
    st = exp_steps(xi, np.tile(np.diff(edges), len(ps))).reshape(len(ps), m * steps, 3)
    return compose_along(st, axis=1)


def simulate_labels(robot: RobotModel, path: PathLike | np.ndarray, patterns: np.ndarray, labels: np.ndarray,
                    loads: str = "equal", tol_bl: float = 1e-4, start_steps: int = 4,
                    max_steps: int = 64) -> dict:
    """One cycle of a labelling on any closed path, simulated as simulate.simulate_gait does a gait.

    simulate.path_steps over every segment split into n equal steps, n doubled
    until halving the step moves the cycle's dx, dy by less than tol_bl BL.
    Returns dx_bl, dy_bl (start frame), dtheta_rad, steps_per_segment, convergence_bl.
    """
    p = as_path(path)
    m = p.samples
    table = np.asarray(patterns, bool)[np.asarray(labels, int)]  # (M, legs)
    if len(table) != m:
        raise ValueError(f"{len(table)} labels for a path of {m} samples")

    def stance(t):
        return table[np.floor(np.asarray(t) / (2 * np.pi) * m).astype(int) % m]

    def cycle(n):
        edges = 2 * np.pi * np.arange(m * n + 1) / (m * n)
        return per_cycle_bl(path_steps(robot, p.shapes, p.velocity, stance, edges, loads=loads)[0],
                            robot.body_length).to_dict()

    def two_cycles(n1, n2):  # as cycle(n1), cycle(n2), their body velocities in one solve
        edges = [2 * np.pi * np.arange(m * n + 1) / (m * n) for n in (n1, n2)]
        mids = [0.5 * (e[1:] + e[:-1]) for e in edges]
        xis = body_velocity_parts([(robot, p.shapes(t), p.velocity(t), stance(t)) for t in mids], loads=loads)
        return tuple(per_cycle_bl(exp_steps(xi, np.diff(e)), robot.body_length).to_dict()
                     for xi, e in zip(xis, edges, strict=True))

    n, cur, change = doubled_until_converged(
        cycle, lambda a, b: max(abs(a[k] - b[k]) for k in ("dx_bl", "dy_bl")), start_steps, tol_bl, max_steps,
        evaluate_two=two_cycles)
    return {**cur, "steps_per_segment": n, "convergence_bl": float(change)}

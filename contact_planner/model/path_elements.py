"""Per-segment SE(2) elements of a closed shape path on the full quasi-static model.

A closed shape path sampled at M points r_0 .. r_{M-1} (tau_j = 2 pi j / M)
is cut into M segments, segment j from r_j to r_{j+1 mod M}. With contacts
switching only at samples (body still), one cycle under a labelling I(j) is
exactly the product T[I(0), 0] T[I(1), 1] ... T[I(M-1), M-1] of body-frame
SE(2) elements T[pattern, segment] = (dx, dy, dtheta) (m, m, rad): each is
the simulator's own integration (simulate.body_velocity_batch: the nonlinear
Coulomb balance at every step; simulate.se2_steps: the exact exponential)
over `steps` equal steps of tau, for all patterns and segments in one batch.

Paths: anything with `samples`, `shapes(tau)` and `velocity(tau)` (the
circle of gains.ShapePath, a contact_planner.core.path.ShapePath), or a plain
(M, 2) array of shapes (rad), which is taken as the trigonometric
interpolant of its samples (exact for circles, ellipses and Fourier curves
with fewer than M / 2 harmonics).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.model.simulate import body_velocity_batch, se2_steps


class PathLike(Protocol):
    @property
    def samples(self) -> int: ...

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray: ...

    def velocity(self, tau: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SampledPath:
    """Trigonometric interpolant r(tau) of M closed-path samples (M, 2) rad, tau_j = 2 pi j / M."""

    points: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.points, float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 4:
            raise ValueError(f"a shape path is an (M, 2) array with M >= 4, got shape {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("the shape path has non-finite samples")
        object.__setattr__(self, "points", p)

    @property
    def samples(self) -> int:
        return len(self.points)

    @property
    def tau(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.samples) / self.samples

    def _coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.samples
        c = np.fft.rfft(self.points, axis=0) / m  # (m//2 + 1, 2)
        k = np.arange(len(c))
        w = np.where((k == 0) | ((m % 2 == 0) & (k == m // 2)), 1.0, 2.0)  # one-sided weights
        return c * w[:, None], k

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray:
        if tau is None:
            return self.points
        c, k = self._coefficients()
        e = np.exp(1j * np.multiply.outer(np.asarray(tau, float), k))  # (..., K)
        return np.real(e @ c)

    def velocity(self, tau: np.ndarray) -> np.ndarray:
        """dr/dtau (..., 2) rad per rad of phase."""
        c, k = self._coefficients()
        e = 1j * k * np.exp(1j * np.multiply.outer(np.asarray(tau, float), k))
        return np.real(e @ c)


def as_path(path: PathLike | np.ndarray) -> PathLike:
    """A path object from a path or an (M, 2) array of samples."""
    if isinstance(path, np.ndarray) or isinstance(path, (list, tuple)):
        return SampledPath(np.asarray(path, float))
    for attr in ("samples", "shapes", "velocity"):
        if not hasattr(path, attr):
            raise ValueError(f"a shape path needs `{attr}` (got {type(path).__name__})")
    return path


def se2_compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Products a . b of body-frame SE(2) elements (..., 3): b expressed in the frame a ends in."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     a[..., 2] + b[..., 2]], -1)


def compose_along(steps: np.ndarray, axis: int = -2) -> np.ndarray:
    """Net SE(2) element of a run of body-frame steps along `axis` (steps (..., n, ..., 3))."""
    st = np.moveaxis(steps, axis, -2)
    theta = np.cumsum(st[..., 2], -1) - st[..., 2]  # heading before each step
    c, s = np.cos(theta), np.sin(theta)
    dx = (c * st[..., 0] - s * st[..., 1]).sum(-1)
    dy = (s * st[..., 0] + c * st[..., 1]).sum(-1)
    return np.stack([dx, dy, st[..., 2].sum(-1)], -1)


def compose_labels(table: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Net SE(2) element (3,) of one cycle: T[labels[j], j] composed in segment order."""
    lab = np.asarray(labels, int)
    return compose_along(table[lab, np.arange(len(lab))], axis=0)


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
    st = se2_steps(xi.reshape(-1, 3), np.tile(dt, n_pat)).reshape(n_pat, n_pts, 3)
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
    st = se2_steps(xi, np.tile(np.diff(edges), len(ps))).reshape(len(ps), m * steps, 3)
    return compose_along(st, axis=1)


def converged_table(robot: RobotModel, path: PathLike | np.ndarray, patterns: np.ndarray | None = None,
                    tol_bl: float = 1e-5, start_steps: int = 4, max_steps: int = 64,
                    loads: str = "equal") -> tuple[np.ndarray, int, float]:
    """segment_table refined (steps doubled) until no element moves by more than tol_bl BL.

    Returns (T, steps, change_bl): the last change bounds how far any
    labelling's cycle can move per segment; the table is the finer one.
    """
    n = start_steps
    prev = segment_table(robot, path, patterns, n, loads)
    while True:
        n2 = 2 * n
        cur = segment_table(robot, path, patterns, n2, loads)
        change = float(np.abs(cur[..., :2] - prev[..., :2]).max() / robot.body_length)
        if change < tol_bl or n2 >= max_steps:
            return cur, n2, change
        prev, n = cur, n2


def simulate_labels(robot: RobotModel, path: PathLike | np.ndarray, patterns: np.ndarray, labels: np.ndarray,
                    loads: str = "equal", tol_bl: float = 1e-4, start_steps: int = 4,
                    max_steps: int = 64) -> dict:
    """One cycle of a labelling on any closed path, simulated as simulate.simulate_gait does a gait.

    simulate.path_steps over every segment split into n equal steps, n doubled
    until halving the step moves the cycle's dx, dy by less than tol_bl BL.
    Returns dx_bl, dy_bl (start frame), dtheta_rad, steps_per_segment, convergence_bl.
    """
    from contact_planner.model.simulate import path_steps, per_cycle_bl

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

    n, prev = start_steps, cycle(start_steps)
    while True:
        cur = cycle(2 * n)
        change = max(abs(cur[k] - prev[k]) for k in ("dx_bl", "dy_bl"))
        n *= 2
        if change < tol_bl or n >= max_steps:
            return {**cur, "steps_per_segment": n, "convergence_bl": float(change)}
        prev = cur

"""Gains tables: what each contact pattern gains on each path segment.

The gait path (`path.ShapePath`) is sampled at M shapes r_0 .. r_{M-1},
traversed one way round; segment j runs from r_j to r_{j+1 mod M}. The displacement table D (N, M, 3)
holds the body-frame displacement (m, m, rad) of segment j under pattern I:
- field "potential": P_I(r_{j+1}) - P_I(r_j) (the paper's curl-free model),
- field "line": the line integral of A_I along the path segment (exact for
  the linearised connection model; Gauss-Legendre quadrature in the path phase).
A direction is a weight vector c over (x, y, theta); the gains table is
c . D (N, M), in metres (or radians for "turn"). Every solver takes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from contact_planner.core import cache
from contact_planner.core.direction import direction_weights
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel
from contact_planner.model.connection import Atlas
from contact_planner.planning.request import FAST_FIELD_MODELS


def default_path(robot: RobotModel, samples: int | None = None) -> ShapePath:
    """The robot's default gait path (its YAML's circle), with `samples` shapes (default: the YAML's)."""
    return ShapePath.circle(robot.gait_radius, robot.gait_samples if samples is None else int(samples))


GRID_TOL = 1e-9  # rad: a path this close to the atlas boundary is on it (rounding of shifted Fourier paths)


def path_outside_grid(atlas: Atlas, path: ShapePath) -> str:
    """'' when the path lies on the atlas grid (its boundary included, within GRID_TOL), else the reason."""
    lim = np.minimum(-np.array([atlas.ax1[0], atlas.ax2[0]]), [atlas.ax1[-1], atlas.ax2[-1]])
    reach = path.max_abs()  # exact for circles, dense sampling otherwise
    if np.all(reach <= lim + GRID_TOL):
        return ""
    return (f"the gait path (reaching {reach[0]:.3f}, {reach[1]:.3f} rad) leaves the atlas grid "
            f"(+-{lim[0]:.3f}, +-{lim[1]:.3f} rad)")


def _on_grid(atlas: Atlas, r: np.ndarray) -> np.ndarray:
    """Shapes (..., 2) moved onto the grid where rounding put them outside it (by at most GRID_TOL)."""
    return np.clip(r, [atlas.ax1[0], atlas.ax2[0]], [atlas.ax1[-1], atlas.ax2[-1]])


def displacement_table(atlas: Atlas, path: ShapePath, field: str = "potential", nodes: int = 8) -> np.ndarray:
    """Body-frame displacement (N, M, 3) of each path segment under each pattern (m, m, rad).

    A path on the atlas boundary is inside it (the interpolation is clamped to the grid there). The bicubic
    spline's coefficients come from one sparse direct solve for all columns (scipy's default, an iterative
    solve a column at a time to 1e-6, took 6.7 s for the centipede's 794 patterns at grid 11 and missed the
    grid values by 2e-5; direct: 0.02 s, exact at the grid points)."""
    if field not in FAST_FIELD_MODELS:
        raise ValueError(f"unknown field model {field!r} (expected one of {', '.join(FAST_FIELD_MODELS)})")
    why = path_outside_grid(atlas, path)
    if why:
        raise ValueError(why)
    from scipy.interpolate import RegularGridInterpolator  # ~0.3 s to import: not on the nodes' start-up path
    from scipy.sparse.linalg import spsolve

    n = len(atlas.patterns)
    if field == "potential":
        values = np.moveaxis(atlas.P, 0, 2).reshape(len(atlas.ax1), len(atlas.ax2), n * 3)
        interp = RegularGridInterpolator((atlas.ax1, atlas.ax2), values, method="cubic", solver=spsolve)
        p = interp(_on_grid(atlas, path.shapes())).reshape(path.samples, n, 3).transpose(1, 0, 2)
        return np.roll(p, -1, axis=1) - p
    # line integral: Gauss-Legendre in tau over each segment
    x, wq = np.polynomial.legendre.leggauss(nodes)
    dtau = 2 * np.pi / path.samples
    tau = path.tau[:, None] + (x[None, :] + 1) * dtau / 2  # (M, q)
    values = np.moveaxis(atlas.A, 0, 2).reshape(len(atlas.ax1), len(atlas.ax2), n * 6)
    interp = RegularGridInterpolator((atlas.ax1, atlas.ax2), values, method="cubic", solver=spsolve)
    a = interp(_on_grid(atlas, path.shapes(tau))).reshape(path.samples, len(x), n, 3, 2)
    v = path.velocity(tau)  # (M, q, 2)
    integrand = np.einsum("mqnij,mqj->nmqi", a, v)
    return (integrand * wq[None, None, :, None]).sum(2) * dtau / 2


TABLE_VERSION = 2  # of the stored tables: bump when displacement_table's numbers change


def table_cache_file(atlas: Atlas, path: ShapePath, field: str = "potential") -> Path | None:
    """Where the displacement table of (atlas, path, field) is stored: beside the atlas's cache file
    (None for an atlas without one), named by cache.cache_file `<atlas file stem>-table-<hash>.npy`, the
    hash of the atlas file's name, the path, the field model and TABLE_VERSION."""
    if not atlas.cache_path:
        return None
    f = Path(atlas.cache_path)
    digest = cache.key({"v": TABLE_VERSION, "atlas": f.name, "path": path.to_dict(), "field": field}, 32)
    return cache.cache_file(f.parent, (f.stem, "table"), digest, ".npy")


def cached_displacement_table(atlas: Atlas, path: ShapePath, field: str = "potential") -> np.ndarray:
    """displacement_table, loaded from its cache file when stored there, else computed and stored.

    A start-up saving: loading takes milliseconds where computing imports scipy's interpolation (about
    0.3 s); the computation itself takes 5 ms for the hexapod, 20 ms for the centipede (grid 11)."""
    return cache.stored_array(table_cache_file(atlas, path, field), (len(atlas.patterns), path.samples, 3),
                              lambda: displacement_table(atlas, path, field))


def gains_table(disp: np.ndarray, direction: str | np.ndarray) -> np.ndarray:
    """Gain (N, M) along a direction: weights . displacement."""
    c = direction_weights(direction) if isinstance(direction, str) else np.asarray(direction, float)
    return disp @ c

"""Hodge-Helmholtz potentials of 2-D vector fields on a regular grid.

The curl-free part of a field a(r) on the rectangle is grad P, with P the
least-squares solution of grad P = a (natural boundary conditions): minimise
sum over grid edges of weight * (dP/h - a_edge)^2, where a_edge is the
trapezoid (mean of the two end values) of the field component along the edge
and the weight is the edge's trapezoid share of the area (half on the
boundary). This is second-order accurate. The gauge is P(0) = 0, with P(0)
interpolated bilinearly so that any grid that contains r = 0 works.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class GridPotential:
    """Least-squares potential solver for one grid (axes in rad, increasing)."""

    ax1: np.ndarray
    ax2: np.ndarray

    @cached_property
    def _system(self):
        import scipy.sparse as sp  # here, not at import: loading a cached atlas needs no solver
        from scipy.sparse.linalg import factorized

        n1, n2 = len(self.ax1), len(self.ax2)
        h1, h2 = np.diff(self.ax1), np.diff(self.ax2)
        idx = np.arange(n1 * n2).reshape(n1, n2)
        # x-edges (i, j) -> (i+1, j); trapezoid weight in the transverse direction
        t2 = np.zeros(n2)
        t2[:-1] += h2 / 2
        t2[1:] += h2 / 2
        t1 = np.zeros(n1)
        t1[:-1] += h1 / 2
        t1[1:] += h1 / 2
        ex_a, ex_b = idx[:-1, :].ravel(), idx[1:, :].ravel()
        ex_h = np.repeat(h1, n2)
        ex_w = (h1[:, None] * t2[None, :]).ravel()
        ey_a, ey_b = idx[:, :-1].ravel(), idx[:, 1:].ravel()
        ey_h = np.tile(h2, n1)
        ey_w = (t1[:, None] * h2[None, :]).ravel()
        a = np.concatenate([ex_a, ey_a])
        b = np.concatenate([ex_b, ey_b])
        h = np.concatenate([ex_h, ey_h])
        wt = np.concatenate([ex_w, ey_w])
        m = len(a)
        rows = np.concatenate([np.arange(m), np.arange(m)])
        D = sp.csr_matrix((np.concatenate([1 / h, -1 / h]), (rows, np.concatenate([b, a]))), shape=(m, n1 * n2))
        L = (D.T @ sp.diags(wt) @ D).tocsc()
        pin = int(np.argmin(np.abs(self.ax1))) * n2 + int(np.argmin(np.abs(self.ax2)))
        keep = np.setdiff1d(np.arange(n1 * n2), [pin])
        solve = factorized(L[keep][:, keep].tocsc())
        return D, wt, keep, solve, (len(ex_a), ex_a, ex_b, ey_a, ey_b)

    def edge_means(self, field: np.ndarray) -> np.ndarray:
        """Trapezoid edge values (..., n_edges) of a field (..., n1, n2, 2)."""
        n_ex = (len(self.ax1) - 1) * len(self.ax2)
        fx = 0.5 * (field[..., :-1, :, 0] + field[..., 1:, :, 0])
        fy = 0.5 * (field[..., :, :-1, 1] + field[..., :, 1:, 1])
        out = np.concatenate([fx.reshape(fx.shape[:-2] + (-1,)), fy.reshape(fy.shape[:-2] + (-1,))], -1)
        assert out.shape[-1] == n_ex + len(self.ax1) * (len(self.ax2) - 1)
        return out

    def potential(self, field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Potential P (..., n1, n2) with P(0) = 0, and the relative residual (...,).

        field: (..., n1, n2, 2), components along ax1 and ax2. The residual is
        ||a - grad P|| / ||a|| in the weighted edge norm: the share of the
        field that the potential leaves out (its curl part).
        """
        D, wt, keep, solve, _ = self._system
        n1, n2 = len(self.ax1), len(self.ax2)
        batch = field.shape[:-3]
        ae = self.edge_means(field).reshape(-1, D.shape[0])  # (B, m)
        rhs = (D.T @ (wt[:, None] * ae.T))[keep]  # (n-1, B)
        sol = np.zeros((n1 * n2, ae.shape[0]))
        sol[keep] = _solve_many(solve, rhs)
        resid = D @ sol - ae.T
        rel = np.sqrt((wt[:, None] * resid**2).sum(0) / np.maximum((wt[:, None] * ae.T**2).sum(0), 1e-300))
        P = sol.T.reshape(batch + (n1, n2))
        P = P - self.interpolate(P, np.zeros(2))[..., None, None]
        return P, rel.reshape(batch)

    def interpolate(self, values: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of grid values (..., n1, n2) at shapes r (M..., 2) -> (..., M...)."""
        r = np.asarray(r, float)
        i, ti = _locate(self.ax1, r[..., 0])
        j, tj = _locate(self.ax2, r[..., 1])
        v00 = values[..., i, j]
        v10 = values[..., i + 1, j]
        v01 = values[..., i, j + 1]
        v11 = values[..., i + 1, j + 1]
        return (1 - ti) * (1 - tj) * v00 + ti * (1 - tj) * v10 + (1 - ti) * tj * v01 + ti * tj * v11


def _solve_many(solve, rhs: np.ndarray) -> np.ndarray:
    """Apply a factorised solve to every column (SuperLU solves blocks natively)."""
    out = solve(np.asfortranarray(rhs))
    if out.shape != rhs.shape:  # older scipy: column by column
        out = np.column_stack([solve(c) for c in rhs.T])
    return out


def _locate(ax: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cell index and local coordinate of x on an increasing axis (clamped to the grid)."""
    i = np.clip(np.searchsorted(ax, x, side="right") - 1, 0, len(ax) - 2)
    t = (x - ax[i]) / (ax[i + 1] - ax[i])
    return i, t

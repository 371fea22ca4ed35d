"""Exact K-arc ground states by dynamic programming around the ring.

Domain-wall (Ising) dual: K walls w_0 < ... < w_{K-1} on the ring, each arc
takes its best pattern, J(a, b) = max_I [S_I(b) - S_I(a)] with S_I the prefix
sums of the gains. Fixing the first wall w_0 (all M choices at once), the
layer recursion
    F_k(t) = max_{t' <= t - L} F_{k-1}(t') + J(w_0 + t', w_0 + t)
           = max_I [ S_I(w_0 + t) + max_{t' <= t - L} (F_{k-1}(t') - S_I(w_0 + t')) ]
folds the max over patterns into running maxima (a cumulative max), so one
layer costs O(N M^2) and the whole front K = 1..Kmax costs O(Kmax N M^2).
Patterns that are the best on no arc cannot enter J and are pruned first.
F_K(M) maximised over w_0 is the best value with K arcs: exactly the
domain-wall search over all C(M, K) placements (adjacent arcs may pick the
same pattern, so the optimum has at most K switches).
"""

from __future__ import annotations

import time

import numpy as np

from contact_planner.solvers import chain_dp
from contact_planner.solvers.base import Constraints, Solution, check_gains, labels_from_arcs

NEG = -np.inf


def _allowed(gains: np.ndarray, constraints: Constraints | None) -> tuple[np.ndarray, np.ndarray, int]:
    g = check_gains(gains)
    c = constraints or Constraints()
    keep = np.ones(len(g), bool) if c.forbidden_patterns is None else ~np.asarray(c.forbidden_patterns, bool)
    if not keep.any():
        raise ValueError("every pattern is forbidden")
    if c.forbidden_transitions is not None:
        raise ValueError("forbidden transitions need the pattern in the state (solve_k uses chain_dp)")
    if c.min_arc < 1:
        raise ValueError(f"min_arc must be at least 1, got {c.min_arc}")
    return g[keep], np.flatnonzero(keep), int(c.min_arc)


def _prefix_windows(g: np.ndarray) -> np.ndarray:
    """S_w (N, M, M+1): S_w[I, w0, t] = sum of gains of segments w0 .. w0+t-1 (ring)."""
    n, m = g.shape
    s = np.concatenate([np.zeros((n, 1)), np.cumsum(np.concatenate([g, g], 1), 1)], 1)  # (N, 2M+1)
    idx = np.arange(m)[:, None] + np.arange(m + 1)[None, :]
    return s[:, idx] - s[:, np.arange(m)][:, :, None]


def front(gains: np.ndarray, kmax: int, constraints: Constraints | None = None) -> tuple[np.ndarray, list]:
    """Best value with exactly K arcs for K = 1..kmax, and the layers for backtracking.

    Returns values (kmax,) (-inf where K arcs do not fit) and the state used by
    `solve_k` to recover labellings.
    """
    g, rows, L = _allowed(gains, constraints)
    n, m = g.shape
    kmax = int(kmax)
    if not 1 <= kmax <= m:
        raise ValueError(f"the number of arcs must be within 1..{m} (samples), got {kmax}")
    sw = _prefix_windows(g)
    # only patterns that are the best on some arc can enter J = max_I: prune the rest (exact)
    winners = np.unique(sw[:, :, 1:].argmax(0))
    if len(winners) < n:
        g, rows, sw = g[winners], rows[winners], sw[winners]
        n = len(winners)
    t = np.arange(m + 1)
    layers = []
    f = sw.max(0)  # one arc: F_1(w0, t) = max_I S_w[I, w0, t]
    f = np.where(t[None, :] >= L, f, NEG)
    layers.append(f)
    values = [f[:, m].max()]
    buf = np.empty_like(sw)
    for _k in range(2, kmax + 1):
        np.subtract(layers[-1][None, :, :], sw, out=buf)  # F_{k-1}(t') - S_I(w0 + t')
        np.maximum.accumulate(buf, axis=2, out=buf)
        f = np.full((m, m + 1), NEG)
        np.add(sw[:, :, L:], buf[:, :, : m + 1 - L], out=buf[:, :, : m + 1 - L])  # max over t' <= t - L
        f[:, L:] = buf[:, :, : m + 1 - L].max(0)
        layers.append(f)
        values.append(f[:, m].max())
    return np.array(values), [g, rows, L, sw, layers]


def _backtrack(state: list, k: int) -> tuple[np.ndarray, float]:
    g, rows, L, sw, layers = state
    n, m = g.shape
    f = layers[k - 1]
    w0 = int(np.argmax(f[:, m]))
    best = float(f[w0, m])
    t = m
    walls, pats = [], []
    for layer in range(k, 1, -1):
        prev = layers[layer - 2][w0, : t - L + 1]  # F_{k-1}(t') for t' <= t - L
        cand = prev[None, :] - sw[:, w0, : t - L + 1]  # (N, t')
        tp = np.argmax(cand, axis=1)
        score = sw[:, w0, t] + cand[np.arange(n), tp]
        i = int(np.argmax(score))
        walls.append(w0 + int(tp[i]))
        pats.append(int(rows[i]))
        t = int(tp[i])
    i = int(np.argmax(sw[:, w0, t]))  # the first arc, from w0 to w0 + t
    walls.append(w0)
    pats.append(int(rows[i]))
    walls, pats = walls[::-1], pats[::-1]
    order = np.argsort(np.array(walls) % m, kind="stable")
    walls = [int(walls[j] % m) for j in order]
    pats = [pats[j] for j in order]
    return labels_from_arcs(m, walls, pats), best


def solve_k(gains: np.ndarray, k: int, constraints: Constraints | None = None) -> Solution:
    """Exact best labelling with K arcs (the domain-wall ground state), O(K N M^2)."""
    if constraints is not None and constraints.forbidden_transitions is not None:
        return chain_dp.solve_k(gains, k, constraints)
    t0 = time.perf_counter()
    values, state = front(gains, k, constraints)
    if not np.isfinite(values[-1]):
        raise ValueError(f"{k} arcs do not fit in {np.shape(gains)[1]} samples with the constraints")
    labels, best = _backtrack(state, k)
    return Solution(labels, best, "ring_dp", time.perf_counter() - t0, {"arcs": k})


def solve_front(gains: np.ndarray, kmax: int, constraints: Constraints | None = None) -> list[Solution]:
    """Best labelling for every K = 1..kmax from one pass of the recursion."""
    t0 = time.perf_counter()
    values, state = front(gains, kmax, constraints)
    out = []
    for k in range(1, kmax + 1):
        if np.isfinite(values[k - 1]):
            labels, best = _backtrack(state, k)
            out.append(Solution(labels, best, "ring_dp_front", 0.0, {"arcs": k}))
        else:
            out.append(Solution(np.zeros(np.shape(gains)[1], int), float("-inf"), "ring_dp_front", 0.0,
                                {"arcs": k, "infeasible": True}))
    dt = time.perf_counter() - t0
    for s in out:
        s.solve_time_s = dt
    return out

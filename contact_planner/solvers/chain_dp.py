"""Exact K-switch ground state with forbidden transitions: the pattern in the state.

When some switches a -> b are not allowed the max over patterns no longer
folds into running maxima. This DP walks the segments with state (first
segment's pattern s, current pattern I, switches used k):
    V_j[s, I, k] = g[I, j] + max(V_{j-1}[s, I, k], max_{I' -> I allowed} V_{j-1}[s, I', k-1]),
closing the ring with the switch from the last segment back to s. Cost
O(N^3 K M); meant for robots with up to a few hundred patterns.
"""

from __future__ import annotations

import time

import numpy as np

from contact_planner.solvers.base import Constraints, Solution, check_gains, labelling_value

NEG = -np.inf


def solve_k(gains: np.ndarray, arcs: int, constraints: Constraints, max_patterns: int = 128) -> Solution:
    t0 = time.perf_counter()
    g = constraints.masked(check_gains(gains))
    n, m = g.shape
    if n > max_patterns:
        raise ValueError(f"forbidden transitions are supported for at most {max_patterns} patterns (have {n})")
    if constraints.min_arc > 1:
        raise ValueError("forbidden transitions and a minimum arc length cannot be combined yet")
    cap = 0 if arcs == 1 else int(arcs)
    allowed = np.ones((n, n), bool) if constraints.forbidden_transitions is None else \
        ~np.asarray(constraints.forbidden_transitions, bool)
    np.fill_diagonal(allowed, False)  # a switch changes the pattern
    v = np.full((n, n, cap + 1), NEG)
    v[np.arange(n), np.arange(n), 0] = g[:, 0]
    stay = np.zeros((m, n, n, cap + 1), bool)
    came = np.zeros((m, n, n, cap + 1), np.int32)
    for j in range(1, m):
        sw = np.full_like(v, NEG)
        if cap:
            cand = np.where(allowed[None, :, :, None], v[:, :, None, :-1], NEG)  # (s, I', I, k-1)
            came[j, :, :, 1:] = cand.argmax(1)
            sw[:, :, 1:] = cand.max(1)
        stay[j] = v >= sw
        v = np.where(stay[j], v, sw) + g[:, j][None, :, None]
    closing = (np.arange(n)[None, :] != np.arange(n)[:, None]).astype(int)  # (s, I): switch at sample 0
    ok_close = allowed | np.eye(n, dtype=bool)  # last I -> first s must be allowed
    total = np.where((np.arange(cap + 1)[None, None, :] + closing[:, :, None] <= cap) & ok_close.T[:, :, None],
                     v, NEG)
    if not np.isfinite(total.max()):
        raise ValueError("no labelling satisfies the transition constraints with these switches")
    s, i, k = np.unravel_index(int(np.argmax(total)), total.shape)
    labels = np.empty(m, int)
    for j in range(m - 1, -1, -1):
        labels[j] = i
        if j > 0 and not stay[j, s, i, k]:
            i, k = came[j, s, i, k], k - 1
    value = labelling_value(g, labels)
    return Solution(labels, value, "chain_dp", time.perf_counter() - t0, {"arcs": arcs})


def lift_first_unsafe(patterns: np.ndarray, min_stance: int) -> np.ndarray:
    """Transitions (N, N) that would leave fewer than min_stance legs down if legs lifted before landing."""
    p = np.asarray(patterns, bool).astype(int)
    common = p @ p.T
    out = common < min_stance
    np.fill_diagonal(out, False)
    return out

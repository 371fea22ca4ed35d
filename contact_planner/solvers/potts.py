"""Potts chain on the ring: max sum of gains - lambda * switches, exact, O(N^2 M).

Viterbi around the ring for every choice of the first segment's pattern at
once: V_j[s, I] = g[I, j] + max(V_{j-1}[s, I], max_I' allowed V_{j-1}[s, I'] - lambda),
closed with the penalty between the last and the first segment.
"""

from __future__ import annotations

import math
import time

import numpy as np

from contact_planner.solvers.base import Constraints, Solution, check_gains, labelling_value


def solve(gains: np.ndarray, penalty: float, constraints: Constraints | None = None) -> Solution:
    if not math.isfinite(penalty) or penalty < 0:
        raise ValueError(f"the switch penalty lambda must be finite and >= 0, got {penalty}")
    t0 = time.perf_counter()
    c = constraints or Constraints()
    g = c.masked(check_gains(gains))
    n, m = g.shape
    if c.min_arc > 1:
        raise ValueError("a minimum arc length needs the exact-K solver (ring_dp)")
    allowed = None if c.forbidden_transitions is None else ~np.asarray(c.forbidden_transitions, bool)
    v = np.full((n, n), -np.inf)
    v[np.arange(n), np.arange(n)] = g[:, 0]  # first segment's pattern s = I
    stay = np.zeros((m, n, n), bool)
    came = np.zeros((m, n, n), np.int32)
    for j in range(1, m):
        if allowed is None:
            best_prev = np.argmax(v, axis=1)  # (s,)
            switch_val = v[np.arange(n), best_prev][:, None] - penalty  # (s, 1)
            came[j] = best_prev[:, None]
        else:
            cand = np.where(allowed[None, :, :], v[:, :, None], -np.inf)  # (s, I', I)
            np.einsum("sii->si", cand)[...] = -np.inf  # a switch must change pattern
            came[j] = np.argmax(cand, axis=1)
            switch_val = np.take_along_axis(cand, came[j][:, None, :], 1)[:, 0, :] - penalty
        stay[j] = v >= switch_val
        v = np.where(stay[j], v, switch_val) + g[:, j][None, :]
    closing = np.full((n, n), -penalty)
    closing[np.arange(n), np.arange(n)] = 0.0
    if allowed is not None:
        closing = np.where(allowed | np.eye(n, dtype=bool), closing, -np.inf)
    total = v + closing
    s, cur = np.unravel_index(int(np.argmax(total)), total.shape)
    labels = np.empty(m, int)
    for j in range(m - 1, -1, -1):
        labels[j] = cur
        if j > 0 and not stay[j, s, cur]:
            cur = came[j, s, cur]
    value = float(total[s, labels[-1]])
    assert abs(value - labelling_value(g, labels, penalty)) <= 1e-9 * (1 + abs(value))
    return Solution(labels, value, "potts", time.perf_counter() - t0, {"lambda": penalty})

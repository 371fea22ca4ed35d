"""The paper's domain-wall search: all C(M, K) wall placements (reference; exponential in K).

J(a, b) = max_I [S_I(b) - S_I(a)] around the ring; the energy of K walls is
the sum of J over consecutive walls. Stops at a time cap and reports how far
it got.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from contact_planner.solvers.base import Solution, check_gains, labels_from_arcs


def couplings(gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J (M, M) and its arg-max pattern: arc from sample a to sample b (b <= a wraps round)."""
    g = check_gains(gains)
    n, m = g.shape
    s = np.concatenate([np.zeros((n, 1)), np.cumsum(np.concatenate([g, g], 1), 1)], 1)
    a = np.arange(m)[:, None]
    b = np.arange(m)[None, :]
    end = np.where(b > a, b, b + m)
    arc = s[:, end] - s[:, np.broadcast_to(a, end.shape)]  # (N, M, M)
    return arc.max(0), arc.argmax(0)


def solve(gains: np.ndarray, k: int, time_cap_s: float = float("inf"), chunk: int = 200_000) -> Solution:
    t0 = time.perf_counter()
    g = check_gains(gains)
    m = g.shape[1]
    if not 1 <= k <= m:
        raise ValueError(f"the number of walls must be within 1..{m}, got {k}")
    J, arg = couplings(g)
    total = math.comb(m, k)
    best, best_walls, seen = -np.inf, None, 0
    combos = itertools.combinations(range(m), k)
    while True:
        block = np.array(list(itertools.islice(combos, chunk)), dtype=np.int64).reshape(-1, k)
        if len(block) == 0:
            break
        nxt = np.roll(block, -1, axis=1)
        e = J[block, nxt].sum(1)
        i = int(np.argmax(e))
        if e[i] > best:
            best, best_walls = float(e[i]), block[i]
        seen += len(block)
        if time.perf_counter() - t0 > time_cap_s:
            break
    assert best_walls is not None  # the first block always sets it (k <= m)
    walls = [int(w) for w in best_walls]
    pats = [int(arg[walls[i], walls[(i + 1) % k]]) for i in range(k)]
    sol = Solution(labels_from_arcs(m, walls, pats), best, "enumerate", time.perf_counter() - t0,
                   {"placements": total, "visited": seen, "complete": seen == total})
    return sol

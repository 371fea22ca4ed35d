"""All N^M labellings (tests only: tiny instances)."""

from __future__ import annotations

import itertools

import numpy as np

from contact_planner.core.ring import switches_of
from contact_planner.solvers.base import Solution, check_gains, labelling_value


def solve(gains: np.ndarray, penalty: float = 0.0, arcs: int | None = None) -> Solution:
    """Best labelling by exhaustion; with `arcs`, only labellings with at most that many arcs."""
    g = check_gains(gains)
    n, m = g.shape
    if n**m > 2_000_000:
        raise ValueError(f"brute force over {n}^{m} labellings is too large")
    best, best_lab = -np.inf, np.zeros(m, int)
    for combo in itertools.product(range(n), repeat=m):
        lab = np.array(combo)
        if arcs is not None:
            s = len(switches_of(lab))
            if max(s, 1) > arcs:
                continue
        v = labelling_value(g, lab, penalty)
        if v > best:
            best, best_lab = v, lab
    return Solution(best_lab, float(best), "brute")

"""Greedy: every segment takes its best pattern (lambda = 0, the Z_N field model)."""

from __future__ import annotations

import time

import numpy as np

from contact_planner.solvers.base import Constraints, Solution, check_gains


def solve(gains: np.ndarray, constraints: Constraints | None = None) -> Solution:
    t0 = time.perf_counter()
    g = (constraints or Constraints()).masked(check_gains(gains))
    labels = np.argmax(g, axis=0)
    value = float(g[labels, np.arange(g.shape[1])].sum())
    return Solution(labels, value, "greedy", time.perf_counter() - t0)

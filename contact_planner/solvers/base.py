"""What every solver shares: the solution value, constraints, the value of a labelling (switches and
arcs of a ring labelling: core.ring)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from contact_planner.core.ring import switches_of


@dataclass(frozen=True)
class Constraints:
    """Restrictions honoured inside the recursions.

    forbidden_patterns: (N,) bool, patterns never used.
    forbidden_transitions: (N, N) bool, [a, b] True forbids switching a -> b.
    min_arc: minimum number of segments between two switches (>= 1).
    """

    forbidden_patterns: np.ndarray | None = None
    forbidden_transitions: np.ndarray | None = None
    min_arc: int = 1

    def masked(self, gains: np.ndarray) -> np.ndarray:
        """Gains with forbidden patterns set to -inf."""
        if self.forbidden_patterns is None:
            return gains
        out = np.array(gains, float)
        out[np.asarray(self.forbidden_patterns, bool)] = -np.inf
        return out


@dataclass
class Solution:
    """A labelling and its value; objective in the gains' units (m, or rad)."""

    labels: np.ndarray
    objective: float
    solver: str
    solve_time_s: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def switch_indices(self) -> list[int]:
        return switches_of(self.labels)

    @property
    def n_switches(self) -> int:
        return len(self.switch_indices)


def labelling_value(gains: np.ndarray, labels: np.ndarray, penalty: float = 0.0) -> float:
    """Sum of gains along the labelling minus penalty per switch."""
    lab = np.asarray(labels)
    return float(gains[lab, np.arange(len(lab))].sum() - penalty * len(switches_of(lab)))


def labels_from_arcs(m: int, walls: list[int], patterns: list[int]) -> np.ndarray:
    """Labelling (M,) from sorted wall samples and the pattern of the arc after each wall."""
    lab = np.empty(m, int)
    k = len(walls)
    for i in range(k):
        start, end = walls[i], walls[(i + 1) % k] + (m if i == k - 1 else 0)
        idx = np.arange(start, end) % m
        lab[idx] = patterns[i]
    return lab


def check_gains(gains: np.ndarray) -> np.ndarray:
    g = np.asarray(gains, float)
    if g.ndim != 2 or g.shape[0] < 1 or g.shape[1] < 1:
        raise ValueError(f"gains must be a (patterns x segments) table, got shape {g.shape}")
    if np.isnan(g).any():
        raise ValueError("gains contain NaN")
    return g

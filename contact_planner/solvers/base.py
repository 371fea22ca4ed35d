"""What every solver shares: the solution value, constraints, and ring bookkeeping.

A labelling assigns a pattern index to each of the M path segments (a ring).
A switch happens at sample j when segment j - 1 and segment j differ; an arc
is a maximal run of one pattern. K >= 2 arcs make K switches; one arc none.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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


def switches_of(labels: np.ndarray) -> list[int]:
    """Samples j (0..M-1) where the pattern changes from segment j-1 to segment j."""
    lab = np.asarray(labels)
    return [int(j) for j in np.flatnonzero(lab != np.roll(lab, 1))]


def arcs_of(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """Arcs (start sample, segment count, pattern) in ring order from the first switch."""
    lab = np.asarray(labels)
    m = len(lab)
    sw = switches_of(lab)
    if not sw:
        return [(0, m, int(lab[0]))]
    ends = sw[1:] + [sw[0] + m]
    return [(s, e - s, int(lab[s])) for s, e in zip(sw, ends, strict=True)]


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

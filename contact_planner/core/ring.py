"""Ring bookkeeping of a labelling: its switches and arcs.

A labelling assigns a pattern index to each of the M path segments (a ring).
A switch happens at sample j when segment j - 1 and segment j differ; an arc
is a maximal run of one pattern. K >= 2 arcs make K switches; one arc none.
"""

from __future__ import annotations

import numpy as np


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

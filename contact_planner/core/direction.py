"""Directions of travel: a weight vector c over the cycle's (dx, dy, dtheta).

`direction` is forward, lateral, turn or a heading in degrees (`30`, `heading:30`; a plain ASCII
decimal, core.path.plain_decimal); the gain along it is c . (dx BL, dy BL, dtheta rad).
"""

from __future__ import annotations

import math

import numpy as np

from contact_planner.core.path import plain_decimal

NAMED_DIRECTIONS = {"forward": (1.0, 0.0, 0.0), "lateral": (0.0, 1.0, 0.0), "turn": (0.0, 0.0, 1.0)}


def direction_weights(direction: str) -> np.ndarray:
    """Weights (3,) over (x, y, theta): forward, lateral, turn, or a heading in degrees."""
    text = str(direction).strip().lower()
    if text in NAMED_DIRECTIONS:
        return np.array(NAMED_DIRECTIONS[text])
    if text.startswith("heading:"):
        text = text.split(":", 1)[1]
    try:
        phi = math.radians(plain_decimal(text, what="heading (degrees)"))
    except ValueError as exc:
        raise ValueError(
            f"unknown direction {text[:40]!r}: expected forward, lateral, turn or a heading angle in degrees "
            f"({exc})") from None
    return np.array([math.cos(phi), math.sin(phi), 0.0])


def requested_heading(direction: str) -> float | None:
    """The heading (rad, body frame) a translation direction asks for; None for a turn."""
    c = direction_weights(direction)
    if abs(c[2]) > 0:
        return None
    return math.atan2(c[1], c[0])

"""Planar body displacement per cycle: dx, dy in body lengths (BL), dtheta in rad.

Frame: the body frame at the start of the motion (x forward, y left, theta
counter-clockwise). `a.compose(b)` is b executed after a, with b given in the
frame a ends in (SE(2) product).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from contact_planner.core import se2

KEYS = ("dx_bl", "dy_bl", "dtheta_rad")


@dataclass(frozen=True)
class Displacement:
    dx_bl: float = 0.0
    dy_bl: float = 0.0
    dtheta_rad: float = 0.0

    def compose(self, other: Displacement) -> Displacement:
        """self then other (other in the frame self ends in)."""
        return Displacement(*(float(v) for v in se2.compose(self.as_array(), other.as_array())))

    def inverse(self) -> Displacement:
        return Displacement(*(float(v) for v in se2.inverse(self.as_array())))

    def scaled(self, f: float) -> Displacement:
        """Each component times f (a mean per cycle: total.scaled(1 / cycles))."""
        return Displacement(self.dx_bl * f, self.dy_bl * f, self.dtheta_rad * f)

    def along(self, weights: np.ndarray) -> float:
        """weights (3,) . (dx, dy, dtheta): the gain along a direction, BL (rad for turn)."""
        w = np.asarray(weights, float)
        return float(w[0] * self.dx_bl + w[1] * self.dy_bl + w[2] * self.dtheta_rad)

    def as_array(self) -> np.ndarray:
        return np.array([self.dx_bl, self.dy_bl, self.dtheta_rad])

    def to_dict(self) -> dict[str, float]:
        return {"dx_bl": float(self.dx_bl), "dy_bl": float(self.dy_bl), "dtheta_rad": float(self.dtheta_rad)}

    @classmethod
    def from_dict(cls, d: Mapping[str, float]) -> Displacement:
        return cls(float(d["dx_bl"]), float(d["dy_bl"]), float(d["dtheta_rad"]))

    @classmethod
    def from_pose(cls, x_m: float, y_m: float, theta_rad: float, body_length_m: float) -> Displacement:
        """From a pose (m, m, rad) in the start frame."""
        return cls(float(x_m) / body_length_m, float(y_m) / body_length_m, float(theta_rad))

    @classmethod
    def chain(cls, parts: Iterable[Displacement]) -> Displacement:
        """Composition of displacements executed in turn."""
        out = cls()
        for p in parts:
            out = out.compose(p)
        return out

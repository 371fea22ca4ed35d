"""Free shape paths: closed Fourier curves in shape space, and a CMA-ES search over them with the true DP inside.

A `FourierPath` is r(tau) = c + sum_{h=1..H} a_h cos(h tau) + b_h sin(h tau)
(rad, per shape coordinate), tau_j = 2 pi j / M; the circle of gains.ShapePath,
R (sin tau, cos tau), is c = 0, b_1 = (R, 0), a_1 = (0, R). A path is
admissible when every body joint (robot.basis @ r) stays within the joint
limit less `limit_margin_deg`, and its fastest joint, at the cycle period
(the path is traversed at constant phase rate), stays below the AX-12A's
no-load speed (59 rpm at 12 V, ROBOTIS e-manual) times `speed_margin`
(default 0.5: the speed under load is well below the no-load figure).

`search` runs CMA-ES (the `cma` package) over (c, a_h, b_h) from the circle,
scoring each candidate by the true-model DP (solvers.se2_dp, label closure)
on a coarse segment table (fewer samples and steps), inadmissible paths by a
penalty growing with the violation; it stops at the time budget and prints
progress; the best path is then planned at full resolution with every check
(true_model.TrueModelPlanner.plan).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from . import loads as loadmod
from . import segments
from .gains import direction_weights
from .robot import RobotModel
from .solvers import se2_dp

AX12A_NO_LOAD_RPM = 59.0  # at 12 V


@dataclass(frozen=True)
class FourierPath:
    """Closed shape path (see module doc): centre (2,), cos and sin coefficients (H, 2), rad; M samples."""

    centre: tuple[float, float]
    cos: tuple[tuple[float, float], ...]
    sin: tuple[tuple[float, float], ...]
    samples: int

    @classmethod
    def circle(cls, radius: float, samples: int, harmonics: int = 1,
               centre: tuple[float, float] = (0.0, 0.0)) -> FourierPath:
        cos = [[0.0, radius]] + [[0.0, 0.0]] * (harmonics - 1)
        sin = [[radius, 0.0]] + [[0.0, 0.0]] * (harmonics - 1)
        return cls(tuple(map(float, centre)), tuple(map(tuple, cos)), tuple(map(tuple, sin)), int(samples))

    @classmethod
    def from_vector(cls, x: np.ndarray, samples: int) -> FourierPath:
        x = np.asarray(x, float)
        h = (len(x) - 2) // 4
        ab = x[2:].reshape(2, h, 2)
        return cls(tuple(x[:2]), tuple(map(tuple, ab[0])), tuple(map(tuple, ab[1])), int(samples))

    def vector(self) -> np.ndarray:
        return np.concatenate([self.centre, np.ravel(self.cos), np.ravel(self.sin)])

    def with_samples(self, samples: int) -> FourierPath:
        return FourierPath(self.centre, self.cos, self.sin, int(samples))

    @property
    def tau(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.samples) / self.samples

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray:
        t = self.tau if tau is None else np.asarray(tau, float)
        h = np.arange(1, len(self.cos) + 1)
        ht = np.multiply.outer(t, h)
        return np.asarray(self.centre) + np.cos(ht) @ np.asarray(self.cos) + np.sin(ht) @ np.asarray(self.sin)

    def velocity(self, tau: np.ndarray) -> np.ndarray:
        """dr/dtau (..., 2) rad per rad of phase."""
        t = np.asarray(tau, float)
        h = np.arange(1, len(self.cos) + 1)
        ht = np.multiply.outer(t, h)
        return (-np.sin(ht) * h) @ np.asarray(self.cos) + (np.cos(ht) * h) @ np.asarray(self.sin)

    def to_dict(self) -> dict:
        return {"kind": "fourier", "centre": list(self.centre), "cos": [list(c) for c in self.cos],
                "sin": [list(s) for s in self.sin], "samples": self.samples}

    @classmethod
    def from_dict(cls, d: dict) -> FourierPath:
        try:
            return cls(tuple(map(float, d["centre"])), tuple(tuple(map(float, c)) for c in d["cos"]),
                       tuple(tuple(map(float, s)) for s in d["sin"]), int(d["samples"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"bad fourier path {d!r}: {exc}") from None


def admissibility(robot: RobotModel, path, period_s: float = 4.0, limit_margin_deg: float = 2.0,
                  speed_margin: float = 0.5, dense: int = 720) -> dict:
    """Joint-limit and servo-speed check of a path at a cycle period: values and the violation (>= 0)."""
    tau = np.linspace(0, 2 * np.pi, dense, endpoint=False)
    joints = path.shapes(tau) @ robot.basis.T  # (dense, n_joints) rad
    rates = path.velocity(tau) @ robot.basis.T * (2 * np.pi / period_s)  # rad/s at constant phase rate
    limit = float(robot.joint_limit) - math.radians(limit_margin_deg)
    speed = AX12A_NO_LOAD_RPM * 2 * math.pi / 60 * speed_margin
    max_joint = float(np.abs(joints).max())
    max_rate = float(np.abs(rates).max())
    return {"max_joint_rad": max_joint, "joint_limit_rad": limit, "max_rate_rad_s": max_rate,
            "speed_limit_rad_s": speed, "violation": max(0.0, max_joint - limit) + max(0.0, max_rate - speed) / 4,
            "ok": max_joint <= limit and max_rate <= speed}


def widest_circle(robot: RobotModel, samples: int, harmonics: int = 1, period_s: float = 4.0,
                  fraction: float = 0.97) -> FourierPath:
    """The centred circle at `fraction` of the largest admissible radius (joint limit and servo speed)."""
    unit = FourierPath.circle(1.0, samples, harmonics)
    a = admissibility(robot, unit, period_s)
    radius = fraction * min(a["joint_limit_rad"] / a["max_joint_rad"], a["speed_limit_rad_s"] / a["max_rate_rad_s"])
    return FourierPath.circle(radius, samples, harmonics)


def search(robot: RobotModel, direction: str = "lateral", switches: int = 6, max_rotation: float = 0.05,
           stable: float | None = None, budget_s: float = 120.0, harmonics: int = 2, samples: int = 48,
           search_samples: int = 24, search_steps: int = 4, period_s: float = 4.0, sigma0: float = 0.15,
           seed: int = 0, progress: bool = True, loads: str = "equal", start=None) -> dict:
    """CMA-ES over Fourier paths (see module doc); returns the best path, its score and the search log."""
    import cma

    c = direction_weights(direction)
    if abs(c[2]) > 0:
        raise ValueError("the path search is for travel directions (forward, lateral, a heading)")
    if not budget_s > 0:
        raise ValueError(f"the time budget must be positive, got {budget_s}")
    bl = robot.body_length
    t_start = time.perf_counter()
    seed_path = start or widest_circle(robot, search_samples, harmonics, period_s)
    evals = []

    def score(x) -> float:
        p = FourierPath.from_vector(x, search_samples)
        adm = admissibility(robot, p, period_s)
        if not adm["ok"]:
            return 10.0 * adm["violation"] + 1.0  # worse than any admissible path's score (<= 0 or so)
        table = segments.segment_table(robot, p, steps=search_steps, loads=loads)
        allowed = None
        if stable is not None:
            allowed = loadmod.stable_mask(robot, p, stable, steps=4)
            if not allowed.any(0).all():
                return 1.0
        front = se2_dp.solve_front(table, c, switches, bound=max_rotation, allowed=allowed, closure="label")
        v = front[switches].value
        return -v / bl if np.isfinite(v) else 1.0

    x0 = seed_path.vector()
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"seed": seed + 1, "verbose": -9, "maxfevals": 10**6})
    best_x, best_f = x0, score(x0)
    evals.append(best_f)
    gen = 0
    while time.perf_counter() - t_start < budget_s and not es.stop():
        xs = es.ask()
        fs = []
        for x in xs:
            if time.perf_counter() - t_start > budget_s:
                fs.append(1e3)
                continue
            fs.append(score(x))
        es.tell(xs, fs)
        gen += 1
        i = int(np.argmin(fs))
        if fs[i] < best_f:
            best_f, best_x = fs[i], np.asarray(xs[i])
        evals.extend(fs)
        if progress:
            print(f"[path search {direction}] generation {gen}: {len(evals)} paths, best {-best_f:.3f} BL/cycle "
                  f"(coarse), {time.perf_counter() - t_start:.0f}/{budget_s:.0f} s", file=sys.stderr, flush=True)
    best = FourierPath.from_vector(best_x, samples)
    return {"path": best, "coarse_bl": -best_f, "seed_coarse_bl": -evals[0], "evaluations": len(evals),
            "generations": gen, "search_s": time.perf_counter() - t_start,
            "admissibility": admissibility(robot, best, period_s)}

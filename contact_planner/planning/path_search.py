"""Free shape paths: a CMA-ES search over closed Fourier paths (path.ShapePath) with the true DP inside.

Search coordinates: the centre c and, per harmonic h = 1..H, (C1, S1, C2, S2)
of r_q(tau) = c_q + sum_h C_q cos(h tau) + S_q sin(h tau) (rad); the circle
R (sin tau, cos tau) is C = (0, R), S = (R, 0) at h = 1. A path is
admissible when every body joint (robot.basis @ r) stays within the joint
limit less `limit_margin_deg`, and its fastest joint, at the cycle period
(the path is traversed at constant phase rate), stays below the AX-12A's
no-load speed times the margin, both from the robot YAML (`servo:`;
hexapod: 59 rpm at 12 V, margin 0.5, see config/hexapod.yaml).

`search` runs CMA-ES (the `cma` package) over (c, a_h, b_h) from the circle
(every candidate scaled onto the admissible boundary, see `search`),
scoring each candidate by the true-model DP (solvers.se2_dp, label closure)
on a coarse segment table (fewer samples and steps): the travel along the
request less the off-axis travel beyond 2 deg; inadmissible paths by a
penalty growing with the violation; it stops at the time budget and prints
progress; the best path is then planned at full resolution with every check
(true_model.TrueModelPlanner.plan).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np

from contact_planner.core.direction import direction_weights
from contact_planner.core.limits import admissibility, boundary_scale
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel
from contact_planner.model import loads as loadmod
from contact_planner.model import path_elements
from contact_planner.planning.request import check_cancel
from contact_planner.solvers import se2_dp

DIRECTION_SLACK = math.tan(math.radians(2.0))  # off-axis travel the search score tolerates, per unit along


def path_vector(path: ShapePath, harmonics: int) -> np.ndarray:
    """Search coordinates of a path: centre (2) and (C1, S1, C2, S2) per harmonic, zero-padded (rad)."""
    cs, sn = path.coefficients()
    h = np.zeros((harmonics, 4))
    n = min(harmonics, len(cs))
    h[:n] = np.stack([cs[:n, 0], sn[:n, 0], cs[:n, 1], sn[:n, 1]], -1)
    return np.concatenate([np.asarray(path.centre, float), h.ravel()])


def vector_path(x: np.ndarray, samples: int) -> ShapePath:
    x = np.asarray(x, float)
    return ShapePath.fourier(x[2:].reshape(-1, 4), samples, (float(x[0]), float(x[1])))


def scaled(x: np.ndarray, s: float) -> np.ndarray:
    """Search vector with its harmonics scaled by s about the centre."""
    y = np.array(x, float)
    y[2:] *= s
    return y


def widest_circle(robot: RobotModel, samples: int, harmonics: int = 1, period_s: float = 4.0,
                  fraction: float = 0.97, turns: int = 1) -> ShapePath:
    """The centred circle traversed `turns` times per cycle, r = R (sin(turns tau), cos(turns tau)), at
    `fraction` of the largest admissible radius (joint limit and servo speed), as a Fourier path."""
    if not 1 <= turns <= harmonics:
        raise ValueError(f"a circle traversed {turns} times needs at least {turns} harmonics")
    h = np.zeros((harmonics, 4))
    h[turns - 1] = (0.0, 1.0, 1.0, 0.0)  # (C1, S1, C2, S2): r1 = sin(turns tau), r2 = cos(turns tau)
    unit = ShapePath.fourier(h, samples)
    a = admissibility(robot, unit, period_s)
    radius = fraction * min(a["joint_limit_rad"] / a["max_joint_rad"], a["speed_limit_rad_s"] / a["max_rate_rad_s"])
    return ShapePath.fourier(h * radius, samples)


SEED_TURNS = (1, 2)  # seeds: the widest circle traversed once or twice per cycle, the better by the search score
# (measured, forward, 120 s: from the double circle 0.771 BL/cycle against 0.533 from the single one;
# three times: 0.463)


PROJECTIONS = ("shrink", "boundary", "penalty")


def say(progress, text: str) -> None:
    """A progress line: to `progress(text)` when it is callable (a node's log), to stderr when it is True."""
    if callable(progress):
        progress(text)
    elif progress:
        print(text, file=sys.stderr, flush=True)


def search(robot: RobotModel, direction: str = "lateral", switches: int = 6, max_rotation: float = 0.05,
           stable: float | None = None, budget_s: float = 120.0, harmonics: int | None = None, samples: int = 48,
           max_evaluations: int | None = None,
           search_samples: int = 24, search_steps: int = 4, period_s: float = 4.0, sigma0: float = 0.15,
           seed: int = 0, progress: bool | Callable[[str], None] = True, loads: str = "equal", start=None,
           projection: str = "boundary", popsize: int | None = None, cancel=None) -> dict:
    """CMA-ES over Fourier paths (see module doc); returns the best path, its score and the search log.

    harmonics: of the Fourier path; default 3 for mostly forward requests, else 2.

    projection: how a candidate meets the limits. "boundary" (default): every
    candidate is scaled about its centre onto the admissible boundary
    (boundary_scale: the joint limit or the servo speed, whichever binds first)
    and scored there, so the size is not searched (measured: lateral 0.69
    against 0.64 for "shrink" and 0.57 for "penalty", 120 s each); "shrink":
    only inadmissible candidates are scaled onto it; "penalty": inadmissible
    candidates score a penalty. CMA-ES is told the projected score plus the
    squared distance of the projection (keeps its mean near the admissible set).
    cancel: a threading.Event checked at every candidate (request.PlanningCancelled once set).
    max_evaluations: stop after this many scored candidates (the budget that does not depend on the machine's
    load); budget_s: a wall-clock limit (with max_evaluations a safety cap: `capped` in the answer when hit).
    """
    import cma

    c = direction_weights(direction)
    harmonics = _check_search(c, budget_s, projection, harmonics)
    t_start = time.perf_counter()
    score = _Score(robot, c, switches, max_rotation, stable, projection, search_samples, search_steps, period_s,
                   loads)
    if start is not None:
        seeds = [start.with_samples(search_samples)]
    else:
        seeds = [widest_circle(robot, search_samples, harmonics, period_s, turns=t) for t in SEED_TURNS
                 if t <= harmonics]
    seed_scores = [score(path_vector(p, harmonics))[1] for p in seeds]
    seed_path = seeds[int(np.argmin(seed_scores))]
    x0 = path_vector(seed_path, harmonics)
    opts = {"seed": seed + 1, "verbose": -9, "maxfevals": 10**6}
    if popsize:
        opts["popsize"] = int(popsize)
    es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
    run = _Evolution(score, x0, t_start, budget_s, max_evaluations)
    while run.go_on(es):
        run.generation(es, cancel)
        say(progress, f"[path search {direction}] generation {run.gen}: {len(run.evals)} paths, best "
                      f"{-run.best_f:.3f} BL/cycle (coarse), {time.perf_counter() - t_start:.0f}/{budget_s:.0f} s")
    best = vector_path(run.best_x, samples)
    return {"path": best, "seed_path": seed_path.with_samples(samples), "coarse_bl": -run.best_f,
            "seed_coarse_bl": -run.evals[0], "evaluations": len(run.evals), "seed": seed_path.describe(),
            "seed_scores_bl": [-v for v in seed_scores],
            "generations": run.gen, "search_s": time.perf_counter() - t_start, "capped": run.capped,
            "admissibility": admissibility(robot, best, period_s)}


def _check_search(c: np.ndarray, budget_s: float, projection: str, harmonics: int | None) -> int:
    """Refuse a turn-in-place direction, a non-positive budget (s), an unknown projection; the harmonics
    (given, else by the direction)."""
    if abs(c[2]) > 0:
        raise ValueError("the path search is for travel directions (forward, lateral, a heading)")
    if not budget_s > 0:
        raise ValueError(f"the time budget must be positive, got {budget_s}")
    if projection not in PROJECTIONS:
        raise ValueError(f"unknown projection {projection!r} (expected {', '.join(PROJECTIONS)})")
    if harmonics is None:  # measured, 120 s each: forward 0.496 / 0.487 with 3 against 0.450 / 0.444 with 2;
        harmonics = 3 if abs(c[0]) > abs(c[1]) else 2  # lateral 0.693 / 0.689 with 2 against 0.577 with 3
    return harmonics


class _Score:
    """The search score of a vector (see `search`): projected onto the limits, then the coarse true DP's
    travel along the request (BL per cycle, negated: CMA-ES minimises)."""

    def __init__(self, robot: RobotModel, c: np.ndarray, switches: int, max_rotation: float, stable: float | None,
                 projection: str, samples: int, steps: int, period_s: float, loads: str):
        self.robot, self.c, self.switches, self.max_rotation, self.stable = robot, c, switches, max_rotation, stable
        self.projection, self.samples, self.steps, self.period_s, self.loads = (projection, samples, steps,
                                                                                period_s, loads)

    def project(self, x) -> np.ndarray | None:
        if self.projection == "penalty":
            return x
        s, _ = boundary_scale(self.robot, vector_path(x, self.samples), self.period_s)
        if not s > 0:
            return None
        return scaled(x, s * (1 - 1e-9)) if self.projection == "boundary" or s < 1 else x

    def value(self, x) -> float:
        """Score of an admissible search vector (BL per cycle, negated: CMA-ES minimises)."""
        robot, c, switches = self.robot, self.c, self.switches
        p = vector_path(x, self.samples)
        adm = admissibility(robot, p, self.period_s)
        if not adm["ok"]:
            return 10.0 * adm["violation"] + 1.0  # worse than any admissible path's score (<= 0 or so)
        table = path_elements.segment_table(robot, p, steps=self.steps, loads=self.loads)
        allowed = None
        if self.stable is not None:
            allowed = loadmod.stable_mask(robot, p, self.stable, steps=4)
            if not allowed.any(0).all():
                return 1.0
        e = se2_dp.solve_front(table, c, switches, bound=self.max_rotation, allowed=allowed,
                               closure="label")[switches]
        if e.labels is None or e.end is None:
            return 1.0
        along = float(e.end[:2] @ c[:2])
        off = abs(float(e.end[1] * c[0] - e.end[0] * c[1]))  # sideways of the request: the final plan re-aims
        return -(along - max(0.0, off - DIRECTION_SLACK * abs(along))) / robot.body_length

    def __call__(self, x) -> tuple[float, float, np.ndarray | None]:
        """(what CMA-ES is told, the projected path's own score, the projected vector)."""
        y = self.project(np.asarray(x, float))
        if y is None:
            return 2.0 + float(np.abs(np.asarray(x[:2]) @ self.robot.basis.T).max()), np.inf, None
        v = self.value(y)
        return v + float(np.sum((np.asarray(x) - y) ** 2)), v, y


class _Evolution:
    """The CMA-ES run's state: scores so far, the best projected vector, generations; the budgets."""

    def __init__(self, score: _Score, x0: np.ndarray, t_start: float, budget_s: float,
                 max_evaluations: int | None):
        self.score, self.t_start, self.budget_s = score, t_start, budget_s
        self.cap_given = max_evaluations is not None
        self.limit = math.inf if max_evaluations is None else int(max_evaluations)
        _, self.best_f, best_y = score(x0)
        self.best_x = x0 if best_y is None else best_y
        self.evals: list[float] = [self.best_f]
        self.gen = 0
        self.capped = False

    def go_on(self, es) -> bool:
        """Another generation: within the evaluations and the time budget, CMA-ES not converged."""
        if not (len(self.evals) < self.limit and not es.stop()):
            return False
        if time.perf_counter() - self.t_start >= self.budget_s:
            self.capped = self.cap_given
            return False
        return True

    def generation(self, es, cancel) -> None:
        """Ask, score (the budget spent: 1e3 for the rest), tell."""
        xs = es.ask()
        fs = []
        for x in xs:
            check_cancel(cancel)
            if time.perf_counter() - self.t_start > self.budget_s or len(self.evals) >= self.limit:
                self.capped = self.capped or (self.cap_given and len(self.evals) < self.limit)
                fs.append(1e3)
                continue
            f, v, y = self.score(x)
            fs.append(f)
            self.evals.append(v)
            if y is not None and v < self.best_f:
                self.best_f, self.best_x = v, y
        es.tell(xs, fs)
        self.gen += 1

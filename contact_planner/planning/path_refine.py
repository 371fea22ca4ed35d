"""Free paths refined with their contacts fixed: SLSQP on the Fourier coefficients, alternating with the true DP.

For a fixed labelling (a pattern per segment, TrueModelPlan.labels) one
cycle's displacement is a smooth function of the path's search vector x
(path_search.path_vector: centre and (C1, S1, C2, S2) per harmonic, rad).
`refine` maximises the travel along the request (BL per cycle; for fixed
labels the per-second objective has the same optimum: the switch count, and
so the cycle time, does not change) with scipy's SLSQP subject to

- the joint limit less `limit_margin_deg` and the servo speed at the cycle
  period (limits.admissibility's rules), both linear in x, on a dense
  phase grid;
- |rotation| <= ROTATION_SHARE of the bound, and the travel heading within
  DIRECTION_TOL_DEG of the request (start frame);
- with `stable`: every segment's stance at least `stable` m inside its
  support polygon at the points TrueModelPlanner.plan checks
  (loads.stable_mask, 8 steps per segment).

Gradients are forward differences of all coefficients, the D + 1 paths in one
batched solve (path_elements.labelled_cycles). The best feasible point SLSQP
visits is kept, so a run stopped by the budget or ending in a failed line
search still gives an admissible path. Budgets count evaluations (one: a path and its forward
differences in one batched solve), not seconds, so the same budget gives the same gait on an idle and
a loaded machine; a wall-clock cap (`budget_s`) is only a safety limit, reported (`capped`) when it
stops a run. The DP then re-labels the refined path
(TrueModelPlanner.plan, with all its checks: exact re-simulation, rotation
bound, direction); rounds go on while one gains more than `tol_bl` and the
budget lasts. `optimise` is the whole free-path pipeline, one arm per seed
circle (path_search.widest_circle traversed once and twice per cycle): the
plan on the seed (or, with search_share > 0, a CMA-ES search,
path_search.search, first), then `refine`; the best arm is refined for the
rest of the budget.
"""

from __future__ import annotations

import math
import time

import numpy as np

from contact_planner.core import limits
from contact_planner.core.direction import requested_heading
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel
from contact_planner.model import loads as loadmod
from contact_planner.model import path_elements
from contact_planner.model.kinematics import foot_kinematics
from contact_planner.planning import path_search
from contact_planner.planning.request import PlanningCancelled, check_cancel

REFINE_LIMIT_MARGIN_DEG = 0.1  # refined paths stay this far inside the joint limit (deg): room for the rise of a
# path between the 360 constraint phases (then checked on admissibility's 720; tests check 20000)
REFINE_HARMONICS = (8,)  # Fourier harmonics of refined paths (path.MAX_HARMONICS). Measured, refinement from the
# double circle, 50 s: lateral 1.063 BL/cycle at 8; forward stable 0 0.749 at 8 in 19 s, the same through 4, 6, 8 in
# 44 s; from the stored lateral path: 4 then 6 0.836, 6 alone 0.800
ROTATION_SHARE = 0.98  # SLSQP keeps |rotation| within this share of the bound (the re-simulation is finer)
DIRECTION_TOL_DEG = 1.9  # SLSQP's heading tolerance; the plan's own check is 2 deg
ARMS_SHARE = 0.5  # share of an `optimise` budget the seed arms get (equally); the best arm is refined for the rest
SEARCH_SHARE = 0.0  # share of an arm the CMA-ES search gets before the refinement (0: the arm plans its seed).
# Measured, 120 s, hexapod: with 0.5 (and refinement 4, 6, 8) lateral 0.775-0.987, forward 0.770, stable 0
# lateral 0.688-0.741, forward 0.549-0.575; the refinement does the work (from the seed circles themselves, see
# REFINE_HARMONICS), so the default gives the search's time to it
FD_STEP = 1e-5  # rad, forward-difference step on the coefficients
DENSE = 360  # phases of the linear joint and speed constraints
FEASIBLE_TOL = 1e-5  # violation of a nonlinear constraint (BL, rad, m) a kept point may have: SLSQP's iterates
# sit on their active constraints to about this; the plan's own checks have more room (2 deg, the bound, below)
STABLE_PAD = 2e-5  # m: the stability constraint asks this much more than `stable`, so kept points meet `stable`
STABLE_STEPS = 8  # points per segment of the stability constraint (as TrueModelPlanner.plan checks)
MAX_OPTIMISE_PATTERNS = 64  # `optimise` plans every arm's paths over all patterns; beyond this, refused


class _OutOfBudget(Exception):
    pass


def linear_limits(robot: RobotModel, harmonics: int, period_s: float, limit_margin_deg: float,
                  dense: int = DENSE) -> tuple[np.ndarray, np.ndarray]:
    """(A, b): A x <= b exactly when, at `dense` phases, every body joint is within the joint limit less the
    margin and slower than the servo speed limit at the cycle period (x a search vector, rad; the rule is
    limits.linear_limits)."""
    unit = [path_search.vector_path(e, 8) for e in np.eye(2 + 4 * harmonics)]  # r(tau) is linear in x
    return limits.linear_limits(robot, unit, period_s, limit_margin_deg, dense)


def stance_margins(robot: RobotModel, paths: list, labels: np.ndarray, steps: int = STABLE_STEPS) -> np.ndarray:
    """(P, M (steps + 1)) m: stability margin of each segment's stance along each path (segment ends and
    `steps` points, as loads.segment_margins)."""
    lab = np.asarray(labels, int)
    m = len(lab)
    tau = (2 * np.pi * (np.arange(m)[:, None] + np.arange(steps + 1)[None, :] / steps) / m).ravel()
    pos = foot_kinematics(robot, np.stack([p.shapes(tau) for p in paths])).pos  # (P, n, F, 2)
    stance = robot.patterns[np.repeat(lab, steps + 1)]
    return loadmod.stability_margin(pos, np.broadcast_to(stance, pos.shape[:-1]), loadmod.centre_of_mass(robot))


def refine_labelled(robot: RobotModel, labels: np.ndarray, x0: np.ndarray, heading: float, *,
                    max_rotation: float | None = 0.05, stable: float | None = None, loads: str = "equal",
                    period_s: float = 4.0, limit_margin_deg: float = REFINE_LIMIT_MARGIN_DEG, steps: int = 4,
                    deadline: float = math.inf, maxiter: int = 60, max_evaluations: int | None = None,
                    bias: np.ndarray | None = None, relax: bool = True,
                    cancel=None) -> tuple[np.ndarray | None, dict]:
    """SLSQP on the search vector with the labels fixed (module doc); heading: requested travel, rad.

    bias: (dx, dy, dtheta) (m, m, rad, start frame) added to every cycle computed on `steps` steps per
    segment: the finer simulation less the coarse one at x0, so constraints hold on the finer model to
    first order while SLSQP evaluates the cheap one.
    relax: a nonlinear constraint (heading, rotation, stance margin) that x0 breaks is relaxed to x0's value
    (a plan kept as admissible as it came); False: every one holds as stated, and SLSQP starts outside
    them (a bias that moves the heading or rotation beyond the bounds: physics.corrected).
    Returns the best feasible vector visited (None if none was) and its along-travel (BL per cycle,
    on `steps` steps per segment) with SLSQP's own outcome; at most `max_evaluations` evaluations (a wall-clock
    `deadline` (perf_counter) stops it too, `capped` in the answer). cancel: a threading.Event checked at every
    evaluation (request.PlanningCancelled once set, through SLSQP).
    """
    from scipy.optimize import minimize

    lab = np.asarray(labels, int)
    a, b = linear_limits(robot, (len(x0) - 2) // 4, period_s, limit_margin_deg)
    # a start outside a padded constraint (a plan within 2 deg but beyond 1.9, a margin below the pad, a fixed
    # path on the joint limit) is feasible by its own value: such a constraint is relaxed to it, no further
    x0 = np.asarray(x0, float)
    b = np.maximum(b, a @ x0)
    ev = _LabelledEvaluation(robot, lab, heading, a, b, max_rotation=max_rotation, stable=stable, loads=loads,
                             steps=steps, bias=bias, deadline=deadline, max_evaluations=max_evaluations,
                             cancel=cancel)
    constraints = [{"type": "ineq", "fun": lambda x: b - a @ x, "jac": lambda x: -a},
                   {"type": "ineq", "fun": lambda x: ev(x)[2], "jac": lambda x: ev(x)[3]}]
    outcome = "stopped at the evaluation budget"
    try:
        if relax:
            ev.relax_to(x0)
        res = minimize(lambda x: -ev(x)[0], x0, jac=lambda x: -ev(x)[1],
                       constraints=constraints, method="SLSQP", options={"maxiter": maxiter, "ftol": 1e-7})
        outcome = str(res.message)
    except _OutOfBudget:
        if ev.capped:
            outcome = "stopped at the wall-clock cap"
    return ev.best_x, {"along_bl": ev.best_along, "evaluations": ev.evaluations, "slsqp": outcome,
                       "capped": ev.capped}


class _LabelledEvaluation:
    """refine_labelled's objective and nonlinear constraints at a search vector x, with forward-difference
    gradients (the D + 1 paths in one batched solve), memoised for SLSQP's repeated calls; keeps the best
    feasible x visited and counts evaluations against the budgets (_OutOfBudget past them)."""

    def __init__(self, robot: RobotModel, labels: np.ndarray, heading: float, a: np.ndarray, b: np.ndarray, *,
                 max_rotation: float | None, stable: float | None, loads: str, steps: int,
                 bias: np.ndarray | None, deadline: float, max_evaluations: int | None, cancel):
        self.robot, self.labels, self.a, self.b = robot, labels, a, b
        self.stable, self.loads, self.steps = stable, loads, steps
        self.deadline, self.max_evaluations, self.cancel = deadline, max_evaluations, cancel
        self.c = np.array([math.cos(heading), math.sin(heading)])
        self.cperp = np.array([-self.c[1], self.c[0]])
        self.slack = math.tan(math.radians(DIRECTION_TOL_DEG))
        self.rot = None if max_rotation is None else ROTATION_SHARE * max_rotation
        self.shift = np.zeros(3) if bias is None else np.asarray(bias, float)
        self.memo: dict = {}
        self.relax: np.ndarray | float = 0.0  # subtracted from the nonlinear constraints (relax_to)
        self.best_along: float = -math.inf
        self.best_x: np.ndarray | None = None
        self.evaluations, self.capped = 0, False

    def relax_to(self, x0: np.ndarray) -> None:
        """Relax the nonlinear constraints that x0 breaks to x0's values; forget x0 as a kept point."""
        self.relax = np.minimum(self(x0)[2], 0.0)
        self.memo.clear()
        self.best_along, self.best_x = -math.inf, None

    def __call__(self, x: np.ndarray):
        """(along, its gradient, constraints g >= 0, their Jacobian) at x."""
        key = x.tobytes()
        if key in self.memo:
            return self.memo[key]
        check_cancel(self.cancel)
        if self.max_evaluations is not None and self.evaluations >= self.max_evaluations:
            raise _OutOfBudget
        if time.perf_counter() > self.deadline:
            self.capped = True
            raise _OutOfBudget
        xs = np.vstack([x, x + FD_STEP * np.eye(len(x))])
        along, g = self._along_and_constraints(xs)
        out = (along[0], (along[1:] - along[0]) / FD_STEP, g[0], (g[1:] - g[0]).T / FD_STEP)
        self.memo.clear()
        self.memo[key] = out
        self.evaluations += 1
        if along[0] > self.best_along and (g[0] >= -FEASIBLE_TOL).all() and (self.a @ x <= self.b + 1e-9).all():
            self.best_along, self.best_x = float(along[0]), x.copy()
        return out

    def _along_and_constraints(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-travel (BL per cycle) and constraints (heading, rotation, stance margins; relaxed) of the
        labelled cycles on the paths of the vectors xs (P, D)."""
        robot, lab, bl = self.robot, self.labels, self.robot.body_length
        paths = [path_search.vector_path(v, len(lab)) for v in xs]
        e = path_elements.labelled_cycles(robot, paths, robot.patterns, lab, self.steps, self.loads) + self.shift
        along, off = e[:, :2] @ self.c / bl, e[:, :2] @ self.cperp / bl
        cons = [self.slack * along - off, self.slack * along + off]
        if self.rot is not None:
            cons += [self.rot - e[:, 2], self.rot + e[:, 2]]
        g = np.stack(cons, -1)
        if self.stable is not None:
            g = np.concatenate([g, stance_margins(robot, paths, lab) - self.stable - STABLE_PAD], -1)
        return along, g - self.relax


def refine(tp, plan, harmonics: int | tuple[int, ...] = REFINE_HARMONICS, *, max_rotation: float | None = 0.05,
           stable: float | None = None, loads: str = "equal", objective: str = "per-cycle", period_s: float = 4.0,
           switch_s: float = 0.4, budget: int = 200, deadline: float = math.inf,
           limit_margin_deg: float = REFINE_LIMIT_MARGIN_DEG, steps: int = 2, tol_bl: float = 1e-3,
           max_rounds: int = 12, maxiter: int = 20, progress=True, cancel=None, on_best=None):
    """Rounds of refine_labelled and the DP from a true-model plan (module doc): (best plan, report).

    tp: a true_model.TrueModelPlanner; plan: its TrueModelPlan for a travel direction; the other
    arguments as TrueModelPlanner.plan; harmonics: the Fourier harmonics of the refined path, or a schedule
    of them (the next when a round gains less than tol_bl); budget: evaluations (refine_labelled's) over all
    rounds; deadline: a wall-clock safety cap (perf_counter; `capped` in the report when it stopped the rounds).
    The report lists every round (BL per cycle, evaluations, s).
    cancel: a threading.Event; once set, request.PlanningCancelled is raised (nothing is returned).
    progress: True (lines on stderr), False, or a callable taking each line; on_best(plan): called with
    each better plan as it is found.
    """
    heading = requested_heading(plan.direction)
    if heading is None:
        raise ValueError("path refinement is for travel directions (forward, lateral, a heading)")
    t0 = time.perf_counter()
    used, capped, best = 0, False, plan
    score = (lambda p: p.per_second_bl) if objective == "per-second" else (lambda p: p.along_bl)
    rounds: list[dict] = [{"round": 0, "along_bl": plan.along_bl, "s": 0.0}]
    schedule = [int(harmonics)] if isinstance(harmonics, (int, np.integer)) else [int(h) for h in harmonics]
    level = 0
    for k in range(1, max_rounds + 1):
        check_cancel(cancel)
        if used >= budget:
            break
        if time.perf_counter() > deadline:
            capped = True
            break
        h = max(schedule[level], len(best.path.coefficients()[0]))
        new, info, why = _round(tp, best, h, heading, max_rotation=max_rotation, stable=stable, loads=loads,
                                objective=objective, period_s=period_s, switch_s=switch_s,
                                limit_margin_deg=limit_margin_deg, steps=steps, deadline=deadline,
                                max_evaluations=budget - used, maxiter=maxiter, cancel=cancel)
        used += info["evaluations"]
        capped = capped or info["capped"]
        if new is None:
            rounds.append({"round": k, "note": why, "s": time.perf_counter() - t0})
            break
        on_course = abs(new.direction_error_deg) <= 2.0
        gain = score(new) - score(best)
        rounds.append(_round_entry(k, h, info, new, t0))
        path_search.say(progress, f"[path refine {plan.direction}] round {k}, {h} harmonics: {new.along_bl:.3f} "
                                  f"BL/cycle (labels fixed {info['along_bl']:.3f}), "
                                  f"{used}/{budget} evaluations, {time.perf_counter() - t0:.0f} s")
        if on_course and gain > 0:
            best = new
            if on_best is not None:
                on_best(best)
        if not (on_course and gain >= tol_bl):  # this level has converged: the next harmonics, or stop
            if level + 1 == len(schedule):
                break
            level += 1
    return best, {"rounds": rounds, "harmonics": schedule, "refine_s": time.perf_counter() - t0,
                  "evaluations": used, "budget": budget, "capped": capped,
                  "start_bl": plan.along_bl, "refined_bl": best.along_bl}


def _round(tp, best, h: int, heading: float, *, max_rotation: float | None, stable: float | None, loads: str,
           objective: str, period_s: float, switch_s: float, limit_margin_deg: float, steps: int, deadline: float,
           max_evaluations: int, maxiter: int, cancel):
    """One round of refine: the best plan's path (h harmonics) refined with its labels fixed (refine_labelled),
    put onto the joint limits, and the labels planned anew on it (the DP): (the new plan or None,
    refine_labelled's info, why None)."""
    robot = tp.robot
    x, info = refine_labelled(robot, best.labels, path_search.path_vector(best.path, h), heading,
                              bias=_fine_less_coarse(robot, best, steps, loads),
                              max_rotation=max_rotation, stable=stable, loads=loads, period_s=period_s,
                              limit_margin_deg=limit_margin_deg, steps=steps, deadline=deadline,
                              max_evaluations=max_evaluations, maxiter=maxiter, cancel=cancel)
    if x is None:
        return None, info, f"no admissible point ({info['slsqp']})"
    path = _onto_limits(robot, x, best.path.samples, period_s, limit_margin_deg)
    try:
        new = tp.plan(path, best.direction, best.switches, max_rotation, stable=stable, loads=loads,
                      objective=objective, period_s=period_s, switch_s=switch_s, cancel=cancel)
    except PlanningCancelled:
        raise
    except ValueError as exc:
        return None, info, f"the DP found no gait on the refined path: {exc}"
    return new, info, ""


def _round_entry(k: int, h: int, info: dict, new, t0: float) -> dict:
    """A refinement round's line of the report: harmonics, travel with the labels fixed and re-planned (BL per
    cycle), the plan's direction error and rotation, SLSQP's evaluations and outcome, time since t0 (s)."""
    return {"round": k, "harmonics": h, "labelled_bl": info["along_bl"], "along_bl": new.along_bl,
            "direction_error_deg": new.direction_error_deg,
            "rotation_rad": float(new.simulated["dtheta_rad"]), "evaluations": info["evaluations"],
            "slsqp": info["slsqp"], "s": time.perf_counter() - t0}


def _fine_less_coarse(robot: RobotModel, plan, steps: int, loads: str) -> np.ndarray:
    """The plan's re-simulated cycle less the labelled cycle on `steps` steps per segment (m, m, rad): the
    bias refine_labelled adds to its cheap cycles."""
    fine = plan.simulated
    coarse = path_elements.labelled_cycles(robot, [plan.path], robot.patterns, plan.labels, steps, loads)[0]
    return np.array([fine["dx_bl"] * robot.body_length, fine["dy_bl"] * robot.body_length,
                     fine["dtheta_rad"]]) - coarse


def _onto_limits(robot: RobotModel, x: np.ndarray, samples: int, period_s: float,
                 limit_margin_deg: float) -> ShapePath:
    """The path of a refined vector; the 360 phases of the constraints let a sliver through: such a path is
    scaled back onto the limits (720 phases)."""
    path = path_search.vector_path(x, samples)
    s, _ = limits.boundary_scale(robot, path, period_s, limit_margin_deg=limit_margin_deg)
    if s < 1:
        path = path_search.vector_path(path_search.scaled(x, s * (1 - 1e-9)), samples)
    return path


def optimise(tp, direction: str = "lateral", switches: int = 6, max_rotation: float | None = 0.05,
             stable: float | None = None, loads: str = "equal", objective: str = "per-cycle",
             period_s: float = 4.0, switch_s: float = 0.4, budget: int = 400, budget_s: float = 600.0,
             samples: int = 48, progress=True, start=None, search_share: float = SEARCH_SHARE, cancel=None,
             on_best=None, on_plan=None, **search_kw):
    """Free-path gait (module doc): one arm per seed (the widest circle traversed once, and twice, per cycle;
    or `start`), each (with search_share > 0) a CMA-ES search, the plan and its refinement in an equal share
    of ARMS_SHARE of the budget; the best arm's plan is refined for the rest. Returns (plan, report).
    budget: evaluations (refine's; a CMA-ES search's candidates count one each); budget_s: the wall-clock
    safety cap (report["capped"] when it stopped any part).
    cancel: a threading.Event checked throughout (search, plans, refinement): once set,
    request.PlanningCancelled is raised and nothing is returned (the arms' plans are discarded);
    on_best(plan) is called with every plan better than all before it (a caller keeps the best so far);
    on_plan(plan) with every full-resolution plan within 2 deg of the request (the arms' seeds and searches,
    the refinements' improvements: the candidates a caller may judge in another model, physics.repair);
    progress: as refine."""
    robot = tp.robot
    _check_patterns(robot)
    t0 = time.perf_counter()
    seeds = ([("the given path", start)] if start is not None else
             [(f"the widest circle traversed {t} time{'s' if t > 1 else ''} per cycle",
               path_search.widest_circle(robot, samples, 2, period_s, turns=t)) for t in path_search.SEED_TURNS])
    run = _Optimisation(tp, direction, switches, max_rotation, t0 + budget_s, dict(
        stable=stable, loads=loads, objective=objective, period_s=period_s, switch_s=switch_s),
        samples, progress, cancel, on_best, on_plan)
    arms: list[dict] = []
    best = None
    for i, (label, seed) in enumerate(seeds):
        share = int((ARMS_SHARE * budget - run.used) // (len(seeds) - i))
        plan, arm = run.arm(label, seed, share, search_share, search_kw)
        arms.append(arm)
        if best is None or run.score(plan) > run.score(best[0]):
            best = (plan, i)
    assert best is not None
    plan, chosen = best
    report = {**arms[chosen], "arms": arms, "arm": chosen}
    left = budget - run.used
    if left > 0:
        plan, report["refine_more"] = run.refine(plan, left)
    report["total_s"] = time.perf_counter() - t0
    report.update(budget=budget, evaluations_used=run.used, budget_s=budget_s, capped=run.capped)
    if run.capped:
        path_search.say(progress, f"[path refine {direction}] stopped by the wall-clock cap of {budget_s:.0f} s after "
                                  f"{run.used} of {budget} evaluations: the result depends on the machine's load")
    return plan, report


def _check_patterns(robot: RobotModel) -> None:
    """Refuse a robot with more contact patterns than `optimise` plans its candidate paths over."""
    n_pat = len(robot.patterns)
    if n_pat > MAX_OPTIMISE_PATTERNS:
        raise ValueError(f"the free-path search is for robots with at most {MAX_OPTIMISE_PATTERNS} contact patterns: "
                         f"{robot.name} has {n_pat}, and every candidate path is planned over all of them (the "
                         f"centipede's segment table alone takes about a minute per path); plan on a fixed path "
                         f"(circle:, ellipse:, fourier:) or list fewer patterns in the robot YAML (contacts:)")


class _Optimisation:
    """One `optimise` run: the request, the evaluations used, whether the wall-clock cap stopped a part, and
    the best plan so far (on_best is called with each plan better than every one before)."""

    def __init__(self, tp, direction: str, switches: int, max_rotation: float | None, deadline: float,
                 plan_kw: dict, samples: int, progress, cancel, on_best, on_plan=None):
        self.tp, self.direction, self.switches, self.max_rotation = tp, direction, switches, max_rotation
        self.deadline, self.kw, self.samples, self.progress = deadline, plan_kw, samples, progress
        self.cancel, self.on_best, self.on_plan = cancel, on_best, on_plan
        self.used, self.capped = 0, False
        self.best_so_far: list = []

    def score(self, p) -> float:
        return p.per_second_bl if self.kw["objective"] == "per-second" else p.along_bl

    def plan(self, path):
        """The true-model plan on `path` (offered as the best so far)."""
        return self.offer(self.tp.plan(path, self.direction, self.switches, self.max_rotation, **self.kw,
                                       cancel=self.cancel))

    def offer(self, p):
        """on_plan with every plan within 2 deg of the request, on_best with those better than every one before
        (the arms' refinements included)."""
        if self.on_plan is not None and abs(p.direction_error_deg) <= 2.0:
            self.on_plan(p)
        if self.on_best is not None and abs(p.direction_error_deg) <= 2.0 and (
                not self.best_so_far or self.score(p) > self.score(self.best_so_far[0])):
            self.best_so_far[:] = [p]
            self.on_best(p)
        return p

    def refine(self, plan, budget: int):
        """`refine` of plan within `budget` evaluations, counted as used."""
        plan, rep = refine(self.tp, plan, max_rotation=self.max_rotation, **self.kw, budget=budget,
                           deadline=self.deadline, progress=self.progress, cancel=self.cancel, on_best=self.offer)
        self.used += rep["evaluations"]
        self.capped = self.capped or rep["capped"]
        return plan, rep

    def arm(self, label: str, seed, share: int, search_share: float, search_kw: dict):
        """One seed's arm in `share` evaluations: (search and) plan, then refine; (plan, the arm's report)."""
        used0 = self.used
        if search_share > 0:
            plan, arm = self._search(seed, max(1, int(search_share * share)), search_kw)
        else:
            plan = self.plan(seed.with_samples(self.samples))
            arm = {"seed_full_bl": plan.along_bl}
        arm["seed"] = label
        left = share - (self.used - used0)
        if left > 0:
            plan, arm["refine"] = self.refine(plan, left)
        arm["along_bl"] = plan.along_bl
        return plan, arm

    def _search(self, seed, evaluations: int, search_kw: dict):
        """A CMA-ES search from seed in `evaluations` candidates, planned; the seed's plan if it plans better."""
        kw = self.kw
        res = path_search.search(self.tp.robot, self.direction, self.switches,
                                 self.max_rotation if self.max_rotation is not None else 0.05, stable=kw["stable"],
                                 max_evaluations=evaluations,
                                 budget_s=max(1e-3, self.deadline - time.perf_counter()),
                                 samples=self.samples, period_s=kw["period_s"],
                                 loads=kw["loads"], progress=self.progress, start=seed, cancel=self.cancel,
                                 **search_kw)
        arm = {k: v for k, v in res.items() if k not in ("path", "seed_path")}
        self.used += int(res["evaluations"])
        self.capped = self.capped or bool(res.get("capped"))
        plan = self.plan(res["path"])
        seed_plan = self.plan(res["seed_path"])  # the search scored coarse tables: keep the seed if it plans better
        arm.update(seed_full_bl=seed_plan.along_bl, found_full_bl=plan.along_bl)
        if seed_plan.along_bl > plan.along_bl and abs(seed_plan.direction_error_deg) <= 2.0:
            plan = seed_plan
            arm["kept"] = "seed (the search found nothing better at full resolution)"
        return plan, arm

"""Planner dispatch to the true model: requests the fast planner cannot serve, the library, the gait of a plan.

`plan_request` serves a PlanRequest on the true model (true_model.TrueModelPlanner
on a fixed path, or path_search first for path "optimise"), stores the gait in
the library (library.store) and serves `from_library` requests from it;
`plan_gait` turns a plan into the Gait that `plan --json` writes and
`simulate --gait FILE` replays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from contact_planner.core import limits
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, make_gait, predicted_displacement
from contact_planner.model.loads import default_margin
from contact_planner.planning import library, path_refine
from contact_planner.planning.gains import direction_weights, path_outside_grid
from contact_planner.planning.request import (
    DEFAULT_BUDGET,
    DEFAULT_BUDGET_S,
    DEFAULT_MAX_ROTATION,
    PlanningError,
    check_cancel,
)
from contact_planner.planning.result import PlanResult
from contact_planner.planning.true_model import TrueModelPlan, TrueModelPlanner


@dataclass(frozen=True)
class TrueSettings:
    """The true model's physical settings of a request, its defaults resolved (request.py's module doc)."""

    loads: str  # "static" | "equal"
    stable: float | None  # margin m; None: no stability check
    max_rotation: float | None  # rad per cycle; None: free


def stable_margin_of(robot, request) -> float | None:
    """The stability margin a request asks for explicitly (stable true, or a margin given), else None: what
    the fast models check."""
    if request.stable is False or (request.stable is None and request.stable_margin is None):
        return None
    return float(request.stable_margin) if request.stable_margin is not None else default_margin(robot)


def true_settings(robot, request) -> TrueSettings:
    """Loads, stability margin and rotation bound of a true-model request: static loads (the robot YAML's
    `load`), loads.default_margin and, for a travel direction, DEFAULT_MAX_ROTATION unless the request says
    otherwise; stable false: no check; max_rotation 2 pi: free."""
    loads = request.load_model or robot.load_model
    stable = None if request.stable is False else (
        float(request.stable_margin) if request.stable_margin is not None else default_margin(robot))
    rot = request.max_rotation
    if rot is None and direction_weights(request.direction)[2] == 0:
        rot = DEFAULT_MAX_ROTATION
    if rot is not None and rot >= 2 * math.pi - 1e-9:
        rot = None
    return TrueSettings(loads, stable, rot)


def needs_true_model(request) -> bool:
    """Requests the fast planner cannot serve: the true model, a path search, static loads, per second, library."""
    return (request.field_model == "true" or request.path.strip() == "optimise" or request.load_model == "static"
            or request.objective == "per-second" or request.from_library)


def _fast_prediction(planner, path, labels) -> dict:
    """The fast models' predictions (sum of segment displacements) on the path, where the atlas covers it."""
    if path_outside_grid(planner.atlas, path):
        return {"note": "the path leaves the atlas grid: no fast-model prediction"}
    out = {}
    for model in ("potential", "line"):
        disp = planner.displacements(path, model)
        out[model] = predicted_displacement(disp, labels, planner.robot.body_length).to_dict()
    return out


def library_key(planner, request, path_text: str) -> dict:
    st = true_settings(planner.robot, request)
    return library.request_key(
        planner.robot, direction=request.direction.strip().lower(), switches=int(request.contact_switches),
        max_rotation=st.max_rotation, stable=st.stable, loads=st.loads, objective=request.objective,
        period_s=request.cycle_period_s, path=path_text)


def plan_request(planner, request, cancel=None, progress=True, on_best=None):
    """Planner.plan for the requests of `needs_true_model` (a PlanResult with the true-model gait).

    cancel: a threading.Event (Planner.plan): once set, request.PlanningCancelled; nothing is stored.
    progress, on_best: the path search's progress lines (True: stderr, or a callable) and its better plans
    as found (path_refine.optimise; `result_of_plan` turns one into a PlanResult, e.g. after a cancel)."""
    robot = planner.robot
    _refuse_fast_options(request)
    samples = request.samples if request.samples is not None else robot.gait_samples
    path_text = request.path.strip() or "default"
    st = true_settings(robot, request)
    if request.from_library:
        return _library_result(planner, request, path_text)
    tp = planner.true_model()
    t0 = time.perf_counter()
    search_info: dict | None = None
    candidates: list[TrueModelPlan] = []
    if path_text == "optimise":
        budget = request.budget if request.budget is not None else DEFAULT_BUDGET
        cap = request.budget_s if request.budget_s is not None else DEFAULT_BUDGET_S
        try:
            plan, search_info = path_refine.optimise(
                tp, request.direction, request.contact_switches, st.max_rotation, stable=st.stable,
                loads=st.loads, objective=request.objective, period_s=request.cycle_period_s,
                switch_s=request.switch_duration_s, budget=budget, budget_s=cap, samples=samples, cancel=cancel,
                progress=progress, on_best=on_best, on_plan=candidates.append)
        except PlanningError:
            raise
        except ValueError as exc:
            raise PlanningError(f"path: {exc}") from None
    else:
        plan = _fixed_path_plan(planner, tp, request, st, cancel)
    dt = time.perf_counter() - t0
    check_cancel(cancel)  # a cancel that came during the last step: nothing is stored or returned
    result = result_of_plan(planner, request, plan, dt, search_info)
    result.alternatives = [result_of_plan(planner, request, p, dt, search_info, store=False)
                           for p in alternatives(plan, candidates, request.objective)]
    return result


MAX_ALTERNATIVES = 4  # the search's other plans a result carries for a judge in another model (physics.repair)


def alternatives(chosen: TrueModelPlan, plans: list[TrueModelPlan], objective: str = "per-cycle"
                 ) -> list[TrueModelPlan]:
    """The search's distinct plans other than `chosen`, best first by the objective, at most MAX_ALTERNATIVES:
    the quasi-static model's runners-up, which another model (MuJoCo) may rank otherwise."""
    def value(p: TrueModelPlan) -> float:
        return p.per_second_bl if objective == "per-second" else p.along_bl

    seen = {(round(value(chosen), 6), tuple(np.asarray(chosen.labels).tolist()))}
    out = []
    for p in sorted(plans, key=value, reverse=True):
        key = (round(value(p), 6), tuple(np.asarray(p.labels).tolist()))
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out[:MAX_ALTERNATIVES]


def _refuse_fast_options(request) -> None:
    """PlanningError for the options of the fast models (pair, switch penalty, drift, noise, pattern rules) and
    for a fast field model asked for what only the true model serves."""
    if request.pair:
        raise PlanningError("pair: the true-model DP bounds the simulated rotation itself (max_rotation); "
                            "a rotation-cancelling pair is for the fast models")
    if request.switch_penalty is not None:
        raise PlanningError("switch_penalty: the true-model DP takes a number of contact switches")
    if request.max_drift is not None or request.contact_noise or request.forbid_patterns or request.min_arc != 1 \
            or request.lift_first:
        raise PlanningError("field_model true: max_drift, contact_noise and pattern constraints are for the fast "
                            "models (the true DP re-aims to the requested direction itself)")
    if request.field_model != "true" and not request.from_library:
        raise PlanningError(f"field_model: {request.field_model!r} cannot serve path 'optimise', load_model "
                            "static or objective per-second; use field_model true")


def _library_result(planner, request, path_text: str):
    """The stored gait of the request's library key as a PlanResult; PlanningError when none is stored."""
    robot = planner.robot
    key = library_key(planner, request, path_text)
    t0 = time.perf_counter()
    entry = library.lookup(key)
    if entry is None:
        raise PlanningError(f"from_library: no library entry for {robot.name} {request.direction} "
                            f"{request.contact_switches} switches, path {path_text} (plan it once without "
                            f"from_library: it is stored)")
    return _result_from_entry(planner, request, entry, time.perf_counter() - t0)


def _fixed_path_plan(planner, tp: TrueModelPlanner, request, st: TrueSettings, cancel) -> TrueModelPlan:
    """The true-model plan on the request's fixed path, refused when the path leaves the joint limits or the
    servo speed at the cycle period."""
    robot = planner.robot
    path = planner.path(request)
    adm = limits.admissibility(robot, path, request.cycle_period_s, limit_margin_deg=0.0)
    if not adm["ok"]:
        raise PlanningError(f"path: {path.describe()} exceeds the joint limits or the servo speed at a "
                            f"{request.cycle_period_s} s cycle (joint {np.degrees(adm['max_joint_rad']):.0f} of "
                            f"{np.degrees(adm['joint_limit_rad']):.0f} deg, {adm['max_rate_rad_s']:.2f} of "
                            f"{adm['speed_limit_rad_s']:.2f} rad/s)")
    try:
        return tp.plan(path, request.direction, request.contact_switches, st.max_rotation,
                       stable=st.stable, loads=st.loads, objective=request.objective,
                       period_s=request.cycle_period_s, switch_s=request.switch_duration_s, cancel=cancel)
    except PlanningError:
        raise
    except ValueError as exc:
        raise PlanningError(f"field_model true: {exc}") from None


def result_of_plan(planner, request, plan: TrueModelPlan, solve_time_s: float, search_info: dict | None = None,
                   store: bool = True):
    """The PlanResult of a true-model plan (its Gait with the fast-model predictions beside it); stored in the
    gait library unless `store` is false (a best-so-far plan of a cancelled search)."""
    tp = planner.true_model()
    path = plan.path  # the start phase may have moved (a Fourier path then)
    info = search_info or {}
    solver = "se2_dp" + ("+cma" if "evaluations" in info else "") + ("+slsqp" if "refine" in info else "")
    gait = plan_gait(tp, plan, request.objective, solver, solve_time_s)
    report = gait.notes["true_model"]
    report["fast_model_prediction"] = _fast_prediction(planner, path, plan.labels)
    if search_info:
        report["path_search"] = search_info
    if store:
        key = library_key(planner, request, request.path.strip() or "default")
        library.store(planner.robot, key, path.to_dict(), planner.robot.patterns[plan.labels],
                      {**report, "gait": gait.to_dict()})
    return PlanResult(request, gait)


def plan_gait(tp: TrueModelPlanner, plan: TrueModelPlan, objective: str = "per-cycle", solver: str = "se2_dp",
              solve_time_s: float = 0.0):
    """The Gait of a true-model plan (its path, stances, simulated cycle as the prediction, the report in
    notes["true_model"]): what `plan --json` writes and `simulate --gait FILE` replays."""
    robot = tp.robot
    table, _ = tp.table(plan.path, plan.info.get("loads", "equal"))
    value = (plan.per_second_bl if objective == "per-second" else plan.along_bl) * robot.body_length  # m or m/s
    gait = make_gait(robot, plan.direction, "true", plan.path, table, plan.labels, value, solver, solve_time_s)
    s = plan.simulated
    gait.predicted = Displacement(s["dx_bl"], s["dy_bl"], s["dtheta_rad"])
    gait.notes["true_model"] = plan.to_dict(robot)
    return gait


def _result_from_entry(planner, request, entry, dt):
    gait = Gait.from_dict(entry["report"]["gait"])
    gait.solve_time_s = dt
    gait.notes["true_model"] = {k: v for k, v in entry["report"].items() if k != "gait"}
    gait.notes["from_library"] = True
    return PlanResult(request, gait)

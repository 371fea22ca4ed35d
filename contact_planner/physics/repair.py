"""A plan checked in MuJoCo and, where the physics does not confirm it, repaired: what `plan` returns by default.

`verify_and_repair(planner, result)` plays the plan's executed cycles in the MuJoCo world (verify.verify) and
checks them against the bounds of a straight, upright gait (`problems`): no cycle tipped (tilt over 5 deg or
the belly loaded), no lifted foot carrying load, and for a travel direction with a rotation bound (the
request's max_rotation, else request.DEFAULT_MAX_ROTATION; max_rotation 2 pi: none) |rotation| within it,
and without an explicit max_rotation (a straight request) the heading within refine.HEADING_BOUND_DEG. Where
the plan misses them and `request.repair`:

1. **upright**: a plan that tipped or loaded a lifted foot and was made without a stability check (the fast
   models' default) is planned again with the robot's stability margin (loads.default_margin: the support
   polygon shrunk by it; `stable` false, `--stable off`, is the user's choice and is kept);
2. **chosen in physics**: a free-path search's plan (path optimise) that misses them is played beside the
   search's runners-up (PlanResult.alternatives, at most true_dispatch.MAX_ALTERNATIVES more rollouts), and
   the best by refine.score (travel along the request less the bounds' penalties) among the upright ones is
   kept: the quasi-static model ranks fast free paths otherwise than the physics;
3. **corrected** (a search request's true-model gait): a single gait still outside the rotation or heading
   bound has its path re-optimised on the true model plus MuJoCo's offset (corrected.correct: modifier
   adaptation, its stances kept, at most corrected.ITERATIONS of the `evaluations` rollouts): the fast
   free paths keep their speed where the straightening below gives it up (lateral: 0.506 against 0.452);
4. **straight**: a single gait still outside the rotation or heading bound is tuned on MuJoCo rollouts
   (refine.refine, its stances kept, at most `evaluations` candidates, stopping at the first one inside the
   bounds with the margins of refine's goals: 0.04 rad, 4 deg; for a search request, which asks for the
   fastest gait, the farthest inside the bounds in what the correction left of the budget) and rebuilt on its own model
   (refine.rebuild: the fast model's prediction on the new path, or the true model's simulation).

The result is verified again; its `verified` has `meets_bounds`, the `bounds` and `problems` left, and the
gait's notes `mujoco_repair` say what was done, with the first plan's prediction and MuJoCo cycle beside the
repaired one's. The JSON's `expected` is MuJoCo's mean cycle, `predicted` the model's. A request without
`verify` is neither played nor repaired (the fast model stays fast); pairs and turns get step 1 only.

Measured 2026-12-18 (hexapod K 6, 4 s cycles, `plan --json`): the fast lateral plan (tipped 12 deg, -0.52 rad
per cycle in MuJoCo) re-planned stable and refined in 18 rollouts: +0.19 BL sideways, -0.02 rad; the true
lateral plan (-0.107 rad) in 10 rollouts; docs/physics.md has the table and the commands.
"""

from __future__ import annotations

import math
import time

from contact_planner.core.direction import requested_heading
from contact_planner.model.loads import default_margin
from contact_planner.physics import corrected
from contact_planner.physics import refine as refmod
from contact_planner.physics.verify import verify_result
from contact_planner.planning.gains import direction_weights
from contact_planner.planning.request import (
    DEFAULT_MAX_ROTATION,
    DEFAULT_REPAIR_EVALUATIONS,
    PlanningError,
    PlanRequest,
    check_cancel,
)
from contact_planner.planning.result import PlanResult
from contact_planner.planning.true_dispatch import stable_margin_of, true_settings

REPAIR_EVALUATIONS = DEFAULT_REPAIR_EVALUATIONS  # MuJoCo candidates a repair plays at most (hexapod: about 0.7 s
# each on an idle core)


FREE_ROTATION = 6.283  # rad per cycle: a max_rotation of 2 pi (to the 3 decimals a user types) bounds nothing


def rotation_bound(request: PlanRequest) -> float | None:
    """The rotation bound (rad per cycle) a verified plan is held to: the request's max_rotation, else
    DEFAULT_MAX_ROTATION for a travel direction; None for a turn or max_rotation 2 pi (free)."""
    if direction_weights(request.direction)[2] != 0:
        return None
    rot = request.max_rotation if request.max_rotation is not None else DEFAULT_MAX_ROTATION
    return None if rot >= FREE_ROTATION else float(rot)


def problems(verified: dict, request: PlanRequest) -> list[str]:
    """What keeps a verified plan (verify.verify's answer) from being straight and upright (module doc)."""
    out = []
    cyc = verified["cycle_metrics"]
    if verified["tipped"] or verified["max_tilt_deg"] >= refmod.TILT_BOUND_DEG:
        out.append(f"tipped ({verified['max_tilt_deg']:.1f} deg)")
    if any(c["lifted_loaded_share"] > 0 for c in cyc):
        out.append("a lifted foot carries load")
    bound = rotation_bound(request)
    heading = requested_heading(request.direction)
    d = verified["per_cycle"]
    if bound is not None and abs(d["dtheta_rad"]) > bound:
        out.append(f"rotation {d['dtheta_rad']:+.3f} rad per cycle beyond {bound:g}")
    if request.max_rotation is None and bound is not None and heading is not None:  # a straight request
        err = math.degrees(math.remainder(math.atan2(d["dy_bl"], d["dx_bl"]) - heading, 2 * math.pi))
        if abs(err) > refmod.HEADING_BOUND_DEG:
            out.append(f"heading {err:+.1f} deg off the request")
    return out


def _upright(found: list[str]) -> bool:
    return not any(p.startswith(("tipped", "a lifted")) for p in found)


def _mark(verified: dict, request: PlanRequest) -> list[str]:
    found = problems(verified, request)
    verified.update(meets_bounds=not found, problems=found,
                    bounds={"rotation_rad": rotation_bound(request),
                            "heading_deg": refmod.HEADING_BOUND_DEG if request.max_rotation is None else None,
                            "tilt_deg": refmod.TILT_BOUND_DEG, "lifted_loaded_share": 0.0})
    return found


def _summary(result: PlanResult, verified: dict) -> dict:
    return {"solver": result.gait.solver, "predicted": result.predicted_sequence().scaled(
        1 / len(result.sequence)).to_dict(), "mujoco": verified["per_cycle"],
        "max_tilt_deg": verified["max_tilt_deg"], "problems": list(verified["problems"])}


def verify_and_repair(planner, result: PlanResult, evaluations: int = REPAIR_EVALUATIONS, progress=False,
                      cancel=None) -> PlanResult:
    """The plan verified in MuJoCo and, where it misses the bounds and request.repair, repaired (module doc).

    evaluations: the straightening's budget of MuJoCo candidates (0: check only). Returns the plan to use
    (result itself when it meets the bounds or nothing could be done) with `verified` set."""
    request = result.request
    robot = planner.robot
    t0 = time.perf_counter()
    first = verify_result(robot, result)
    found = _mark(first, request)
    if not found or not request.repair:
        return result
    steps: list[dict] = []
    best: Option = (result, first, found)
    if not _upright(found) and result.gait.field_model != "true" and stable_margin_of(robot, request) is None \
            and request.stable is not False:
        best = _stable_replan(planner, best, steps, progress, cancel)
    heading = requested_heading(request.direction)
    bound = rotation_bound(request)
    if best[0] is result and result.alternatives and evaluations > 0 and heading is not None \
            and bound is not None:
        best = _choose(robot, best, heading, bound, steps, cancel)
    if best[2] and _upright(best[2]) and evaluations > 0:
        if best[0].partner is None and heading is not None and bound is not None:
            left = evaluations
            if best[0].gait.field_model == "true" and is_search_request(request):
                best, used = _correct(planner, best, heading, bound, evaluations, steps, progress, cancel)
                left -= used
            if best[2] and left > 0:
                best = _straighten(planner, best, heading, bound, left, steps, progress, cancel)
        else:
            steps.append({"step": "mujoco refine", "skipped": "pairs and turns are not refined" if bound is not None
                          else "no rotation bound"})
    plan, verified, found = best
    plan.verified = verified
    plan.gait.notes["mujoco_repair"] = {
        "original": _summary(result, first), "steps": steps, "repaired": plan is not result,
        "meets_bounds": not found, "wall_s": time.perf_counter() - t0,
        "note": ("the first plan missed the bounds in MuJoCo; " + (
            "the returned plan meets them" if not found else "the returned plan still misses: " + "; ".join(found)))}
    return plan


Option = tuple[PlanResult, dict, list[str]]  # a plan, its verification (verify.verify) and the bounds it misses


def _stable_replan(planner, best: Option, steps: list[dict], progress, cancel) -> Option:
    """Step 1: the request planned again with the robot's stability margin; kept when it is upright."""
    request = best[0].request
    margin = default_margin(planner.robot)
    try:
        again = planner.plan(request.with_(stable=True), cancel=cancel, progress=progress)
    except PlanningError as exc:
        steps.append({"step": "stable re-plan", "stable_margin_m": margin, "failed": str(exc)})
        return best
    v = verify_result(planner.robot, again)
    found = _mark(v, request)
    steps.append({"step": "stable re-plan", "stable_margin_m": margin, "mujoco": v["per_cycle"],
                  "max_tilt_deg": v["max_tilt_deg"], "problems": found})
    return (again, v, found) if _upright(found) else best


def _correct(planner, best: Option, heading: float, bound: float, evaluations: int, steps: list[dict],
             progress, cancel) -> tuple[Option, int]:
    """Step 3a: a true-model gait's path re-optimised on its model corrected by MuJoCo (corrected.correct, at
    most corrected.ITERATIONS of the budget's rollouts) and rebuilt on the true model; kept when it is upright
    and misses no more bounds than before. Returns the option to go on with and the rollouts played."""
    plan, _v, found = best
    request, robot = plan.request, planner.robot
    stable = _stable_of(robot, plan)
    loads = (plan.gait.notes.get("true_model") or {}).get("loads", "static")
    try:
        fixed, report = corrected.correct(
            robot, plan.gait, heading, max_rotation=bound, stable=stable, loads=loads,
            iterations=min(corrected.ITERATIONS, evaluations), period_s=request.cycle_period_s,
            switch_s=request.switch_duration_s, dt=request.trajectory_dt, progress=progress, cancel=cancel)
        info = {"stable_margin_m": stable, "objective": request.objective, "mujoco_correction": _brief(report)}
        again = refmod.rebuild(planner, request, plan, fixed, info)
    except (PlanningError, ValueError) as exc:
        steps.append({"step": "mujoco correction", "failed": str(exc)})
        return best, 0
    v = verify_result(robot, again)
    again_found = _mark(v, request)
    steps.append({"step": "mujoco correction", "rollouts": report["rollouts"], "chosen": report["chosen"],
                  "stable_margin_m": stable, "mujoco": v["per_cycle"], "max_tilt_deg": v["max_tilt_deg"],
                  "problems": again_found})
    keep = _upright(again_found) and len(again_found) <= len(found)
    return ((again, v, again_found) if keep else best), report["rollouts"]


def _straighten(planner, best: Option, heading: float, bound: float, evaluations: int, steps: list[dict],
                progress, cancel) -> Option:
    """Step 3: the gait tuned on MuJoCo rollouts (refine.refine) and rebuilt on its model; kept when it is upright
    and misses no more bounds than before."""
    plan, _v, found = best
    request, robot = plan.request, planner.robot
    stable = _stable_of(robot, plan)
    try:
        refined, report = refmod.refine(
            robot, plan.gait, heading, max_rotation=bound, stable=stable, evaluations=evaluations,
            period_s=request.cycle_period_s, switch_s=request.switch_duration_s, dt=request.trajectory_dt,
            progress=progress, cancel=cancel, stop_when_met=not is_search_request(request))
        again = refmod.rebuild(planner, plan.request, plan, refined,
                               {"stable_margin_m": stable, "objective": request.objective,
                                "mujoco_refine": _brief(report)})
    except (PlanningError, ValueError) as exc:
        steps.append({"step": "mujoco refine", "failed": str(exc)})
        return best
    v = verify_result(robot, again)
    again_found = _mark(v, request)
    steps.append({"step": "mujoco refine", "candidates": report["candidates"], "refused": report["refused"],
                  "stable_margin_m": stable, "mujoco": v["per_cycle"], "max_tilt_deg": v["max_tilt_deg"],
                  "problems": again_found})
    return (again, v, again_found) if _upright(again_found) and len(again_found) <= len(found) else best


def is_search_request(request: PlanRequest) -> bool:
    """A free-path search request: it asks for the fastest gait, so its straightening plays its whole budget
    for the farthest candidate inside the bounds (not the first one inside them)."""
    return request.path.strip() == "optimise"


def _choose(robot, best: Option, heading: float, bound: float, steps: list[dict], cancel) -> Option:
    """The search's plan and its runners-up (result.alternatives) played in MuJoCo, the best by refine.score
    (travel along the request less the bounds' penalties) among the upright ones kept: (plan, verified,
    problems). The quasi-static model ranks fast free paths otherwise than the physics (module doc)."""
    result = best[0]
    request = result.request
    options: list[Option] = [best]
    for alt in result.alternatives:
        check_cancel(cancel)
        v = verify_result(robot, alt)
        options.append((alt, v, _mark(v, request)))
    scores: list[float | None] = [refmod.score(refmod.verified_outcome(v, heading), bound) if _upright(f) else None
                                  for _r, v, f in options]  # None: tipped or a lifted foot loaded, never chosen
    ranks = [-math.inf if x is None else x for x in scores]
    k = max(range(len(options)), key=ranks.__getitem__)
    steps.append({"step": "mujoco choice", "candidates": len(options), "chosen": k,
                  "predicted": [o[0].gait.predicted.to_dict() for o in options],
                  "mujoco": [o[1]["per_cycle"] for o in options], "scores": scores, "problems": options[k][2]})
    return options[k]


def _stable_of(robot, result: PlanResult) -> float | None:
    """The stance margin (m) the plan was made with, which the refinement's candidates keep (less its give)."""
    r = result.request
    if result.gait.field_model == "true":
        return true_settings(robot, r).stable
    return stable_margin_of(robot, r)


def _brief(report: dict) -> dict:
    """A refinement's or correction's report without its per-candidate scores or log (a repair's note stays
    short)."""
    return {k: v for k, v in report.items() if k not in ("scores", "start_path", "log")}

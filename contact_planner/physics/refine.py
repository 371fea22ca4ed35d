"""Path refinement on MuJoCo rollouts: a gait's path tuned so that the physics walks it straight.

The quasi-static planner's fastest statically stable gaits keep their speed in the MuJoCo world but not
their straightness (they turn 0.08-0.1 rad per cycle there while the model says 0.00-0.05). `refine`
takes a gait (its Fourier path and its stances per segment, the labels) and searches, with the labels
fixed, over the path's low harmonics: the centre and (C1, S1, C2, S2) of harmonics 1..`harmonics`
(path_search.path_vector coordinates, rad), as offsets from the start path. Each candidate is

- scaled about its centre back inside the joint limit less REFINE_LIMIT_MARGIN_DEG and the servo speed
  (core.limits.boundary_scale) where it leaves them;
- pulled towards the start (its offsets halved, up to MARGIN_HALVINGS times) while a stance comes closer
  to its support polygon's edge than `stable` less MARGIN_GIVE of it (path_refine.stance_margins, the
  planner's own check), and refused without a rollout (a penalty) if it still does;
- otherwise played `cycles` times from rest at the request's timing through the MuJoCo world
  (rollout.rollout, the same set-points as `simulate --engine mujoco` and `plan --verify mujoco`), and scored
  by `score`: the mean cycle's travel along the request (BL, start frame) less penalties for rotation
  beyond ROTATION_SHARE of the bound, a heading error beyond HEADING_GOAL_DEG, a tilt beyond TILT_GOAL_DEG
  and any share of the time a lifted foot carries load.

The search is CMA-ES (the `cma` package) with a fixed seed and a budget of `evaluations` candidates played
(MuJoCo is deterministic, so the same start, seed and budget give the same gait on an idle or a loaded
machine); the start path is played first, so the result is never worse than it by the score. Returned is
the best candidate by the score among those meeting every bound (`meets`), else the best by the score.
With `variants` (worlds with changed physics: friction, servo gain) a candidate scores its worst over them
and the robot's own world. One hexapod rollout of 5 cycles costs about 0.75 s of one idle core.
`refine_result` is `plan --refine`: a plan's gait refined and re-simulated as a plan.

Measured 2026-12-17 (hexapod forward, from the free-path search's gait, 64 candidates): goals of 4 deg
and 0.8 of the bound 0.653 BL/cycle, of 3 deg and 0.6 0.649; sigma0 0.05 over 3 harmonics 0.640.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from contact_planner.core.direction import requested_heading
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, make_gait, robot_labels
from contact_planner.core.limits import boundary_scale
from contact_planner.core.robot import RobotModel
from contact_planner.execution.trajectory import sequence_trajectory
from contact_planner.physics.rollout import PhysicsRun, rollout
from contact_planner.planning import path_search
from contact_planner.planning.gains import direction_weights, gains_table, path_outside_grid
from contact_planner.planning.path_refine import REFINE_LIMIT_MARGIN_DEG, stance_margins
from contact_planner.planning.request import PlanningError, PlanRequest, check_cancel
from contact_planner.planning.result import PlanResult
from contact_planner.planning.true_dispatch import plan_gait

DEFAULT_MAX_ROTATION = 0.05  # rad per cycle: the bound a request without max_rotation is refined to
DEFAULT_EVALUATIONS = 64  # candidates a refinement plays (hexapod: 64 rollouts, about 50 s of one idle core)
REFINE_CYCLES = 5  # cycles from rest per rollout, as the targets and `plan --verify mujoco` measure
HARMONICS = 2  # harmonics searched besides the centre: 2 + 4 * 2 = 10 coordinates
SIGMA0 = 0.03  # rad, CMA-ES's initial step on the coefficients
POPSIZE = 8
ROTATION_SHARE = 0.8  # rotation within this share of the bound costs nothing (0.04 of 0.05 rad)
HEADING_GOAL_DEG = 4.0  # heading error (start frame) that costs nothing; the bound is 5 deg
TILT_GOAL_DEG = 3.0  # tilt that costs nothing; tipping is 5 deg
HEADING_BOUND_DEG = 5.0
TILT_BOUND_DEG = 5.0
W_ROTATION = 5.0  # BL per rad beyond the goal
W_HEADING = 0.05  # BL per deg beyond the goal
W_TILT = 0.1  # BL per deg beyond the goal
W_LIFTED = 2.0  # BL per share of the time a lifted foot carries load
REFUSED = -10.0  # score of a candidate refused without a rollout
MARGIN_GIVE = 0.25  # share of the stance margin `stable` a candidate may give (1 cm: 7.5 mm kept); the
# start is on its margin, where half of all directions leave it at first order
MARGIN_HALVINGS = 4  # a candidate short of the stance margin is pulled towards the start: halved up to 4 times


REFUSAL_CAP = 8  # candidates (played or refused) per evaluation of the budget at most

ROBUST_MU_SPREAD = 0.06  # the paper's mu = 0.35 +- 0.06
ROBUST_GAIN_SHARE = 0.5  # half the servo gain: a softer servo than the model's


def robust_variants(robot: RobotModel) -> tuple[dict, ...]:
    """The worlds of refine "mujoco-robust" beside the robot's own: friction -+ ROBUST_MU_SPREAD, and the
    servo gain times ROBUST_GAIN_SHARE (core.physics_spec.PhysicsSpec fields)."""
    ph = robot.physics
    mu = ph.mu if ph.mu is not None else 0.5 * (robot.friction.along + robot.friction.across)
    return ({"mu": mu - ROBUST_MU_SPREAD}, {"mu": mu + ROBUST_MU_SPREAD},
            {"servo_kp_nm_per_rad": ph.servo_kp_nm_per_rad * ROBUST_GAIN_SHARE})


@dataclass(frozen=True)
class Outcome:
    """What one rollout did, against the request (BL per cycle, rad per cycle, deg)."""

    along_bl: float
    off_bl: float
    rotation_rad: float
    heading_error_deg: float
    max_tilt_deg: float
    lifted_loaded_share: float
    tipped: bool

    def meets(self, max_rotation: float) -> bool:
        """Every bound of the targets: rotation, heading, tilt, no lifted foot loaded, upright."""
        return (abs(self.rotation_rad) <= max_rotation and abs(self.heading_error_deg) <= HEADING_BOUND_DEG
                and self.max_tilt_deg < TILT_BOUND_DEG and self.lifted_loaded_share == 0.0 and not self.tipped)

    def to_dict(self) -> dict:
        return {"along_bl": self.along_bl, "off_axis_bl": self.off_bl, "rotation_rad": self.rotation_rad,
                "heading_error_deg": self.heading_error_deg, "max_tilt_deg": self.max_tilt_deg,
                "lifted_loaded_share": self.lifted_loaded_share, "tipped": self.tipped}


def outcome(run: PhysicsRun, heading: float) -> Outcome:
    """The rollout's mean cycle against the requested heading (rad, body frame at the start)."""
    lifted = float(np.mean([cy.lifted_loaded_share for cy in run.cycles]))
    return _outcome(run.per_cycle, heading, run.max_tilt_deg, lifted, run.tipped)


def verified_outcome(verified: dict, heading: float) -> Outcome:
    """The outcome of a verified plan (verify.verify's dict) against the requested heading (rad)."""
    lifted = float(np.mean([c["lifted_loaded_share"] for c in verified["cycle_metrics"]]))
    return _outcome(Displacement.from_dict(verified["per_cycle"]), heading, float(verified["max_tilt_deg"]), lifted,
                    bool(verified["tipped"]))


def _outcome(d: Displacement, heading: float, tilt_deg: float, lifted: float, tipped: bool) -> Outcome:
    c, s = math.cos(heading), math.sin(heading)
    along = d.dx_bl * c + d.dy_bl * s
    off = -d.dx_bl * s + d.dy_bl * c
    err = math.degrees(math.remainder(math.atan2(d.dy_bl, d.dx_bl) - heading, 2 * math.pi))
    return Outcome(float(along), float(off), float(d.dtheta_rad), err, tilt_deg, lifted, tipped)


def score(o: Outcome, max_rotation: float) -> float:
    """Travel along the request less the penalties of the module doc (BL per cycle; larger is better)."""
    return (o.along_bl - W_ROTATION * max(0.0, abs(o.rotation_rad) - ROTATION_SHARE * max_rotation)
            - W_HEADING * max(0.0, abs(o.heading_error_deg) - HEADING_GOAL_DEG)
            - W_TILT * max(0.0, o.max_tilt_deg - TILT_GOAL_DEG) - W_LIFTED * o.lifted_loaded_share
            - (1.0 if o.tipped else 0.0))


def with_path(gait: Gait, path) -> Gait:
    """The gait on another path of the same samples, its stances per segment kept."""
    if path.samples != gait.samples:
        raise ValueError(f"a path of {path.samples} samples for a gait of {gait.samples}")
    return Gait(robot=gait.robot, direction=gait.direction, field_model=gait.field_model, path=path,
                legs=list(gait.legs), patterns=[list(p) for p in gait.patterns], labels=list(gait.labels),
                predicted=gait.predicted, objective=gait.objective, solver=gait.solver,
                solve_time_s=gait.solve_time_s, switch_penalty=gait.switch_penalty, notes=dict(gait.notes))


def play(robot: RobotModel, gait: Gait, cycles: int, period_s: float, switch_s: float, dt: float) -> PhysicsRun:
    """`cycles` cycles of the gait from rest in the MuJoCo world (as `simulate --engine mujoco --gait`)."""
    return rollout(robot, sequence_trajectory(robot, [gait] * cycles, period_s, switch_s, dt))


def refine(robot: RobotModel, gait: Gait, heading: float, *, max_rotation: float = 0.05,
           stable: float | None = None, evaluations: int = DEFAULT_EVALUATIONS, seed: int = 0,
           harmonics: int = HARMONICS, cycles: int = REFINE_CYCLES, period_s: float = 4.0,
           switch_s: float = 0.4, dt: float = 0.02, sigma0: float = SIGMA0, popsize: int = POPSIZE,
           variants: tuple[dict, ...] = (), progress=True, cancel=None,
           stop_when_met: bool = False) -> tuple[Gait, dict]:
    """CMA-ES on MuJoCo rollouts over the gait's low harmonics (module doc): (best gait, report).

    heading: the requested travel direction (rad, body frame); max_rotation: the rotation bound (rad per
    cycle); stable: the stances' static margin (m; candidates keep it less MARGIN_GIVE), None: no check; evaluations:
    the budget of candidates played (>= 1; each costs 1 + len(variants) rollouts). variants: worlds beside
    the robot's own, each a dict of core.physics_spec.PhysicsSpec fields changed (e.g. {"mu": 0.41}): a
    candidate scores its worst score over all worlds and meets the bounds only when it does in each.
    The report has the start's and the result's outcome (the robot's own world; the variants' beside),
    every evaluation's score, the wall time and whether the result meets every bound. cancel: a
    threading.Event checked between rollouts (request.PlanningCancelled once set). stop_when_met: end at the
    first candidate that meets every bound with its rotation within ROTATION_SHARE of the bound and its heading
    within HEADING_GOAL_DEG (a repair: straight enough, with a margin; still deterministic in the budget).
    """
    import cma  # deferred: cma (as path_search.search)

    if isinstance(evaluations, bool) or not isinstance(evaluations, (int, np.integer)) or evaluations < 1:
        raise ValueError(f"the MuJoCo refinement needs at least one evaluation, got {evaluations!r}")
    if not (math.isfinite(max_rotation) and max_rotation > 0):
        raise ValueError(f"max_rotation must be a positive number of radians, got {max_rotation}")
    run = _Refinement(robot, gait, heading, max_rotation, stable, evaluations, harmonics, cycles, period_s,
                      switch_s, dt, variants, cancel, stop_when_met)
    start_score = run.evaluate(np.zeros(run.d))
    start, start_variants = run.best["outcome"], run.best["variants"]
    es = cma.CMAEvolutionStrategy(np.zeros(run.d), sigma0, {"seed": seed + 1, "verbose": -9, "popsize": popsize,
                                                             "maxfevals": 10**6})
    gen = 0
    while not run.done():
        zs = es.ask()
        fs = []
        for z in zs:
            if run.done():
                fs.append(-REFUSED * 10)  # unevaluated: told worse than anything (the search ends here)
                continue
            fs.append(-run.evaluate(z))
        es.tell(zs, fs)
        gen += 1
        o = run.chosen()["outcome"]
        meets = "meets the bounds" if run.best_ok["x"] is not None else "not yet"
        path_search.say(progress, f"[mujoco refine] generation {gen}: {run.played()}/{evaluations} candidates, "
                        f"best {o.along_bl:.3f} BL/cycle, rotation {o.rotation_rad:+.3f} rad, heading "
                        f"{o.heading_error_deg:+.1f} deg ({meets}), {time.perf_counter() - run.t0:.0f} s")
    chosen = run.chosen()
    report = {"engine": "mujoco", "evaluations": evaluations, "stop_when_met": stop_when_met, "seed": seed,
              "harmonics": harmonics, "cycles": cycles, "sigma0_rad": sigma0, "popsize": popsize,
              "generations": gen, "start_path": gait.path.to_dict(), "start_score": start_score,
              **_outcomes(run, chosen, start, start_variants, variants)}
    return with_path(gait, path_search.vector_path(chosen["x"], gait.samples)), report


def _outcomes(run: _Refinement, chosen: dict, start, start_variants: list, variants: tuple[dict, ...]) -> dict:
    """refine's report of what was played: rollouts, candidates, the start's and the chosen candidate's outcome
    (and in the variant worlds), the bounds, every evaluation's score and the wall time (s)."""
    out = {"rollouts": run.played() * len(run.worlds), "candidates": run.played(),
           "refused": len(run.log) - run.played(), "start": start.to_dict(),
           "result": chosen["outcome"].to_dict(), "result_score": chosen["score"],
           "meets_bounds": bool(chosen["ok"]), "wall_s": time.perf_counter() - run.t0,
           "bounds": {"rotation_rad": run.max_rotation, "heading_deg": HEADING_BOUND_DEG,
                      "tilt_deg": TILT_BOUND_DEG, "lifted_loaded_share": 0.0},
           "scores": [e.get("score") for e in run.log]}
    if variants:
        out.update(variants=[dict(v) for v in variants], start_variants=[u.to_dict() for u in start_variants],
                   result_variants=[u.to_dict() for u in chosen["variants"]])
    return out


class _Refinement:
    """One refine() run's state: the start vector, the worlds, the candidates' limits and margin, the log of
    evaluations and the best candidates so far (by score; and among those meeting every bound)."""

    def __init__(self, robot: RobotModel, gait: Gait, heading: float, max_rotation: float, stable: float | None,
                 evaluations: int, harmonics: int, cycles: int, period_s: float, switch_s: float, dt: float,
                 variants: tuple[dict, ...], cancel, stop_when_met: bool) -> None:
        self.t0 = time.perf_counter()
        self.robot, self.gait, self.heading = robot, gait, heading
        self.max_rotation, self.stable, self.evaluations = max_rotation, stable, evaluations
        self.cycles, self.period_s, self.switch_s, self.dt = cycles, period_s, switch_s, dt
        self.cancel, self.stop_when_met = cancel, stop_when_met
        self.labels = robot_labels(robot, gait)
        self.worlds = [robot] + [dataclasses.replace(robot, physics=dataclasses.replace(robot.physics, **v))
                                 for v in variants]
        n_h = max(len(gait.path.coefficients()[0]), harmonics)
        self.x0 = path_search.path_vector(gait.path, n_h)
        self.d = 2 + 4 * harmonics
        self.log: list[dict] = []
        self.best: dict = {"score": -math.inf, "x": self.x0, "outcome": None, "variants": [], "ok": False}
        self.best_ok: dict = {"score": -math.inf, "x": None, "outcome": None, "variants": [], "ok": False}
        self.met: list[int] = []  # evaluations inside the bounds with the margins of stop_when_met
        # the start sits on its margin (the planner's optimum): the candidates may give MARGIN_GIVE of it
        self.floor = min(self.margin_short(self.x0), 0.0) - (0.0 if stable is None else MARGIN_GIVE * stable)

    def limited(self, z: np.ndarray) -> np.ndarray:
        """The start plus offsets z, scaled about its centre inside the joint and speed limits."""
        x = self.x0.copy()
        x[:self.d] += z
        s, _ = boundary_scale(self.robot, path_search.vector_path(x, self.gait.samples), self.period_s,
                              limit_margin_deg=REFINE_LIMIT_MARGIN_DEG)
        return path_search.scaled(x, s * (1 - 1e-9)) if s < 1 else x

    def margin_short(self, x: np.ndarray) -> float:
        """How far (m) the closest stance is inside its polygon's margin `stable` (negative: short of it)."""
        if self.stable is None:
            return 0.0
        path = path_search.vector_path(x, self.gait.samples)
        return float(stance_margins(self.robot, [path], self.labels).min()) - self.stable

    def candidate(self, z: np.ndarray) -> np.ndarray | None:
        """limited(t z) for the largest t of 1, 1/2, ... 1/2^MARGIN_HALVINGS whose stances keep the margin."""
        for k in range(MARGIN_HALVINGS + 1):
            x = self.limited(z / 2**k)
            if self.margin_short(x) >= self.floor - 1e-9:
                return x
        return None

    def evaluate(self, z: np.ndarray) -> float:
        """Play candidate z in every world; its score (its worst), logged; the bests updated."""
        check_cancel(self.cancel)
        x = self.candidate(np.asarray(z, float))
        if x is None:
            self.log.append({"evaluation": len(self.log), "refused": "stance margin"})
            return REFUSED
        path = path_search.vector_path(x, self.gait.samples)
        outs = []
        for w in self.worlds:
            check_cancel(self.cancel)
            outs.append(outcome(play(w, with_path(self.gait, path), self.cycles, self.period_s, self.switch_s,
                                     self.dt), self.heading))
        v = min(score(o, self.max_rotation) for o in outs)
        o, others = outs[0], outs[1:]
        ok = all(u.meets(self.max_rotation) for u in outs)
        self.log.append({"evaluation": len(self.log), "score": v, **o.to_dict()})
        if v > self.best["score"]:
            self.best.update(score=v, x=x, outcome=o, variants=others, ok=ok)
        if ok and v > self.best_ok["score"]:
            self.best_ok.update(x=x, outcome=o, score=v, variants=others, ok=ok)
        if ok and all(u.meets(ROTATION_SHARE * self.max_rotation) and abs(u.heading_error_deg) <= HEADING_GOAL_DEG
                      for u in outs):
            self.met.append(len(self.log) - 1)
        return v

    def played(self) -> int:
        """Candidates played (refused ones are not)."""
        return sum(1 for e in self.log if "score" in e)

    def done(self) -> bool:
        if self.played() >= self.evaluations or len(self.log) >= REFUSAL_CAP * self.evaluations:
            return True  # refusals cost no rollout: capped
        return self.stop_when_met and bool(self.met)

    def chosen(self) -> dict:
        """The best candidate meeting every bound, else the best by the score."""
        return self.best_ok if self.best_ok["x"] is not None else self.best


REFINE_MODES = ("mujoco", "mujoco-robust")  # `plan --refine`: the robot's world, or its worst with robust_variants


def refine_result(planner, request: PlanRequest, result: PlanResult, mode: str = "mujoco",
                  evaluations: int | None = None, progress=True, cancel=None) -> PlanResult:
    """`plan --refine MODE`: a true-model plan's path tuned on MuJoCo rollouts (`refine`), its stances kept.

    The bounds are the request's (max_rotation, else DEFAULT_MAX_ROTATION; the stable margin) at its timing;
    "mujoco-robust" scores every candidate over robust_variants too. The refined plan is re-simulated on the
    true model (TrueModelPlanner.on_path); its gait carries the refinement's report in
    notes.true_model.mujoco_refine (and the search's, path_search, when there was one). It is not stored in
    the gait library (the plan it starts from is). PlanningError for what cannot be refined."""
    if mode not in REFINE_MODES:
        raise PlanningError(f"refine: expected one of {', '.join(REFINE_MODES)}, got {mode!r}")
    gait = result.gait
    tm = gait.notes.get("true_model") if isinstance(gait.notes, dict) else None
    if gait.field_model != "true" or not isinstance(tm, dict) or result.partner is not None:
        raise PlanningError("refine: the MuJoCo refinement tunes true-model plans (--model true), not the fast "
                            "models' gaits or pairs")
    heading = requested_heading(gait.direction)
    if heading is None:
        raise PlanningError("refine: the MuJoCo refinement is for travel directions (forward, lateral, a heading)")
    robot = planner.robot
    stable = request.stable_margin if request.stable else None
    bound = request.max_rotation if request.max_rotation is not None else DEFAULT_MAX_ROTATION
    t0 = time.perf_counter()
    try:
        refined, report = refine(robot, gait, heading, max_rotation=bound, stable=stable,
                                 evaluations=DEFAULT_EVALUATIONS if evaluations is None else evaluations,
                                 period_s=request.cycle_period_s, switch_s=request.switch_duration_s,
                                 dt=request.trajectory_dt,
                                 variants=robust_variants(robot) if mode == "mujoco-robust" else (),
                                 progress=progress, cancel=cancel)
    except ValueError as exc:
        raise PlanningError(f"refine: {exc}") from None
    info = {"stable_margin_m": stable, "objective": request.objective, "refine_mode": mode, "mujoco_refine": report}
    out = rebuild(planner, request, result, refined, info)
    out.gait.solve_time_s = gait.solve_time_s + time.perf_counter() - t0
    return out


def rebuild(planner, request: PlanRequest, result: PlanResult, refined: Gait, info: dict) -> PlanResult:
    """A refined gait (refine's: the stances of `result.gait` on a new path) as a plan on the model of `result`:
    the true model re-simulates it (TrueModelPlanner.on_path; `info` and the search's report, path_search, go
    into notes.true_model), a fast model predicts it from its displacement table on the new path (`info` into
    the notes). PlanningError when a fast model's atlas does not cover the new path."""
    gait = result.gait
    robot = planner.robot
    labels = robot_labels(robot, refined)
    if gait.field_model == "true":
        tm = gait.notes.get("true_model") or {}
        tp = planner.true_model()
        plan = tp.on_path(labels, refined.path, gait.direction, request.contact_switches, tm.get("rotation_bound"),
                          tm.get("loads", "equal"), request.cycle_period_s, request.switch_duration_s,
                          info={**info, **({"path_search": tm["path_search"]} if "path_search" in tm else {})})
        return PlanResult(request, plan_gait(tp, plan, request.objective, f"{gait.solver}+mujoco", gait.solve_time_s))
    why = path_outside_grid(planner.atlas, refined.path)
    if why:
        raise PlanningError(f"refine: {why}")
    disp = planner.displacements(refined.path, gait.field_model)
    g = gains_table(disp, direction_weights(request.direction))
    objective = float(g[labels, np.arange(len(labels))].sum())
    out = make_gait(robot, gait.direction, gait.field_model, refined.path, disp, labels, objective,
                    f"{gait.solver}+mujoco", gait.solve_time_s, gait.switch_penalty)
    out.notes = {**gait.notes, **info}
    if request.report_true_model:
        planner.report_true_model(out, refined.path, labels)
    return PlanResult(request, out)

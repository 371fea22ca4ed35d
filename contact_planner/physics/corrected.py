"""A gait's path re-optimised on the quasi-static model corrected by MuJoCo: modifier adaptation.

The quasi-static true model and the MuJoCo world disagree on a fast free path mostly by an offset that
changes slowly with the path: the default lateral search's plans turn 0.02 rad per cycle in the model and
-0.10 in MuJoCo, and go 11.6 deg off course there. `correct` closes that gap with the model's gradients
and a handful of rollouts, with the gait's stances (labels) kept:

1. play the path `cycles` times from rest in MuJoCo (refine.play, the same set-points as `plan --verify
   mujoco`) and take the mean cycle m (m, m, rad; start frame) beside the model's cycle q of the path
   (path_elements.labelled_cycles on `steps` steps per segment, the gait's load model);
2. maximise the travel along the request of the corrected model, q(x) + (m - q) at the played path, with
   path_refine.refine_labelled: its joint-limit and servo-speed constraints, the stance margin `stable`,
   the heading within its 1.9 deg and |rotation| within ROTATION_TARGET_SHARE of the bound, all on the
   corrected cycle and none relaxed to the start (`relax=False`), for at most `evaluations` evaluations;
3. step STEP of the way from the played path to the optimum (the offset is measured at the played path
   only: a full step overshoots, the rotation swinging from -0.10 to +0.12 rad per cycle) and play again.

Returned is the best played path by refine.score among those meeting every bound (refine.Outcome.meets),
else the best by the score (the start included, so never worse than it by the score). Every rollout and
SLSQP run is deterministic, so the same start and budgets give the same gait on an idle or a loaded machine.
One iteration costs a rollout (about 0.75 s of one idle core) and the SLSQP run (15 evaluations: about 6 s).

Measured 2026-12-25 (hexapod lateral K 6, the default search's runner-up that MuJoCo ranks first: 0.428
BL per cycle, -0.098 rad, -11.6 deg): 0.481 / +0.003 rad / +4.0 deg after one iteration, 0.502 after 3, 0.507
/ -0.011 rad / -1.7 deg after 6 (49 s); a full step (1.0) stalled at 0.488 / +0.068 rad, and constraints relaxed
to the start (refine_labelled's default) never left the start's -11.6 deg. From the search's own plan (0.278,
-27.6 deg) 6 iterations gave 0.383 inside the bounds.
"""

from __future__ import annotations

import math
import time

import numpy as np

from contact_planner.core.gait import Gait, robot_labels
from contact_planner.core.robot import RobotModel
from contact_planner.model import path_elements
from contact_planner.physics import refine as refmod
from contact_planner.planning import path_refine, path_search
from contact_planner.planning.request import check_cancel

ITERATIONS = 6  # rollouts a correction plays (the last one is only judged)
EVALUATIONS = 15  # refine_labelled evaluations between two rollouts
STEP = 0.5  # share of the way to the corrected model's optimum taken per iteration
ROTATION_TARGET_SHARE = 0.6  # |rotation| of the corrected model within this share of the bound (0.03 of 0.05 rad)
STEPS = 2  # steps per segment of the model's cycles (as path_refine.refine's SLSQP)
HARMONICS = 8  # Fourier harmonics of the corrected path (path_refine.REFINE_HARMONICS)


def correct(robot: RobotModel, gait: Gait, heading: float, *, max_rotation: float = 0.05,
            stable: float | None = None, loads: str = "static", iterations: int = ITERATIONS,
            evaluations: int = EVALUATIONS, step: float = STEP, cycles: int = refmod.REFINE_CYCLES,
            period_s: float = 4.0, switch_s: float = 0.4, dt: float = 0.02, progress=True,
            cancel=None) -> tuple[Gait, dict]:
    """The gait's path corrected by MuJoCo (module doc): (best gait, report).

    heading: requested travel (rad, body frame); max_rotation: the rotation bound (rad per cycle); stable: the
    stances' margin (m; None: none); loads: the model's load sharing ("static", "equal"); iterations: rollouts
    (>= 1); evaluations: SLSQP evaluations between rollouts. The report lists every iteration's MuJoCo outcome,
    the model's cycle and the offset (BL, BL, rad), with the chosen iteration and whether it meets the bounds.
    cancel: a threading.Event checked between rollouts and in SLSQP (request.PlanningCancelled once set)."""
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ValueError(f"the MuJoCo correction needs at least one iteration, got {iterations!r}")
    if not (math.isfinite(max_rotation) and max_rotation > 0):
        raise ValueError(f"max_rotation must be a positive number of radians, got {max_rotation}")
    t0 = time.perf_counter()
    labels = np.asarray(robot_labels(robot, gait), int)
    bl = robot.body_length
    x = path_search.path_vector(gait.path, max(HARMONICS, len(gait.path.coefficients()[0])))
    log: list[dict] = []
    played: list[tuple[float, bool, np.ndarray]] = []  # (score, meets, x) per iteration
    for k in range(iterations):
        check_cancel(cancel)
        path = path_search.vector_path(x, gait.samples)
        run = refmod.play(robot, refmod.with_path(gait, path), cycles, period_s, switch_s, dt)
        o = refmod.outcome(run, heading)
        m = np.array([run.per_cycle.dx_bl * bl, run.per_cycle.dy_bl * bl, run.per_cycle.dtheta_rad])
        q = path_elements.labelled_cycles(robot, [path], robot.patterns, labels, STEPS, loads)[0]
        s = refmod.score(o, max_rotation)
        played.append((s, o.meets(max_rotation), x))
        entry = {"iteration": k, "mujoco": o.to_dict(), "score": s,
                 "model_bl": [q[0] / bl, q[1] / bl, float(q[2])],
                 "offset_bl": [(m[0] - q[0]) / bl, (m[1] - q[1]) / bl, float(m[2] - q[2])]}
        log.append(entry)
        path_search.say(progress, f"[mujoco correction] iteration {k}: {o.along_bl:.3f} BL/cycle, rotation "
                        f"{o.rotation_rad:+.3f} rad, heading {o.heading_error_deg:+.1f} deg"
                        f"{' (meets the bounds)' if played[-1][1] else ''}, {time.perf_counter() - t0:.0f} s")
        if k + 1 == iterations:
            break
        xn, info = path_refine.refine_labelled(
            robot, labels, x, heading, bias=m - q, relax=False, max_rotation=ROTATION_TARGET_SHARE * max_rotation,
            stable=stable, loads=loads, period_s=period_s, steps=STEPS, max_evaluations=evaluations, cancel=cancel)
        entry["slsqp"] = {"evaluations": info["evaluations"], "outcome": info["slsqp"],
                          **({"note": "no point meets the corrected constraints: stopped"} if xn is None else {})}
        if xn is None:
            break
        x = _step(robot, labels, x, xn, step, stable)
    k_best = _chosen(played)
    out = refmod.with_path(gait, path_search.vector_path(played[k_best][2], gait.samples))
    report = {"engine": "mujoco", "method": "modifier adaptation", "iterations": iterations,
              "evaluations_per_iteration": evaluations, "step": step, "rollouts": len(played),
              "rotation_target_rad": ROTATION_TARGET_SHARE * max_rotation, "loads": loads,
              "chosen": k_best, "start": log[0]["mujoco"], "result": log[k_best]["mujoco"],
              "meets_bounds": bool(played[k_best][1]), "log": log, "wall_s": time.perf_counter() - t0}
    return out, report


def _step(robot: RobotModel, labels: np.ndarray, x: np.ndarray, xn: np.ndarray, step: float,
          stable: float | None) -> np.ndarray:
    """`step` of the way from x to xn, or xn itself where that point leaves the stance margin (the margin is
    not convex in the path; both ends keep it, and the joint limits are linear)."""
    y = x + step * (xn - x)
    if stable is not None:
        paths = [path_search.vector_path(y, len(labels))]
        if path_refine.stance_margins(robot, paths, labels).min() < stable:
            return xn
    return y


def _chosen(played: list[tuple[float, bool, np.ndarray]]) -> int:
    """The best iteration by the score among those meeting every bound, else the best by the score."""
    ok = [k for k, p in enumerate(played) if p[1]]
    pool = ok or list(range(len(played)))
    return max(pool, key=lambda k: played[k][0])

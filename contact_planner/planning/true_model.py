"""Planning on the true model: segment table -> SE(2) DP -> re-simulated gait, rotation and direction checked.

`TrueModelPlanner` keeps one robot's segment tables (per path, steps, load
model) and plans a gait on a fixed closed shape path:
1. T = path_elements.segment_table (the simulator core, all patterns x segments);
2. the exact-K-switch DP on the composed displacement (solvers.se2_dp, exact
   ring closure), patterns
   masked per segment by the `stable` margin (loads.stable_mask);
3. the chosen labelling re-simulated with step refinement (path_elements.simulate_labels):
   if the simulated |rotation| exceeds the bound (the table's step size), the
   DP bound is tightened by the excess and the DP re-run;
4. the direction of travel per cycle (start frame) is compared with the
   request; if it misses by more than `direction_tol_deg`, the DP is re-aimed
   (the objective direction rotated against the miss, a few secant steps),
   (secant steps on the miss); if that fails, the cycle's start phase is
   moved (the same closed gait started at another sample: its per-cycle
   displacement in the new start frame turns with the heading reached
   there), keeping the fastest start within tolerance; the response says
   by how much it still misses;
5. the chosen gait's stances checked for flat valleys of the Coulomb balance (indeterminate.py): cells
   whose valley is wider than its bounds are forbidden and the DP re-run (`determinate`, the default).
Units: BL per cycle for displacements, rad for rotation, degrees for headings.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from contact_planner.core import cache, se2
from contact_planner.core.direction import direction_weights, requested_heading
from contact_planner.core.path import ShapePath, as_path
from contact_planner.core.ring import arcs_of, switches_of
from contact_planner.core.robot import RobotModel
from contact_planner.model import indeterminate as ind
from contact_planner.model import loads as loadmod
from contact_planner.model import path_elements
from contact_planner.model.rft import DELTA, EPS_SCHEDULE
from contact_planner.planning.request import check_cancel
from contact_planner.solvers import se2_dp


@dataclass
class TrueModelPlan:
    """A gait planned on the true model: labels index robot.patterns, per segment of `path`."""

    labels: np.ndarray
    path: Any  # a path.ShapePath (or any core.path.PathLike the caller planned on)
    direction: str
    switches: int
    value_bl: float  # the DP's value: composed table displacement along the requested direction
    simulated: dict  # dx_bl, dy_bl, dtheta_rad of one simulated cycle (start frame), steps, convergence
    along_bl: float  # simulated displacement along the requested direction
    per_second_bl: float
    travel_heading_deg: float
    direction_error_deg: float
    direction_note: str
    rotation_bound: float | None
    stability: dict
    timings: dict
    front_bl: list
    info: dict = field(default_factory=dict)

    def to_dict(self, robot: RobotModel) -> dict:
        arcs = [{"start_sample": s, "samples": c, "stance_legs": robot.pattern_names(p)}
                for s, c, p in arcs_of(self.labels)]
        return {"model": "true", "direction": self.direction, "switches": len(switches_of(self.labels)),
                "switch_indices": switches_of(self.labels), "arcs": arcs, "labels": self.labels.tolist(),
                "value_bl": self.value_bl, "simulated": self.simulated, "along_bl": self.along_bl,
                "per_second_bl": self.per_second_bl, "travel_heading_deg": self.travel_heading_deg,
                "direction_error_deg": self.direction_error_deg, "direction_note": self.direction_note,
                "rotation_bound": self.rotation_bound, "stability": self.stability, "timings": self.timings,
                "front_bl": self.front_bl, **self.info}


AVOID_ATTEMPTS = 4  # DP re-runs that forbid the indeterminate cells of the gait found (TrueModelPlanner.plan)


def rft_schedule() -> tuple[float, ...]:
    return (*EPS_SCHEDULE, DELTA)


def _check_plan_args(switches, max_rotation) -> None:
    """ValueError for a switch count or rotation bound no plan can have."""
    if isinstance(switches, bool) or not isinstance(switches, (int, np.integer)) or switches < 0:
        raise ValueError(f"switches must be a non-negative integer, got {switches!r}")
    if switches == 1:
        raise ValueError("a closed gait cycle cannot have exactly one contact switch (use 0 or >= 2)")
    if max_rotation is not None and not (math.isfinite(max_rotation) and max_rotation > 0):
        raise ValueError(f"max_rotation must be a positive number of radians, got {max_rotation}")


def _travel(sim: dict, phi_req: float | None, err: float, direction_tol_deg: float, aims: int,
            switches: int) -> tuple[float, float, str]:
    """(travel along the request in BL (a turn: its rotation, rad), travel heading in deg, note) of a plan."""
    if phi_req is None:
        return float(sim["dtheta_rad"]), float("nan"), "turning: no travel direction"
    d = np.array([sim["dx_bl"], sim["dy_bl"]])
    along = float(d @ [math.cos(phi_req), math.sin(phi_req)])
    heading = math.degrees(math.atan2(d[1], d[0]))
    if abs(err) <= direction_tol_deg:
        return along, heading, f"travels within {abs(err):.2f} deg of the request"
    return along, heading, (f"misses the requested direction by {err:+.1f} deg after {aims} aims: the best "
                            f"gaits on this path with at most {switches} switches drift sideways (re-aiming "
                            f"the objective trades the miss for speed); try more switches or another path")


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class TrueModelPlanner:
    """Plans on the full quasi-static model for one robot; segment tables are computed once per path."""

    def __init__(self, robot: RobotModel, steps: int = 8):
        self.robot = robot
        self.steps = int(steps)
        self._tables: dict = {}

    def table(self, path, loads: str = "equal") -> tuple[np.ndarray, float]:
        p = as_path(path)
        key = (self._path_key(p), self.steps, loads)
        if key not in self._tables:
            t0 = time.perf_counter()
            self._tables[key] = (self._cached_table(p, loads), time.perf_counter() - t0)
        return self._tables[key]

    def _cached_table(self, p, loads: str) -> np.ndarray:
        """The segment table from the disk cache (cache.cache_dir()/segments), computed and stored if absent."""
        payload = {"robot": self.robot.cache_key(), "path": self._path_key(p).hex(), "steps": self.steps,
                   "loads": loads, "eps": list(rft_schedule()), "tipping_share": loadmod.TIPPING_SHARE, "version": 3}
        f = cache.cache_file(cache.cache_dir() / "segments", ("segments", self.robot.name), cache.key(payload),
                             ".npy")
        return cache.stored_array(f, (len(self.robot.patterns), p.samples, 3),
                                  lambda: path_elements.segment_table(self.robot, p, steps=self.steps, loads=loads))

    @staticmethod
    def _path_key(p) -> bytes:
        tau = 2 * np.pi * (np.arange(p.samples) + 0.37) / p.samples  # off-sample points tell paths apart
        return np.concatenate([p.shapes(tau).ravel(), [p.samples]]).tobytes()

    def plan(self, path, direction: str = "lateral", switches: int = 6, max_rotation: float | None = 0.05,
             stable: float | None = None, loads: str = "equal", objective: str = "per-cycle",
             period_s: float = 4.0, switch_s: float = 0.4, closure: str = "exact",
             direction_tol_deg: float = 2.0, aim_iterations: int = 6, tighten_attempts: int = 4,
             cancel: threading.Event | None = None, determinate: bool = True,
             avoid_attempts: int = AVOID_ATTEMPTS) -> TrueModelPlan:
        """Best gait with at most `switches` switches on `path` (see the module doc).

        determinate: the chosen gait's stances are checked for flat valleys of the Coulomb balance
        (indeterminate.label_valleys); a (pattern, segment) cell whose valley is wider than the
        indeterminate module's bounds is forbidden and the DP re-run, up to `avoid_attempts` times; the
        plan's info["indeterminate"] reports the cells avoided and any left (the gait's values there are
        the solver tie-break's, not the physics').
        cancel: checked between the steps (table, every DP and re-simulation): once set,
        request.PlanningCancelled is raised."""
        p = as_path(path)
        forbid = np.zeros((len(self.robot.patterns), p.samples), bool)
        avoided: list[list[int]] = []
        attempt = 0
        while True:
            plan = self._plan_once(p, direction, switches, max_rotation, stable, loads, objective, period_s,
                                   switch_s, closure, direction_tol_deg, aim_iterations, tighten_attempts, cancel,
                                   forbid if forbid.any() else None)
            if not determinate:
                return plan
            spread = ind.label_valleys(self.robot, plan.path, plan.labels, loads)
            bad = ind.indeterminate_mask(spread)
            shift = int(plan.info.get("start_shift_samples", 0))
            report = {"cells_avoided": avoided, "attempts": attempt, "max_spread": spread.max(0).tolist(),
                      "left": [[int(plan.labels[j]), int((j + shift) % p.samples)] for j in np.flatnonzero(bad)],
                      "bounds": {"bl": ind.SPREAD_BL, "rad": ind.SPREAD_RAD}}
            if not bad.any() or attempt >= avoid_attempts:
                plan.info["indeterminate"] = report
                if bad.any():
                    plan.direction_note += (f"; {int(bad.sum())} segment(s) on an indeterminate stance (a flat valley "
                                            f"of the Coulomb balance, up to {spread[:, :2].max():.3f} BL): the "
                                            f"prediction there is the solver's tie-break")
                return plan
            for j in np.flatnonzero(bad):  # back to the cells of the unshifted path
                cell = [int(plan.labels[j]), int((j + shift) % p.samples)]
                forbid[cell[0], cell[1]] = True
                avoided.append(cell)
            attempt += 1

    def _plan_once(self, path, direction, switches, max_rotation, stable, loads, objective, period_s, switch_s,
                   closure, direction_tol_deg, aim_iterations, tighten_attempts, cancel, forbid) -> TrueModelPlan:
        """One plan (module doc steps 1-4) with the (N, M) cells of `forbid` (or None) left out."""
        _check_plan_args(switches, max_rotation)
        check_cancel(cancel)
        p = as_path(path)
        t_tab, t_table = self.table(p, loads)
        check_cancel(cancel)
        allowed = self._allowed_cells(p, stable, forbid)
        phi_req = requested_heading(direction)
        bl = self.robot.body_length
        t0 = time.perf_counter()
        history: list[dict] = []
        candidates: list[np.ndarray] = []
        sol, sim, used_bound, err = self._aim(
            lambda aim, first: self._solve_checked(t_tab, p, direction if aim is None else aim, switches,
                                                   max_rotation, allowed, objective, period_s, switch_s,
                                                   closure if first or closure != "hybrid" else "label",
                                                   loads, tighten_attempts, cancel),
            phi_req, aim_iterations, direction_tol_deg, history, candidates)
        labels = np.asarray(sol.labels, int)
        shift = 0
        if phi_req is not None:  # the start phase is free: the fastest start within tolerance (or the nearest)
            p, labels, sim, err, t_tab, shift = self._best_start_phase(
                p, labels, sim, err, t_tab, candidates, phi_req, direction_tol_deg, max_rotation, loads)
        t_dp = time.perf_counter() - t0
        k = len(switches_of(labels))
        along, heading, note = _travel(sim, phi_req, err, direction_tol_deg, len(history), switches)
        stab = loadmod.gait_stability(self.robot, p, self.robot.patterns[labels])
        value_dir = float(se2_dp.compose_value(t_tab, labels, direction_weights(direction))[0]) / bl \
            if phi_req is not None else float(se2.compose_labels(t_tab, labels)[2])
        return TrueModelPlan(
            labels=labels, path=p, direction=str(direction), switches=int(switches), value_bl=value_dir,
            simulated=sim, along_bl=along, per_second_bl=along / (period_s + k * switch_s),
            travel_heading_deg=heading, direction_error_deg=float(err), direction_note=note,
            rotation_bound=max_rotation, stability=stab,
            timings={"table_s": t_table, "dp_and_checks_s": t_dp},
            front_bl=[e / bl for e in sol.info.get("front_m", [])],
            info={"dp_bound_used": used_bound, "aims": history, "start_shift_samples": shift,
                  "loads": loads, "stable_margin_m": stable,
                  "closure": closure, "objective": objective, "table_steps": self.steps},
        )

    @staticmethod
    def _aim(solve, phi_req: float | None, aim_iterations: int, direction_tol_deg: float, history: list[dict],
             candidates: list[np.ndarray]) -> tuple:
        """The DP aimed at a travel heading phi_req (rad; None: a turn, solved once): solve(aim, first) ->
        (solution, simulated cycle, bound used) at aim headings moved by secant steps (_next_aim) until the
        simulated travel is within direction_tol_deg of phi_req or aim_iterations more solves are spent. Each
        aim's line goes to `history`, its labels to `candidates`. Returns (solution, simulated, bound used,
        heading error in degrees) of the best: on course and fastest along phi_req, else the nearest heading."""
        aim = phi_req
        best: tuple | None = None  # (score, sol, sim, used bound, heading error)
        for it in range(aim_iterations + 1 if phi_req is not None else 1):
            sol, sim, used_bound = solve(aim, it == 0)
            if phi_req is None or aim is None:
                return sol, sim, used_bound, 0.0
            d = np.array([sim["dx_bl"], sim["dy_bl"]])
            err = math.degrees(_wrap(math.atan2(d[1], d[0]) - phi_req))
            along = float(d @ [math.cos(phi_req), math.sin(phi_req)])
            history.append({"aim_deg": math.degrees(aim), "error_deg": err, "along_bl": along})
            ok = abs(err) <= direction_tol_deg
            score = (ok, along if ok else -abs(err))
            if best is None or score > best[0]:
                best = (score, sol, sim, used_bound, err)
            candidates.append(sol.labels)
            if ok:
                break
            aim = _next_aim(history, aim, err)
        assert best is not None  # the loop runs at least once
        return best[1:]

    def _allowed_cells(self, p, stable, forbid) -> np.ndarray | None:
        """The (N, M) pattern x segment cells the DP may use: statically stable by `stable` (m; None: all) and
        not in `forbid`; None when every cell is; ValueError naming a segment left without any."""
        allowed = None
        if stable is not None:
            allowed = loadmod.stable_mask(self.robot, p, float(stable))
            if not allowed.any(0).all():
                j = int(np.flatnonzero(~allowed.any(0))[0])
                raise ValueError(f"no pattern is statically stable with margin {stable} m on segment {j}")
        if forbid is not None:
            allowed = ~forbid if allowed is None else allowed & ~forbid
            if not allowed.any(0).all():
                j = int(np.flatnonzero(~allowed.any(0))[0])
                raise ValueError(f"no stable, determinate pattern is left on segment {j}")
        return allowed

    def _best_start_phase(self, p, labels, sim, err, t_tab, candidates, phi_req, direction_tol_deg, max_rotation,
                          loads):
        """The start phase is free: the fastest start within the heading tolerance (or the nearest heading),
        re-simulated and kept only if it is better and within the rotation bound; (path, labels, simulation,
        heading error in deg, table, shift in samples; 0 when the start stays)."""
        bl = self.robot.body_length
        shift, lab2 = _best_start(t_tab, candidates, phi_req, direction_tol_deg, max_rotation)
        c_req = np.array([math.cos(phi_req), math.sin(phi_req)])
        shifted = t_tab[lab2, (np.arange(len(lab2)) + shift) % len(lab2)]
        gain = float(se2.compose_along(shifted, axis=0)[:2] @ c_req
                     - se2.compose_labels(t_tab, labels)[:2] @ c_req) / bl
        if not (shift and (abs(err) > direction_tol_deg or gain > 1e-4)):
            return p, labels, sim, err, t_tab, 0
        p2 = shifted_path(p, shift)
        sim2 = path_elements.simulate_labels(self.robot, p2, self.robot.patterns, lab2, loads=loads)
        d2 = np.array([sim2["dx_bl"], sim2["dy_bl"]])
        err2 = math.degrees(_wrap(math.atan2(d2[1], d2[0]) - phi_req))
        along_now = float(np.array([sim["dx_bl"], sim["dy_bl"]]) @ c_req)
        if abs(err) <= direction_tol_deg:
            better = abs(err2) <= direction_tol_deg and float(d2 @ c_req) > along_now
        else:
            better = abs(err2) < abs(err)
        if better and (max_rotation is None or abs(sim2["dtheta_rad"]) <= max_rotation):
            return p2, lab2, sim2, err2, np.roll(t_tab, -shift, axis=1), shift
        return p, labels, sim, err, t_tab, 0

    def on_path(self, labels: np.ndarray, path, direction: str, switches: int, rotation_bound: float | None,
                loads: str = "equal", period_s: float = 4.0, switch_s: float = 0.4,
                info: dict | None = None) -> TrueModelPlan:
        """A labelling (indices into robot.patterns, per segment) kept on a path of its samples, as a plan: a
        path refined elsewhere (physics.refine) with its stances, re-simulated (path_elements.simulate_labels),
        its direction and stability measured again, no new DP. `info`: the plan's info (a refinement's report)."""
        p = as_path(path)
        lab = np.asarray(labels, int)
        if p.samples != len(lab):
            raise ValueError(f"a path of {p.samples} samples for {len(lab)} labels")
        t_tab, t_table = self.table(p, loads)
        t0 = time.perf_counter()
        sim = path_elements.simulate_labels(self.robot, p, self.robot.patterns, lab, loads=loads)
        phi_req = requested_heading(direction)
        d = np.array([sim["dx_bl"], sim["dy_bl"]])
        if phi_req is None:
            along, heading, err, note = float(sim["dtheta_rad"]), float("nan"), 0.0, "turning: no travel direction"
            value = float(se2.compose_labels(t_tab, lab)[2])
        else:
            along = float(d @ [math.cos(phi_req), math.sin(phi_req)])
            heading = math.degrees(math.atan2(d[1], d[0]))
            err = math.degrees(_wrap(math.atan2(d[1], d[0]) - phi_req))
            note = f"travels {abs(err):.2f} deg off the request in the quasi-static model (a path refined elsewhere)"
            value = float(se2_dp.compose_value(t_tab, lab, direction_weights(direction))[0]) / self.robot.body_length
        k = len(switches_of(lab))
        return TrueModelPlan(
            labels=lab, path=p, direction=str(direction), switches=int(switches), value_bl=value, simulated=sim,
            along_bl=along, per_second_bl=along / (period_s + k * switch_s), travel_heading_deg=heading,
            direction_error_deg=float(err), direction_note=note, rotation_bound=rotation_bound,
            stability=loadmod.gait_stability(self.robot, p, self.robot.patterns[lab]),
            timings={"table_s": t_table, "dp_and_checks_s": time.perf_counter() - t0}, front_bl=[],
            info={"loads": loads, **(info or {})})

    def _solve_checked(self, table, path, aim, switches, bound, allowed, objective, period_s, switch_s,
                       closure, loads, attempts, cancel=None):
        """DP, then the exact re-simulation; tighten the bound while the simulated rotation breaks it."""
        used = bound
        direction = aim if isinstance(aim, str) else np.array([math.cos(aim), math.sin(aim), 0.0])
        for _ in range(max(1, attempts)):
            check_cancel(cancel)
            sol = _solve(table, direction, switches, used, allowed, objective, period_s, switch_s, closure)
            sim = path_elements.simulate_labels(self.robot, path, self.robot.patterns, sol.labels, loads=loads)
            if bound is None or abs(sim["dtheta_rad"]) <= bound:
                return sol, sim, used
            used = used - (abs(sim["dtheta_rad"]) - bound) - 1e-4
            if used <= 0:
                break
        raise ValueError(f"no gait keeps the simulated rotation within {bound} rad on this path "
                         f"(last: {sim['dtheta_rad']:+.4f} rad)")


def shifted_path(path, shift: int):
    """The same closed path started `shift` samples later: r'(tau) = r(tau + 2 pi shift / M), a Fourier ShapePath."""
    m = path.samples
    phi = 2 * np.pi * shift / m
    cs, sn = path.coefficients()
    h = np.arange(1, len(cs) + 1)[:, None]
    c2 = cs * np.cos(h * phi) + sn * np.sin(h * phi)
    s2 = sn * np.cos(h * phi) - cs * np.sin(h * phi)
    return ShapePath.fourier(np.stack([c2[:, 0], s2[:, 0], c2[:, 1], s2[:, 1]], -1), m, path.centre)


def _best_start(table, candidates, phi_req, tol_deg, bound):
    """(shift, labels) of the fastest (candidate, start sample) within tol_deg of the request (table values)."""
    m = table.shape[1]
    c = np.array([math.cos(phi_req), math.sin(phi_req)])
    best, best_key = (0, np.asarray(candidates[-1])), None
    for lab in candidates:
        lab = np.asarray(lab, int)
        for j in range(m):
            idx = (np.arange(m) + j) % m
            end = se2.compose_along(table[lab[idx], idx], axis=0)
            if bound is not None and abs(end[2]) > bound:
                continue
            err = abs(math.degrees(_wrap(math.atan2(end[1], end[0]) - phi_req)))
            key = (err <= tol_deg, float(end[:2] @ c) if err <= tol_deg else -err)
            if best_key is None or key > best_key:
                best_key, best = key, (j, lab[idx])
    return best


def _next_aim(history: list, aim: float, err: float) -> float:
    """Secant step on the direction miss over the aim (deg), the first step straight against the miss."""
    if len(history) >= 2:
        a0, e0 = history[-2]["aim_deg"], history[-2]["error_deg"]
        a1, e1 = history[-1]["aim_deg"], history[-1]["error_deg"]
        if abs(e1 - e0) > 1e-9:
            step = -e1 * (a1 - a0) / (e1 - e0)
            return math.radians(a1 + float(np.clip(step, -30.0, 30.0)))
    return aim - math.radians(err)


def _solve(table, direction, switches, bound, allowed, objective, period_s, switch_s, closure):
    return se2_dp.solve(table, direction, switches, bound, allowed=allowed, objective=objective,
                        period_s=period_s, switch_s=switch_s, closure=closure)

"""Planning front end: robot -> atlas -> gains table -> solver -> gait (and partner).

`Planner` loads a robot's atlas once and serves `PlanRequest`s in milliseconds;
the CLI and the planner node only translate into a request and out of the result. Contact switches K per cycle:
K = 0 is one pattern all round, K = 1 cannot happen on a closed cycle, K >= 2
is the exact K-arc ground state (at most K switches: the optimum may merge
arcs that pick the same pattern, and then reports fewer).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from contact_planner.core import gait as gaitmod
from contact_planner.core import limits
from contact_planner.core.direction import direction_weights
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel, load_robot
from contact_planner.model.connection import Atlas, build_atlas
from contact_planner.model.loads import gait_stability, stable_mask
from contact_planner.model.path_elements import simulate_labels
from contact_planner.planning import true_dispatch
from contact_planner.planning.contact_noise import expected_displacement_table
from contact_planner.planning.gains import (
    cached_displacement_table,
    default_path,
    displacement_table,
    gains_table,
    path_outside_grid,
)
from contact_planner.planning.request import FAST_FIELD_MODELS, PlanningError, PlanRequest, check_cancel, check_work
from contact_planner.planning.result import PlanResult
from contact_planner.planning.true_model import TrueModelPlanner
from contact_planner.solvers import Constraints, constrained, potts, ring_dp
from contact_planner.solvers.chain_dp import lift_first_unsafe


def arcs_for_switches(k: int, samples: int) -> int:
    """Arcs of a K-switch cycle (K = 0: one arc); the request has checked K itself."""
    if k > samples:
        raise PlanningError(f"contact_switches: {k} switches need at least {k} samples on the path, have "
                            f"{samples}")
    return max(int(k), 1)



PAIR_TIE_RTOL = 1e-5  # a gait and its mirror image whose gains differ by at most this (relative) tie: rounding
# (the gains table's spline and atlas differ from exact symmetry by about 1e-6 relative)


class Planner:
    """Plans gaits for one robot; the atlas and gains tables are computed once."""

    def __init__(self, robot: RobotModel | str | Path, grid: int | None = None, atlas: Atlas | None = None):
        self.robot = robot if isinstance(robot, RobotModel) else load_robot(robot)
        self.atlas = atlas or build_atlas(self.robot, grid=grid)
        self._disp: dict[tuple[ShapePath, str, float], np.ndarray] = {}
        self.noise_info: dict[float, dict] = {}
        self._true_model: TrueModelPlanner | None = None

    def true_model(self) -> TrueModelPlanner:
        """The robot's true-model planner (made on first use; it keeps its segment tables)."""
        if self._true_model is None:
            self._true_model = TrueModelPlanner(self.robot)
        return self._true_model

    def warm_up(self) -> None:
        """The default path's displacement table now (the first plan of most requests needs it), loaded
        from beside the atlas cache when stored there (gains.cached_displacement_table).

        A default path the atlas cannot serve is left to the requests, which say why."""
        path = default_path(self.robot)
        key = (path, "potential", 0.0)
        if key not in self._disp:
            try:
                self._disp[key] = cached_displacement_table(self.atlas, path)
            except ValueError:
                pass

    def path(self, request: PlanRequest) -> ShapePath:
        """The request's shape path (default: the robot's circle), checked against the atlas and joint limits."""
        samples = request.samples if request.samples is not None else self.robot.gait_samples
        if not request.path.strip():
            path = default_path(self.robot, samples)
        else:
            path = ShapePath.from_spec(request.path, samples)
        joints = limits.joint_reach(self.robot, path)  # upper bound of |alpha_k|
        if np.any(joints > limits.joint_limit(self.robot) + 1e-9):
            raise PlanningError(f"path: {path.describe()} leaves the joint limits "
                                f"(+-{np.degrees(self.robot.joint_limit):.0f} deg)")
        if path_outside_grid(self.atlas, path):
            lim = np.array([self.atlas.ax1[-1], self.atlas.ax2[-1]])
            raise PlanningError(f"path: {path.describe()} leaves the atlas grid (+-{np.degrees(lim[0]):.0f}, "
                                f"+-{np.degrees(lim[1]):.0f} deg)")
        return path

    def has_displacements(self, path: ShapePath, field_model: str = "potential", contact_noise: float = 0.0) -> bool:
        """Whether the displacement table of this path (and model, contact noise) is in memory already."""
        return (path, field_model, float(contact_noise)) in self._disp

    def displacements(self, path: ShapePath, field_model: str = "potential",
                      contact_noise: float = 0.0) -> np.ndarray:
        """Displacement table (N, M, 3) on a path; expected values under contact noise."""
        if field_model not in FAST_FIELD_MODELS:
            raise PlanningError(f"field_model: {field_model!r} has no fast gains table (expected potential or line)")
        key = (path, field_model, float(contact_noise))
        if key not in self._disp:
            if contact_noise:
                disp, info = expected_displacement_table(self.robot, self.atlas, path, field_model, contact_noise)
                self.noise_info[float(contact_noise)] = info
            else:
                disp = displacement_table(self.atlas, path, field_model)
            self._disp[key] = disp
        return self._disp[key]

    def gains(self, request: PlanRequest, path: ShapePath | None = None) -> np.ndarray:
        """Gains table (N, M) of a request: the direction's weights . displacement table."""
        path = path or self.path(request)
        disp = self.displacements(path, request.field_model, request.contact_noise)
        return gains_table(disp, direction_weights(request.direction))

    def plan(self, request: PlanRequest, cancel: threading.Event | None = None, progress=True,
             on_best=None) -> PlanResult:
        """The best gait (and partner) for a request; PlanningError for what cannot be planned.

        cancel: set from another thread to stop the planning: `request.PlanningCancelled` is raised
        (nothing is returned, nothing stored in the gait library). The true-model and free-path
        planning check it between their steps (a path search at every candidate, well under a second
        on the hexapod); the fast planning before and after its displacement table and solve.
        progress (True: stderr, False, or a callable taking each line) and on_best(TrueModelPlan): a path
        search's progress and its better plans as they are found (true_dispatch.plan_request)."""
        check_cancel(cancel)
        samples = request.samples if request.samples is not None else self.robot.gait_samples
        check_work(request, len(self.robot.patterns), samples)  # before any table is computed
        if true_dispatch.needs_true_model(request):
            return true_dispatch.plan_request(self, request, cancel, progress, on_best)
        path = self.path(request)
        disp = self.displacements(path, request.field_model, request.contact_noise)
        check_cancel(cancel)
        g = gains_table(disp, direction_weights(request.direction))
        stable = self._stable_mask(request, path)
        if stable is not None:  # unstable (pattern, segment) cells get a gain no optimum takes while it can avoid it
            g = np.where(stable, g, -1e3 * (np.abs(g).sum() + 1.0))
        cons = self.constraints(request)
        t0 = time.perf_counter()
        if request.constrained:
            if cons is not None:
                raise PlanningError("max_rotation: drift bounds and pattern/transition constraints cannot be "
                                    "combined yet")
            sol = self._solve_constrained(request, g, disp, arcs_for_switches(request.contact_switches,
                                                                               path.samples))
        elif request.switch_penalty is not None:
            sol = potts.solve(g, request.switch_penalty, cons)
        else:
            sol = ring_dp.solve_k(g, arcs_for_switches(request.contact_switches, path.samples), cons)
        dt = time.perf_counter() - t0
        check_cancel(cancel)
        if request.pair and cons is None and stable is None and not request.constrained:
            sol.labels, sol.objective = self._counterclockwise_first(request, path, disp, g, sol.labels,
                                                                     sol.objective)
        gait = gaitmod.make_gait(self.robot, request.direction, request.field_model, path, disp, sol.labels,
                                 sol.objective, sol.solver, dt, request.switch_penalty or 0.0)
        if request.constrained:
            gait.notes["drift_constraint"] = sol.info
        if stable is not None and not stable[sol.labels, np.arange(path.samples)].all():
            raise PlanningError(f"stable: no gait with these switches keeps every stance statically stable with "
                                f"margin {true_dispatch.stable_margin_of(self.robot, request)} m on "
                                f"{path.describe()}")
        if request.report_true_model:
            self.report_true_model(gait, path, sol.labels)
        noise = request.contact_noise
        if noise:
            gait.notes["contact_noise"] = {"p": noise, **self.noise_info.get(noise, {}),
                                           "meaning": "objective and prediction are expectations"}
        result = PlanResult(request, gait)
        if request.pair:
            self._add_partner(result, path, disp, g, sol.labels)
        return result

    def _stable_mask(self, request: PlanRequest, path: ShapePath) -> np.ndarray | None:
        """(N, M) statically stable cells under `stable` (loads.stable_mask), or None: the fast models check
        stability only when asked (true_dispatch.stable_margin_of)."""
        margin = true_dispatch.stable_margin_of(self.robot, request)
        return None if margin is None else stable_mask(self.robot, path, margin)

    def report_true_model(self, gait: gaitmod.Gait, path: ShapePath, labels: np.ndarray) -> None:
        """Every fast-model gait also reports its true-model value (one simulated cycle) and stability."""
        gait.notes["true_model"] = {"simulated": simulate_labels(self.robot, path, self.robot.patterns, labels),
                                    "stability": gait_stability(self.robot, path, self.robot.patterns[labels])}

    def _solve_constrained(self, request: PlanRequest, g: np.ndarray, disp: np.ndarray, arcs: int):
        sides, bounds, names = [], [], []
        if request.max_rotation is not None:
            sides.append(disp[..., 2])
            bounds.append(request.max_rotation)
            names.append("rotation_rad")
        if request.max_drift is not None:
            c = direction_weights(request.direction)
            sides.append(disp @ np.array([-c[1], c[0], 0.0]) / self.robot.body_length)
            bounds.append(request.max_drift)
            names.append("off_axis_bl")
        method = request.constraint_method
        use_exact = method == "exact" or (method == "auto" and names == ["rotation_rad"] and len(g) <= 96)
        if use_exact:
            if names != ["rotation_rad"]:
                raise PlanningError("constraint_method: the exact drift-constrained DP bounds the rotation only")
            sol = constrained.exact_rotation(g, sides[0], bounds[0], arcs)
        else:
            sol = constrained.lagrangian(g, np.array(sides), np.array(bounds), arcs)
            if not sol.info["feasible"]:
                raise PlanningError(f"max_rotation / max_drift: the multiplier search found no gait within the "
                                    f"bounds (closest: {dict(zip(names, sol.info['side_totals'], strict=True))})")
        totals = constrained.side_totals(np.array(sides), sol.labels)
        sol.info = {**{k: v for k, v in sol.info.items() if k != "side_totals"},
                    "achieved": dict(zip(names, map(float, totals), strict=True)),
                    "bounds": dict(zip(names, map(float, bounds), strict=True))}
        return sol

    def _counterclockwise_first(self, request: PlanRequest, path: ShapePath, disp: np.ndarray, g: np.ndarray,
                                labels: np.ndarray, objective: float) -> tuple[np.ndarray, float]:
        """(labels, objective) of the gait a rotation-cancelling pair starts with. Its partner is the gait's mirror
        image, as good up to rounding (PAIR_TIE_RTOL): of the two, the one turning counterclockwise goes first, so
        the pair's order (A B B A) does not hang on the rounding of the gains table. Other pairs: unchanged."""
        d = request.direction.strip().lower()
        if d == "forward" or direction_weights(d)[2] != 0 or not path.is_centred_circle:
            return labels, objective
        try:
            lab2 = gaitmod.rotation_partner_labels(self.robot, labels)
        except ValueError:
            return labels, objective  # _add_partner says why
        cols = np.arange(len(labels))
        other = float(g[lab2, cols].sum())
        if abs(other - objective) <= PAIR_TIE_RTOL * max(abs(objective), 1e-12) and \
                disp[lab2, cols, 2].sum() > disp[labels, cols, 2].sum():  # rotation adds up along a cycle
            return lab2, other
        return labels, objective

    def _add_partner(self, result: PlanResult, path: ShapePath, disp: np.ndarray, g: np.ndarray,
                     labels: np.ndarray) -> None:
        d = result.request.direction.strip().lower()
        if direction_weights(d)[2] != 0:
            raise PlanningError("pair: a pair cancels rotation; it is offered for forward, lateral and heading "
                                "gaits, not turn")
        if not path.is_centred_circle:
            raise PlanningError("pair: partners are defined on a centred circle path")
        try:
            if d == "forward":
                lab2, kind = gaitmod.mirror_labels(self.robot, labels), "anti-symmetric (mirror)"
            else:
                lab2, kind = gaitmod.rotation_partner_labels(self.robot, labels), "rotation-cancelling"
        except ValueError as exc:
            raise PlanningError(f"pair: {exc}") from None
        objective = float(g[lab2, np.arange(len(lab2))].sum())
        gait = result.gait
        partner = gaitmod.make_gait(self.robot, gait.direction, gait.field_model, path, disp, lab2,
                                    objective, kind, 0.0, gait.switch_penalty)
        result.partner, result.pair_kind = partner, kind
        p = result.pair_predicted
        assert p is not None
        result.extra = {
            "pair_heading_rad": math.atan2(p.dy_bl, p.dx_bl),
            "heading_offset_note": "after the first gait the body has turned by its dtheta; the pair's net "
                                   "travel heading is offset by about half the single gait's rotation "
                                   "(the executed order A B B A brings it back)",
            "half_rotation_rad": 0.5 * gait.predicted.dtheta_rad,
        }

    def constraints(self, request: PlanRequest) -> Constraints | None:
        """Constraints from forbidden leg-name patterns, a minimum arc length and the lift-first stance rule."""
        if not request.forbid_patterns and request.min_arc == 1 and not request.lift_first:
            return None
        names = list(self.robot.leg_names)
        mask = None
        if request.forbid_patterns:
            mask = np.zeros(len(self.robot.patterns), bool)
            for legs in request.forbid_patterns:
                unknown = [n for n in legs if n not in names]
                if unknown:
                    raise PlanningError(f"forbid_patterns: unknown legs {unknown} (legs: {names})")
                row = np.array([n in legs for n in names])
                hit = (self.robot.patterns == row).all(1)
                if not hit.any():
                    raise PlanningError(f"forbid_patterns: {list(legs)} is not one of the robot's contact patterns")
                mask |= hit
        trans = lift_first_unsafe(self.robot.patterns, self.robot.min_stance) if request.lift_first else None
        return Constraints(forbidden_patterns=mask, forbidden_transitions=trans, min_arc=int(request.min_arc))

    def sweep(self, request: PlanRequest, kmin: int, kmax: int) -> list[dict]:
        """Best predicted displacement against the number of switches, from one front pass."""
        path = self.path(request)
        disp = self.displacements(path, request.field_model)
        g = gains_table(disp, direction_weights(request.direction))
        if kmin < 0 or kmax < kmin:
            raise PlanningError(f"contact_switches: bad range {kmin}..{kmax}")
        if kmax > path.samples:
            raise PlanningError(f"contact_switches: {kmax} switches need at least {kmax} samples, have "
                                f"{path.samples}")
        t0 = time.perf_counter()
        front = ring_dp.solve_front(g, max(kmax, 1))
        dt = time.perf_counter() - t0
        rows: list[dict] = []
        for k in range(kmin, kmax + 1):
            if k == 1:
                rows.append({"switches": 1, "feasible": False, "reason": "impossible on a closed cycle"})
                continue
            sol = front[max(k, 1) - 1]
            pred = gaitmod.predicted_displacement(disp, sol.labels, self.robot.body_length)
            rows.append({"switches": k, "feasible": True, "objective": sol.objective,
                         "actual_switches": sol.n_switches, "predicted": pred.to_dict(), "solve_time_s": dt})
        return rows

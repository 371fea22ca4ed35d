"""Planning front end: robot -> atlas -> gains table -> solver -> gait (and partner).

`Planner` loads a robot's atlas once and serves requests in milliseconds; the
CLI and the planner node are thin layers over it. Contact switches K per cycle:
K = 0 is one pattern all round, K = 1 cannot happen on a closed cycle, K >= 2
is the exact K-arc ground state (at most K switches: the optimum may merge
arcs that pick the same pattern, and then reports fewer).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import gait as gaitmod
from .connection import Atlas, build_atlas
from .gains import FIELD_MODELS, ShapePath, default_path, direction_weights, displacement_table, gains_table
from .gait import Gait
from .robot import RobotModel, load_robot
from .solvers import Constraints, potts, ring_dp


@dataclass
class PlanResult:
    gait: Gait
    partner: Gait | None = None
    pair_predicted: dict[str, float] | None = None
    pair_kind: str = ""
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = self.gait.to_dict()
        if self.partner is not None:
            d["pair"] = {"kind": self.pair_kind, "partner": self.partner.to_dict(),
                         "predicted_per_pair": self.pair_predicted, **self.extra}
        return d


def arcs_for_switches(k: int, samples: int) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"contact switches must be an integer, got {k!r}")
    if k < 0:
        raise ValueError(f"contact switches must be >= 0, got {k}")
    if k == 1:
        raise ValueError("a closed gait cycle cannot have exactly one contact switch (use 0 or >= 2)")
    if k > samples:
        raise ValueError(f"{k} contact switches need at least {k} samples on the path, have {samples}")
    return max(int(k), 1)


class Planner:
    """Plans gaits for one robot; the atlas and gains tables are computed once."""

    def __init__(self, robot: RobotModel | str | Path, grid: int | None = None, atlas: Atlas | None = None):
        self.robot = robot if isinstance(robot, RobotModel) else load_robot(robot)
        self.atlas = atlas or build_atlas(self.robot, grid=grid)
        self._disp: dict[tuple[int, str, float], tuple[ShapePath, np.ndarray]] = {}
        self.noise_info: dict[float, dict] = {}

    def displacements(self, samples: int | None = None, field_model: str = "potential",
                      contact_noise: float = 0.0) -> tuple[ShapePath, np.ndarray]:
        """Displacement table (N, M, 3) on the default path; expected values under contact noise."""
        if field_model not in FIELD_MODELS:
            raise ValueError(f"unknown field model {field_model!r} (expected potential or line)")
        path = default_path(self.robot, samples)
        key = (path.samples, field_model, float(contact_noise))
        if key not in self._disp:
            if contact_noise:
                from .robust import expected_displacement_table

                disp, info = expected_displacement_table(self.robot, self.atlas, path, field_model, contact_noise)
                self.noise_info[float(contact_noise)] = info
            else:
                disp = displacement_table(self.atlas, path, field_model)
            self._disp[key] = (path, disp)
        return self._disp[key]

    def gains(self, direction: str, samples: int | None = None, field_model: str = "potential",
              contact_noise: float = 0.0) -> np.ndarray:
        _, disp = self.displacements(samples, field_model, contact_noise)
        return gains_table(disp, direction_weights(direction))

    def plan(self, direction: str = "forward", switches: int | None = 6, penalty: float | None = None,
             field_model: str = "potential", samples: int | None = None, pair: bool = False,
             contact_noise: float | None = None, max_rotation: float | None = None,
             max_drift_bl: float | None = None, constraint_method: str = "auto",
             constraints: Constraints | None = None) -> PlanResult:
        direction_weights(direction)  # validates
        noise = float(contact_noise or 0.0)
        path, disp = self.displacements(samples, field_model, noise)
        g = self.gains(direction, samples, field_model, noise)
        t0 = time.perf_counter()
        constrained = max_rotation is not None or max_drift_bl is not None
        if constrained and constraints is not None:
            raise ValueError("drift bounds and pattern/transition constraints cannot be combined yet")
        if constrained:
            if penalty is not None:
                raise ValueError("drift bounds go with a number of switches, not with lambda")
            sol = self._solve_constrained(direction, g, disp, arcs_for_switches(
                6 if switches is None else switches, path.samples), max_rotation, max_drift_bl, constraint_method)
        elif penalty is not None:
            if not math.isfinite(penalty) or penalty < 0:
                raise ValueError(f"lambda must be a finite number >= 0, got {penalty}")
            sol = potts.solve(g, penalty, constraints)
        else:
            if switches is None:
                raise ValueError("give the number of contact switches or a switch penalty lambda")
            sol = ring_dp.solve_k(g, arcs_for_switches(switches, path.samples), constraints)
        dt = time.perf_counter() - t0
        gait = gaitmod.make_gait(self.robot, direction, field_model, path.radius, disp, sol.labels,
                                 sol.objective, sol.solver, dt, penalty or 0.0)
        if constrained:
            gait.notes["drift_constraint"] = sol.info
        if noise:
            gait.notes["contact_noise"] = {"p": noise, **self.noise_info.get(noise, {}),
                                           "meaning": "objective and prediction are expectations"}
        result = PlanResult(gait)
        if pair:
            self._add_partner(result, direction, path, disp, sol.labels, noise)
        return result

    def _solve_constrained(self, direction, g, disp, arcs, max_rotation, max_drift_bl, method):
        from .solvers import constrained

        sides, bounds, names = [], [], []
        if max_rotation is not None:
            if not (math.isfinite(max_rotation) and max_rotation > 0):
                raise ValueError(f"--max-rotation must be a positive number of radians, got {max_rotation}")
            sides.append(disp[..., 2])
            bounds.append(max_rotation)
            names.append("rotation_rad")
        if max_drift_bl is not None:
            if str(direction).lower() == "turn":
                raise ValueError("an off-axis drift bound needs a travel direction, not turn")
            if not (math.isfinite(max_drift_bl) and max_drift_bl > 0):
                raise ValueError(f"--max-drift must be a positive number of body lengths, got {max_drift_bl}")
            c = direction_weights(direction)
            sides.append(disp @ np.array([-c[1], c[0], 0.0]) / self.robot.body_length)
            bounds.append(max_drift_bl)
            names.append("off_axis_bl")
        if method not in ("auto", "exact", "lagrangian"):
            raise ValueError(f"unknown constraint method {method!r}")
        use_exact = method == "exact" or (method == "auto" and len(sides) == 1 and names[0] == "rotation_rad"
                                          and len(g) <= 96)
        if use_exact:
            if names != ["rotation_rad"]:
                raise ValueError("the exact drift-constrained DP bounds the rotation only")
            sol = constrained.exact_rotation(g, sides[0], bounds[0], arcs)
        else:
            sol = constrained.lagrangian(g, np.array(sides), np.array(bounds), arcs)
            if not sol.info["feasible"]:
                raise ValueError(f"the multiplier search found no gait within the bounds "
                                 f"(closest: {dict(zip(names, sol.info['side_totals'], strict=True))})")
        totals = constrained.side_totals(np.array(sides), sol.labels)
        sol.info = {**{k: v for k, v in sol.info.items() if k != "side_totals"},
                    "achieved": dict(zip(names, map(float, totals), strict=True)),
                    "bounds": dict(zip(names, map(float, bounds), strict=True))}
        return sol

    def _add_partner(self, result: PlanResult, direction: str, path, disp, labels, noise: float = 0.0) -> None:
        d = str(direction).lower()
        if d == "turn":
            raise ValueError("a pair cancels rotation: it is offered for forward, lateral and heading gaits")
        if d == "forward":
            lab2, kind = gaitmod.mirror_labels(self.robot, labels), "anti-symmetric (mirror)"
        else:
            lab2, kind = gaitmod.rotation_partner_labels(self.robot, labels), "rotation-cancelling"
        g = self.gains(direction, path.samples, result.gait.field_model, noise)
        objective = float(g[lab2, np.arange(len(lab2))].sum())
        partner = gaitmod.make_gait(self.robot, direction, result.gait.field_model, path.radius, disp, lab2,
                                    objective, kind, 0.0, result.gait.switch_penalty)
        result.partner, result.pair_kind = partner, kind
        result.pair_predicted = gaitmod.compose(result.gait.predicted, partner.predicted)
        p = result.pair_predicted
        result.extra = {
            "pair_heading_rad": math.atan2(p["dy_bl"], p["dx_bl"]),
            "heading_offset_note": "after the first gait the body has turned by its dtheta; the pair's net "
                                   "travel heading is offset by about half the single gait's rotation",
            "half_rotation_rad": 0.5 * result.gait.predicted["dtheta_rad"],
        }

    def constraints(self, forbid: list[list[str]] | None = None, min_arc: int = 1,
                    lift_first_safe: bool = False) -> Constraints | None:
        """Constraints from leg-name lists, a minimum arc length, and the lift-first stance rule."""
        from .solvers.chain_dp import lift_first_unsafe

        if not forbid and min_arc == 1 and not lift_first_safe:
            return None
        names = list(self.robot.leg_names)
        mask = None
        if forbid:
            mask = np.zeros(len(self.robot.patterns), bool)
            for legs in forbid:
                unknown = [n for n in legs if n not in names]
                if unknown:
                    raise ValueError(f"unknown legs {unknown} in a forbidden pattern (legs: {names})")
                row = np.array([n in legs for n in names])
                hit = (self.robot.patterns == row).all(1)
                if not hit.any():
                    raise ValueError(f"{legs} is not one of the robot's contact patterns")
                mask |= hit
        trans = lift_first_unsafe(self.robot.patterns, self.robot.min_stance) if lift_first_safe else None
        return Constraints(forbidden_patterns=mask, forbidden_transitions=trans, min_arc=int(min_arc))

    def sweep(self, direction: str, kmin: int, kmax: int, field_model: str = "potential",
              samples: int | None = None) -> list[dict]:
        """Best predicted displacement against the number of switches, from one front pass."""
        path, disp = self.displacements(samples, field_model)
        g = self.gains(direction, samples, field_model)
        if kmin < 0 or kmax < kmin:
            raise ValueError(f"bad switch range {kmin}..{kmax}")
        if kmax > path.samples:
            raise ValueError(f"{kmax} switches need at least {kmax} samples, have {path.samples}")
        t0 = time.perf_counter()
        front = ring_dp.solve_front(g, max(kmax, 1))
        dt = time.perf_counter() - t0
        rows = []
        for k in range(kmin, kmax + 1):
            if k == 1:
                rows.append({"switches": 1, "feasible": False, "reason": "impossible on a closed cycle"})
                continue
            sol = front[max(k, 1) - 1]
            pred = gaitmod.predicted_displacement(disp, sol.labels, self.robot.body_length)
            rows.append({"switches": k, "feasible": True, "objective": sol.objective,
                         "actual_switches": sol.n_switches, "predicted": pred, "solve_time_s": dt})
        return rows

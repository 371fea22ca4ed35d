"""`sweep --models`: per number of switches, each model's optimum and its simulated cycle, side by side.

Values in body lengths per cycle along the requested direction (start frame), rotation in rad.
"""

from __future__ import annotations

from contact_planner.core.direction import direction_weights
from contact_planner.core.ring import switches_of
from contact_planner.model import loads as loadmod
from contact_planner.model import path_elements
from contact_planner.planning.request import PlanningError
from contact_planner.solvers import se2_dp


def sweep_models(planner, request, kmin: int, kmax: int, models: tuple[str, ...] = ("potential", "line", "true")
                 ) -> list[dict]:
    """Per number of switches K and model: the model's value and the simulated cycle of its optimum.

    potential / line: the fast planner's optimum (with the request's rotation
    bound, if any), its predicted and simulated travel along the request;
    true: the SE(2) DP front from one pass, each entry re-simulated. BL per cycle.
    """
    from dataclasses import replace

    c = direction_weights(request.direction)
    robot, bl = planner.robot, planner.robot.body_length
    path = planner.path(request)
    rows = []
    front = None
    if "true" in models:
        tp = planner.true_model()
        table, _ = tp.table(path, request.load_model)
        allowed = loadmod.stable_mask(robot, path, request.stable_margin) if request.stable else None
        if abs(c[2]) > 0:
            raise PlanningError("direction: the model sweep is for travel directions")
        front = se2_dp.solve_front(table, c, kmax, bound=request.max_rotation, allowed=allowed, closure="label")
    for k in range(kmin, kmax + 1):
        if k == 1:
            continue
        row: dict = {"switches": k}
        for m in models:
            if m == "true":
                assert front is not None  # built above when "true" is among the models
                e = front[k]
                if e.labels is None:
                    row[m] = None
                    continue
                s = path_elements.simulate_labels(robot, path, robot.patterns, e.labels, loads=request.load_model)
                row[m] = {"value_bl": e.value / bl, "simulated_bl": s["dx_bl"] * c[0] + s["dy_bl"] * c[1],
                          "rotation_rad": s["dtheta_rad"], "switches_used": len(switches_of(e.labels))}
                continue
            try:
                g = planner.plan(replace(request, field_model=m, contact_switches=k)).gait
            except PlanningError as exc:
                row[m] = {"error": str(exc)}
                continue
            s = g.notes["true_model"]["simulated"]
            row[m] = {"value_bl": g.predicted.along(c), "simulated_bl": s["dx_bl"] * c[0] + s["dy_bl"] * c[1],
                      "rotation_rad": s["dtheta_rad"], "switches_used": len(g.switch_indices)}
        rows.append(row)
    return rows

"""One pair order: every entry point executes gait.cycle_sequence, and that order cancels drift best."""

import json
import math

import numpy as np
import pytest
from cli_support import run_cli

from contact_planner.core.gait import cycle_sequence, sequence_names
from contact_planner.execution import executed_plan
from contact_planner.execution.trajectory import plan_trajectory
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning.request import PlanRequest
from contact_planner.reports import paper_report

ARGS = ["--grid", "11", "--direction", "lateral", "--switches", "4", "--pair", "--cycles", "4", "--json"]
EXPECTED = ["gait", "partner", "partner", "gait"]


@pytest.fixture(scope="module")
def result(planner):
    return planner.plan(PlanRequest(direction="lateral", contact_switches=4, pair=True, cycles=4))


def _cli(*args):
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_the_order_is_a_b_b_a():
    a, b = object(), object()
    assert cycle_sequence(a, b, 6) == [a, b, b, a, a, b]
    assert cycle_sequence(a, None, 3) == [a, a, a]
    with pytest.raises(ValueError):
        cycle_sequence(a, b, 0)


def test_every_entry_point_executes_the_same_sequence(planner, result):
    assert sequence_names(result.sequence, result.partner) == EXPECTED
    assert _cli("plan", *ARGS, "--verify", "none")["sequence"] == EXPECTED
    sim_out = _cli("simulate", *ARGS)
    assert sim_out["sequence"] == EXPECTED
    # the partner turns the other way: the simulated cycles show the order
    signs = [math.copysign(1, c["dtheta_rad"]) for c in sim_out["cycles"]]
    a_sign = math.copysign(1, result.gait.predicted.dtheta_rad)
    assert signs == [a_sign, -a_sign, -a_sign, a_sign]
    # the node's trajectory builder (planner_node and executor_node) and the demo's
    ex = executed_plan.build_execution(planner.robot, result)
    assert [p["dtheta_rad"] for p in ex.predicted] == [g.predicted.dtheta_rad for g in result.sequence]
    assert len(ex.cycle_start_s) == 5
    tr = plan_trajectory(planner.robot, result)
    assert np.array_equal(tr.times, ex.trajectory.times) and np.array_equal(tr.positions, ex.trajectory.positions)
    sim = executed_plan.simulate_execution(ex)
    assert [math.copysign(1, c["dtheta_rad"]) for c in sim] == signs
    # the report
    row = paper_report.study(planner, "lateral", n0s=[4])["rows"][0]
    assert sequence_names(row["sequence"], row["partner"]) == EXPECTED


def test_a_b_b_a_keeps_the_requested_heading_best(planner, result):
    a, b = result.gait, result.partner
    errors = {}
    for order in ("ABAB", "ABBA", "AABB"):
        seq = [a if c == "A" else b for c in order]
        m = simulate_gait(planner.robot, seq, steps_per_segment=8).per_cycle
        errors[order] = abs(math.degrees(math.atan2(m.dy_bl, m.dx_bl)) - 90)
        assert abs(m.dtheta_rad) < 1e-9  # every order cancels the rotation
    assert errors["ABBA"] < 0.5 * min(errors["ABAB"], errors["AABB"]), errors

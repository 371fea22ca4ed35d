"""Planner.plan(request, cancel): a set event stops the planning with PlanningCancelled, nothing stored."""

import threading
import time

import pytest

from contact_planner.planning import library
from contact_planner.planning.request import PlanningCancelled, PlanningError, PlanRequest


def test_cancelled_is_a_planning_error():
    assert issubclass(PlanningCancelled, PlanningError)


@pytest.mark.parametrize("fields", [dict(direction="lateral", contact_switches=2),
                                    dict(direction="lateral", contact_switches=2, field_model="true", samples=24)])
def test_a_set_event_refuses_before_any_work(planner, fields):
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(PlanningCancelled):
        planner.plan(PlanRequest(**fields), cancel)
    assert planner.plan(PlanRequest(**fields), threading.Event()).gait.samples > 0  # an unset event: plans


def test_cancel_stops_an_optimise_plan_within_a_second_and_stores_nothing(planner):
    req = PlanRequest(direction="lateral", contact_switches=4, field_model="true", path="optimise", budget_s=15.0,
                      samples=24)
    before = len(library.entries())
    cancel = threading.Event()
    timer = threading.Timer(2.0, cancel.set)
    t0 = time.monotonic()
    timer.start()
    try:
        with pytest.raises(PlanningCancelled):
            planner.plan(req, cancel)
    finally:
        timer.cancel()
    took = time.monotonic() - t0
    assert took < 2.0 + 1.5, f"the cancelled optimise returned {took - 2.0:.1f} s after the cancel"
    assert len(library.entries()) == before

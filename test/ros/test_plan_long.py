"""planner_node as installed: long plans on the plan_gait_long action, apart from the fast /plan_gait.

A path search (`path: optimise`) runs in its own worker process and callback group with feedback (the
best value so far, the time left) and cancel (the best gait so far); fast plans are answered meanwhile;
/plan_gait refuses the search with the reason; the empty request plans the default gait; progress goes
to the ROS log; displacements come in metres beside body lengths.
"""

import json
import math
import threading
import time

import pytest
from rclpy.action import ActionClient

from contact_planner.core.robot import load_robot
from contact_planner.ros.closed_loop import in_spin
from contact_planner_interfaces.action import PlanGaitLong
from contact_planner_interfaces.srv import PlanGait

BODY_LENGTH_M = load_robot("hexapod").body_length
REPAIR_N = 4  # the node's repair_evaluations here: a repair of few MuJoCo rollouts
LONG = dict(robot="hexapod", direction="lateral", contact_switches=6, field_model="true", path="optimise",
            max_rotation=0.05, budget=400, budget_s=240.0)  # ended by the cancel: long enough for a loaded machine


@pytest.fixture(scope="module")
def node(ros, start_node_module, tmp_path_factory):
    client = ActionClient(ros.node, PlanGaitLong, "plan_gait_long")
    # a cache of its own: the gaits this module plans go into a gait library no other test reads
    cache = {"CONTACT_PLANNER_CACHE": str(tmp_path_factory.mktemp("plan-long-cache"))}
    proc = start_node_module("planner_node", {"grid": 11, "robots": ["hexapod"], "repair_evaluations": REPAIR_N},
                             client=ros, service="plan_gait", env=cache)
    srv = ros.node.create_client(PlanGait, "plan_gait")

    def call(timeout=60.0, **fields):
        return ros.call(srv, PlanGait.Request(**fields), timeout=timeout)

    ros.wait_until(lambda: call(robot="hexapod", direction="lateral", contact_switches=2).success, 180,
                   "the hexapod atlas", poll=0.2)
    ros.wait_until(client.server_is_ready, 10, "the plan_gait_long action server")
    return ros, client, call, proc


def send(ros, client, feedback, **fields):
    fut = in_spin(ros.executor, client.send_goal_async, PlanGaitLong.Goal(**fields),
                  feedback_callback=lambda f: feedback.append((time.monotonic(), f.feedback)))
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(30.0), "no answer to the goal"
    return fut.result()


def result_of(ros, handle):
    fut = in_spin(ros.executor, handle.get_result_async)
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    return fut, done


def test_plan_gait_refuses_a_path_search_and_names_the_action(node):
    _, _, call, _ = node
    t0 = time.monotonic()
    r = call(**{k: v for k, v in LONG.items() if k != "max_rotation"})
    assert not r.success and "plan_gait_long" in r.message and r.message.startswith("path:")
    assert time.monotonic() - t0 < 5.0  # refused, not searched


def test_empty_request_plans_the_default_gait_with_metres_beside_body_lengths(node):
    _, _, call, _ = node
    r = call()
    assert r.success, r.message
    assert len(r.switch_indices) == 6 and r.dx_bl > 0.1  # forward, 6 switches: the README's defaults
    assert r.dx_m == pytest.approx(r.dx_bl * BODY_LENGTH_M) and r.dy_m == pytest.approx(r.dy_bl * BODY_LENGTH_M)


def test_long_plan_feedback_fast_plans_meanwhile_and_cancel_returns_the_best_so_far(node):
    ros, client, call, proc = node
    feedback: list = []
    handle = send(ros, client, feedback, **LONG)
    assert handle.accepted
    rfut, rdone = result_of(ros, handle)
    other = send(ros, client, [], **LONG)  # one long plan at a time: a second is rejected
    assert not other.accepted
    ros.wait_until(lambda: any(f.has_best for _, f in feedback), 150, "a first gait in the feedback", poll=0.1)
    # fast plans are answered while the search runs (the benchmark measures their latency)
    lat = []
    for k in range(10):
        t0 = time.monotonic()
        r = call(timeout=10.0, robot="hexapod", direction="lateral", contact_switches=2 + 2 * (k % 3))
        lat.append(time.monotonic() - t0)
        assert r.success, r.message
    assert not rdone.is_set(), "the long plan ended before the fast plans were answered"
    assert max(lat) < 5.0, lat
    fb = [f for _, f in feedback]
    left = [f.time_left_s for f in fb]
    assert all(0 <= t <= LONG["budget_s"] for t in left) and left == sorted(left, reverse=True)
    assert fb[-1].elapsed_s > 0 and fb[-1].stage in ("planning", "searching", "refining")
    assert all(math.isfinite(f.best_along_m) for f in fb if f.has_best)
    best = max(f.best_along_bl for f in fb if f.has_best)
    ros.wait_until(lambda: any("[path refine" in f.message for _, f in feedback), 150, "a refinement round", 0.1)
    assert not rdone.is_set()
    t_cancel = time.monotonic()
    in_spin(ros.executor, handle.cancel_goal_async)
    assert rdone.wait(30.0), "no result after the cancel"
    took = time.monotonic() - t_cancel
    res = rfut.result().result
    assert res.success and res.cancelled, res.message
    assert took < 30.0, f"the cancel took {took:.1f} s"  # at the next cancel check (a table, a DP; loaded machine)
    assert time.monotonic() - feedback[0][0] < LONG["budget_s"]  # stopped before its budget
    last = max(f.best_along_bl for _, f in feedback if f.has_best)
    assert res.dy_bl >= best - 1e-9 and res.dy_bl == pytest.approx(last, abs=1e-9)  # the best so far
    assert abs(res.dtheta_rad) <= 0.05 and res.dy_m == pytest.approx(res.dy_bl * BODY_LENGTH_M)
    assert json.loads(res.gait_json)["field_model"] == "true"
    # progress went to the ROS log (the node's logger), not raw lines on stderr
    log = proc.log(200_000)
    assert "[planner_node]: plan_gait_long: [path refine" in log, log[-2000:]
    assert not any(line.startswith("[path ") for line in log.splitlines())
    # the node serves the next long goal
    again = send(ros, client, [], robot="hexapod", direction="lateral", contact_switches=4, field_model="true",
                 max_rotation=0.05, samples=24)
    assert again.accepted
    fut, done = result_of(ros, again)
    assert done.wait(300.0)
    assert fut.result().result.success and not fut.result().result.cancelled


def test_a_verified_long_plan_is_played_and_repaired_in_mujoco_by_its_worker(node):
    """`verify` on the action: the worker plays the plan in MuJoCo and repairs it as /plan_gait does (the true
    lateral K 6 turns -0.11 rad per cycle there); the result's expected_* are MuJoCo's cycle of the returned
    gait, as its gait_json says; without verify nothing is played (NaN)."""
    ros, client, _, _ = node
    goal = dict(robot="hexapod", direction="lateral", contact_switches=6, field_model="true")
    results = []
    for verify in (False, True):
        handle = send(ros, client, [], **goal, verify=verify)
        assert handle.accepted
        fut, done = result_of(ros, handle)
        assert done.wait(300.0), "no result"
        results.append(fut.result().result)
    plain, r = results
    assert plain.success and not plain.verified and math.isnan(plain.expected_dx_bl), plain.message
    assert r.success and r.verified, r.message
    out = json.loads(r.gait_json)
    assert (r.expected_dx_bl, r.expected_dy_bl, r.expected_dtheta_rad) == pytest.approx(
        (out["expected"]["dx_bl"], out["expected"]["dy_bl"], out["expected"]["dtheta_rad"]), abs=1e-12)
    assert (r.dx_bl, r.dy_bl) == pytest.approx((out["predicted"]["dx_bl"], out["predicted"]["dy_bl"]))
    rep = out["notes"]["mujoco_repair"]
    assert rep["original"]["problems"][0].startswith("rotation") and "MuJoCo" in r.message
    assert all(s.get("candidates", 0) <= REPAIR_N for s in rep["steps"]) and r.verify_max_tilt_deg < 5.0


def test_sigterm_during_a_long_plan_ends_the_node_and_its_worker(ros_function, start_node, tmp_path):
    import os
    import re
    import signal

    ros = ros_function
    ns = "/long_sigterm"  # apart from the module's node (same domain)
    client = ActionClient(ros.node, PlanGaitLong, f"{ns}/plan_gait_long")
    proc = start_node("planner_node", {"grid": 11, "robots": ["hexapod"]}, client=ros, service=f"{ns}/plan_gait",
                      log_name="planner_node_long_sigterm", extra_args=["-r", f"__ns:={ns}"],
                      env={"CONTACT_PLANNER_CACHE": str(tmp_path)})
    ros.wait_until(client.server_is_ready, 30, "the plan_gait_long action server")
    srv = ros.node.create_client(PlanGait, f"{ns}/plan_gait")
    ros.wait_until(lambda: ros.call(srv, PlanGait.Request(robot="hexapod", direction="lateral", contact_switches=2),
                                    timeout=60).success, 180, "the hexapod atlas", poll=0.2)
    handle = send(ros, client, [], **LONG)
    assert handle.accepted
    pid = ros.wait_until(lambda: re.findall(r"worker process \(pid (\d+)\)", proc.log(200_000)), 120,
                         "the worker process", poll=0.2)
    worker = int(pid[-1])
    os.kill(worker, 0)  # running
    t0 = time.monotonic()
    code = proc.stop(signal.SIGTERM, timeout=15.0)
    assert code == 0 and time.monotonic() - t0 < 10.0, (code, proc.log())

    def gone():
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return True
        return False
    ros.wait_until(gone, 5.0, "the worker process to end")

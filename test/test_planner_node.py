"""planner_node as installed: /plan_gait with the real rclpy, trajectory published for the driver."""

import json
import time

import pytest
from trajectory_msgs.msg import JointTrajectory

from contact_planner.executor_node import gait_plan_qos
from contact_planner_interfaces.msg import GaitPlan
from contact_planner_interfaces.srv import PlanGait


@pytest.fixture(scope="module")
def service(ros, start_node_module):
    proc = start_node_module("planner_node", {"grid": 11}, client=ros, service="plan_gait")
    got, plans = [], {}
    ros.node.create_subscription(JointTrajectory, "joint_trajectory", got.append, 10)
    ros.node.create_subscription(GaitPlan, "planned_gait", lambda m: plans.__setitem__(m.gait_id, m),
                                 gait_plan_qos())
    client = ros.node.create_client(PlanGait, "plan_gait")
    ros.wait_until(lambda: ros.node.count_publishers("/joint_trajectory") > 0, 10, "the trajectory publisher")

    def call(**fields):
        return ros.call(client, PlanGait.Request(**fields), timeout=120.0)

    return call, got, proc, plans


def test_plan_gait_returns_the_gait_and_publishes_its_trajectory(service):
    call, got, proc, _ = service
    resp = call(robot="hexapod", direction="lateral", contact_switches=4, publish=True, cycle_period_s=2.0,
                full_response=True)
    assert resp.success, resp.message
    assert len(resp.switch_indices) == 4 and resp.dy_bl > 0.1
    gait = json.loads(resp.gait_json)
    assert gait["switch_indices"] == list(resp.switch_indices)
    names = list(resp.trajectory.joint_names)
    assert names[:2] == ["body_joint_1", "body_joint_2"] and "leg_R3" in names
    t_end = resp.trajectory.points[-1].time_from_start
    assert 2.0 <= t_end.sec + t_end.nanosec * 1e-9 <= 4.0  # 2 s of body motion plus 4 switches of 0.4 s
    deadline = time.monotonic() + 10
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    assert got and len(got[-1].points) == len(resp.trajectory.points)
    assert resp.gait_id == f"{got[-1].header.stamp.sec}.{got[-1].header.stamp.nanosec:09d}"


def test_published_plan_gets_a_short_response_and_its_gait_plan(service):
    call, got, proc, plans = service
    resp = call(robot="hexapod", direction="lateral", contact_switches=4, pair=True, cycles=4, publish=True)
    assert resp.success and resp.gait_id and resp.dy_bl > 0.1
    assert not resp.gait_json and not resp.trajectory.points  # published: the short answer
    deadline = time.monotonic() + 10
    while resp.gait_id not in plans and time.monotonic() < deadline:
        time.sleep(0.05)
    plan = plans[resp.gait_id]
    assert len(plan.cycle_start_s) == 5 and len(plan.predicted) == 4  # gait, partner, partner, gait
    assert {p.dtheta_rad > 0 for p in plan.predicted} == {True, False}  # the partner cancels the rotation
    assert "pair" in json.loads(plan.gait_json)


def test_pair_and_penalty_requests(service):
    call, got, proc, _ = service
    resp = call(robot="hexapod", direction="forward", contact_switches=6, pair=True)
    assert resp.success and "pair" in json.loads(resp.gait_json)
    resp = call(robot="hexapod", direction="forward", switch_penalty=0.002)
    assert resp.success and "potts" in resp.message


def test_bad_requests_get_clear_errors_and_the_node_keeps_serving(service):
    call, got, proc, _ = service
    for fields, needle in ((dict(direction="up", contact_switches=2), "unknown direction"),
                           (dict(direction="lateral", contact_switches=1), "exactly one"),
                           (dict(robot="nope", direction="lateral", contact_switches=2), "unknown robot")):
        resp = call(**fields)
        assert not resp.success and needle in resp.message
    assert proc.alive()
    assert call(direction="lateral", contact_switches=2).success

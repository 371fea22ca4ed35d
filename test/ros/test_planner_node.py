"""planner_node as installed: /plan_gait with the real rclpy, trajectory published for the driver."""

import json
import re
import time

import pytest
from trajectory_msgs.msg import JointTrajectory

from contact_planner.ros.messages import gait_plan_qos
from contact_planner_interfaces.msg import GaitPlan
from contact_planner_interfaces.srv import PlanGait

REPAIR_N = 4  # the node's repair_evaluations here: a repair of few MuJoCo rollouts


@pytest.fixture(scope="module")
def service(ros, start_node_module):
    proc = start_node_module("planner_node", {"grid": 11, "robots": ["hexapod"], "repair_evaluations": REPAIR_N},
                             client=ros, service="plan_gait")
    got, plans = [], {}
    ros.node.create_subscription(JointTrajectory, "joint_trajectory", got.append, 10)
    ros.node.create_subscription(GaitPlan, "planned_gait", lambda m: plans.__setitem__(m.gait_id, m),
                                 gait_plan_qos())
    client = ros.node.create_client(PlanGait, "plan_gait")
    ros.wait_until(lambda: ros.node.count_publishers("/joint_trajectory") > 0, 10, "the trajectory publisher")

    def call(**fields):
        return ros.call(client, PlanGait.Request(**fields), timeout=120.0)

    wait_for_atlas(ros, call, "hexapod")
    return call, got, proc, plans


def wait_for_atlas(ros, call, robot, timeout=180.0):
    """Ask until the robot's atlas is ready (the node answers 'building' meanwhile, never blocks)."""
    seen = []

    def ready():
        r = call(robot=robot, direction="lateral", contact_switches=2)
        seen.append(r.message)
        assert r.success or "building" in r.message, r.message
        return r.success
    ros.wait_until(ready, timeout, f"the {robot} atlas", poll=0.2)
    return seen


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


TRUE = dict(robot="hexapod", direction="lateral", contact_switches=2, field_model="true", samples=24,
            max_rotation=0.05)  # coarse: 24 path samples, 2 switches (a few seconds for the segment table)


def test_true_model_plan_equals_the_offline_simulation_and_the_driver_accepts_it(service):
    from contact_planner.core.gait import Gait, cycle_sequence
    from contact_planner.core.robot import load_robot
    from contact_planner.model.simulate import simulate_gait
    from hexapod_driver.config import load_driver_config
    from hexapod_driver.motion import validate_trajectory
    from hexapod_driver.trajectory_msg import from_msg

    call, got, proc, _ = service
    resp = call(**TRUE)
    assert resp.success, resp.message
    assert "se2_dp" in resp.message and resp.dy_bl > 0.1 and abs(resp.dtheta_rad) <= 0.05 + 1e-9
    gait = Gait.from_dict(json.loads(resp.gait_json))
    assert gait.field_model == "true" and len(resp.switch_indices) == 2
    sim = simulate_gait(load_robot("hexapod"), cycle_sequence(gait, None, 1)).per_cycle  # as `simulate --gait`
    assert (resp.dx_bl, resp.dy_bl, resp.dtheta_rad) == pytest.approx((sim.dx_bl, sim.dy_bl, sim.dtheta_rad),
                                                                        abs=1e-4)
    assert resp.objective == pytest.approx(resp.dy_bl * load_robot("hexapod").body_length, rel=1e-3)
    names, times, positions = from_msg(resp.trajectory)
    validate_trajectory(names, times, positions, load_driver_config("hexapod"))  # raises with the driver's reason
    assert times[-1] >= 4.0  # the default 4 s cycle plus the switches

    stored = call(**TRUE, from_library=True)  # the plan above was stored in the gait library
    assert stored.success, stored.message
    assert list(stored.switch_indices) == list(resp.switch_indices)
    assert stored.dy_bl == pytest.approx(resp.dy_bl, abs=1e-12)
    assert json.loads(stored.gait_json)["notes"]["from_library"]


def test_verify_plays_the_plan_in_mujoco_and_answers_the_expected_cycle(service):
    """`verify`: the executed cycles in the MuJoCo world; the response's expected_* are its mean cycle, as in
    gait_json's `expected` and `verified` (an offline physics.verify run of the same gait agrees); the
    true model's physics defaults apply to a message that leaves max_rotation, stable and load_model at 0/empty."""
    import math

    from contact_planner.core.gait import Gait
    from contact_planner.core.robot import load_robot
    from contact_planner.physics.verify import verify

    call, got, proc, _ = service
    plain = call(robot="hexapod", direction="forward", contact_switches=4)
    assert plain.success and not plain.verified and math.isnan(plain.expected_dx_bl)
    assert "verified" not in json.loads(plain.gait_json)
    resp = call(robot="hexapod", direction="forward", contact_switches=4, verify=True)
    assert resp.success and resp.verified, resp.message
    out = json.loads(resp.gait_json)
    assert (resp.expected_dx_bl, resp.expected_dy_bl, resp.expected_dtheta_rad) == pytest.approx(
        (out["expected"]["dx_bl"], out["expected"]["dy_bl"], out["expected"]["dtheta_rad"]), abs=1e-12)
    assert (resp.dx_bl, resp.dy_bl) == pytest.approx((out["predicted"]["dx_bl"], out["predicted"]["dy_bl"]))
    assert resp.verify_max_tilt_deg == pytest.approx(out["verified"]["max_tilt_deg"])
    assert resp.verify_confirmed == out["verified"]["confirmed"] and "MuJoCo" in resp.message
    # the fast forward K 4 tips in MuJoCo (test_physics): what a ROS user gets is the repaired plan, upright
    rep = out["notes"]["mujoco_repair"]
    assert rep["original"]["problems"][0].startswith("tipped") and rep["steps"][0]["step"] == "stable re-plan"
    assert resp.verify_max_tilt_deg < 5.0 and not out["verified"]["tipped"] and "repaired" in resp.message
    assert all(s.get("candidates", 0) <= REPAIR_N for s in rep["steps"])  # the node's repair_evaluations
    offline = verify(load_robot("hexapod"), [Gait.from_dict(out)], 4.0, 0.4, 0.02)
    assert offline["per_cycle"]["dx_bl"] == pytest.approx(resp.expected_dx_bl, abs=1e-6)  # deterministic world
    true = call(**{**TRUE, "max_rotation": 0.0})  # the message's 0: the default bound
    assert true.success, true.message
    tm = json.loads(true.gait_json)["notes"]["true_model"]
    assert tm["loads"] == "static" and tm["rotation_bound"] == 0.05 and tm["stable_margin_m"] > 0.009
    assert abs(true.dtheta_rad) <= 0.05 + 1e-9
    off = call(**{**TRUE, "stable_off": True, "load_model": "equal"})
    assert off.success and json.loads(off.gait_json)["notes"]["true_model"]["stable_margin_m"] is None


def test_bad_true_model_requests_get_clear_errors_and_the_node_keeps_serving(service):
    call, got, proc, _ = service
    for fields, needle in ((dict(path="circle:200"), "leaves the joint limits"),
                           (dict(path="circle:20,80,0"), "leaves the joint limits"),
                           (dict(path="spiral:3"), "expected circle:R"),
                           (dict(path="circle:abc"), "numbers in degrees expected"),
                           (dict(path="circle:30", cycle_period_s=0.3), "servo speed at a 0.3 s cycle"),
                           (dict(pair=True), "pair: the true-model DP"),
                           (dict(objective="per-minute"), "objective"),
                           (dict(direction="lateral", from_library=True, contact_switches=4), "no library entry")):
        resp = call(**{**TRUE, **fields})
        assert not resp.success and needle in resp.message, (fields, resp.message)
        assert "internal error" not in resp.message and len(resp.message) < 400
    assert proc.alive()
    assert call(**TRUE).success


def test_requests_may_name_only_the_served_robots_and_errors_quote_no_file(service):
    call, got, proc, _ = service
    for robot in ("/etc/group", "/proc/self/status", "/proc/1/environ", "centipede", "../config/hexapod.yaml"):
        resp = call(robot=robot, direction="lateral", contact_switches=2)
        assert not resp.success and "unknown robot" in resp.message and "serves hexapod" in resp.message
        assert "root" not in resp.message and "Name:" not in resp.message and len(resp.message) < 200
    resp = call(direction="x" * 1_000_000, contact_switches=2)
    assert not resp.success and len(resp.message) < 400
    assert proc.alive()


def _param_clients(ros, node="planner_node"):
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters

    return (ros.node.create_client(GetParameters, f"/{node}/get_parameters"),
            ros.node.create_client(SetParameters, f"/{node}/set_parameters"),
            ros.node.create_client(DescribeParameters, f"/{node}/describe_parameters"))


def _set(ros, set_client, name, value):
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter as P

    msg = P(name, value=value).to_parameter_msg()
    return ros.call(set_client, SetParameters.Request(parameters=[Parameter(name=msg.name, value=msg.value)]),
                    timeout=10).results[0]


def test_parameters_have_descriptors_and_refuse_bad_values(ros, service):
    from rcl_interfaces.srv import DescribeParameters

    from contact_planner.ros.planner_node import PARAMS

    call, got, proc, _ = service
    get_c, set_c, desc_c = _param_clients(ros)
    desc = ros.call(desc_c, DescribeParameters.Request(names=list(PARAMS)), timeout=10).descriptors
    by = {d.name: d for d in desc}
    assert set(by) == set(PARAMS) and all(d.description for d in desc)
    assert by["robots"].read_only and by["preload"].read_only and not by["grid"].read_only
    assert by["trajectory_dt"].floating_point_range[0].to_value == 1.0 and by["grid"].integer_range
    for name, value, needle in (("trajectory_dt", -1.0, "trajectory_dt"), ("trajectory_dt", float("nan"), ""),
                                ("grid", 3, "at least 5"), ("grid", 100_000, ""), ("robot", "nope", "not served"),
                                ("robots", ["/etc"], "read-only"), ("trajectory_dt", "fast", "")):
        res = _set(ros, set_c, name, value)
        assert not res.successful and needle in res.reason, (name, value, res.reason)
    fine = call(direction="lateral", contact_switches=2, cycle_period_s=4.0, full_response=True)
    assert _set(ros, set_c, "trajectory_dt", 1).successful  # an integer for a float parameter
    coarse = call(direction="lateral", contact_switches=2, cycle_period_s=4.0, full_response=True)
    assert fine.success and coarse.success
    assert len(coarse.trajectory.points) < len(fine.trajectory.points) / 10  # the new spacing took effect
    assert _set(ros, set_c, "trajectory_dt", 0.02).successful
    assert proc.alive()


def _robot_yaml(tmp, name, edit):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "config" / "hexapod.yaml").read_text()
    text = edit(text.replace("name: hexapod", f"name: {name}", 1))
    (tmp / f"{name}.yaml").write_text(text)


def test_atlas_builds_in_the_background_and_the_node_answers_meanwhile(ros, start_node, tmp_path):
    from rcl_interfaces.srv import GetParameters

    _robot_yaml(tmp_path, "slowpod", lambda t: t.replace("grid: 21", "grid: 61"))
    proc = start_node("planner_node", {"robots": [str(tmp_path)], "robot": "slowpod"}, client=ros,
                      service="slow/plan_gait", log_name="planner_node_building",
                      extra_args=["-r", "__node:=slow_planner", "-r", "plan_gait:=slow/plan_gait"])
    client = ros.node.create_client(PlanGait, "slow/plan_gait")
    resp = ros.call(client, PlanGait.Request(direction="lateral", contact_switches=2), timeout=10)
    assert not resp.success and re.fullmatch(r"atlas for slowpod (building|queued for building): \d+ % done",
                                             resp.message), resp.message
    get_c, set_c, _ = _param_clients(ros, "slow_planner")
    for _ in range(3):  # parameter services answer while the atlas builds
        t0 = time.monotonic()
        got = ros.call(get_c, GetParameters.Request(names=["robot", "grid"]), timeout=5)
        assert got.values[0].string_value == "slowpod" and time.monotonic() - t0 < 5
    assert _set(ros, set_c, "trajectory_dt", 0.05).successful
    t0 = time.monotonic()
    assert proc.stop(timeout=8) == 0 and not proc.killed  # SIGTERM ends it mid-build
    assert time.monotonic() - t0 < 8


def test_a_trajectory_the_driver_would_refuse_is_not_answered_as_success(ros, start_node, tmp_path):
    # body joint servos limited to +-30 deg, the default gait circle reaches 60 deg
    _robot_yaml(tmp_path, "narrowpod", lambda t: t.replace(
        "direction: 1, min_deg: -90, max_deg: 90}", "direction: 1, min_deg: -30, max_deg: 30}"))
    start_node("planner_node", {"robots": [str(tmp_path / "narrowpod.yaml")], "robot": "narrowpod",
                                "grid": 11}, client=ros, service="narrow/plan_gait", log_name="planner_node_narrow",
               extra_args=["-r", "__node:=narrow_planner", "-r", "plan_gait:=narrow/plan_gait"])
    client = ros.node.create_client(PlanGait, "narrow/plan_gait")

    def call(**fields):  # a verified plan takes seconds (MuJoCo): asked once, not again after 5 s
        return ros.call(client, PlanGait.Request(**fields), timeout=120.0,
                        **({"resend_s": None} if fields.get("verify") else {}))

    msgs = []
    ros.wait_until(lambda: msgs.append(call(direction="lateral", contact_switches=2, publish=True)) or
                   "building" not in msgs[-1].message, 180, "the narrowpod atlas", poll=0.2)
    resp = msgs[-1]
    assert not resp.success and "driver would refuse" in resp.message and "body_joint" in resp.message


def test_a_bad_parameter_at_start_up_is_one_clear_line_and_exit_code_1(tmp_path):
    from ros_support import NodeProcess

    p = NodeProcess("planner_node", {"trajectory_dt": -5.0, "preload": False}, log_name="planner_node_bad_param")
    p.start()
    try:
        rc = p.proc.wait(30)
    finally:
        p.stop()
    assert rc == 1 and "failed to start" in p.log() and "trajectory_dt" in p.log()
    assert "Traceback" not in p.log()

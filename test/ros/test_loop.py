"""The closed loop end to end: real rclpy, driver_node through the real dynamixel-sdk on the bus that
sim_robot_node serves (its MuJoCo world's actuators are the servos; simulated motion capture),
evaluation_node and executor_node; goals through the execute_gait action. Short runs on a coarse grid.
`contact-planner loop` itself (the README's first command): test_loop_command.py (a file of its own, so that
this file's chain is stopped before the loop starts its own).
"""

import argparse
import math
import threading
import time
from pathlib import Path

import pytest
import yaml
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from contact_planner.ros.closed_loop import EMULATOR_NICE, SINGLE_THREADED_MATH, RunSpec, in_spin, offline_physics
from contact_planner_interfaces.action import ExecuteGait
from hexapod_driver.emulator import SIM_NODE_PARAMS
from hexapod_driver.robot_file import resolve_robot_path

ROOT = Path(__file__).resolve().parents[2]
POSE = "/vrpn_mocap/hexapod/pose"
# switches of 0.5 s: within the servos' speed. At 0.3 s the legs ask more than the driver's limit, and the command
# limiter, running on the driver's real-time control steps, made the run differ from the offline limiter at exact
# 50 Hz by 3.6-10.8 % (5 loop runs, 2026-12-25; at 0.5 s: 0.3-1.1 %, 3 runs)
GOAL = dict(robot="hexapod", direction="lateral", contact_switches=4, cycles=2, cycle_period_s=3.0,
            switch_duration_s=0.5)


def high_swing_robot(folder: Path) -> Path:
    """A copy of the hexapod (named hexapod_high_swing) whose legs swing to 70 deg; the driver's limit is 60."""
    data = yaml.safe_load(resolve_robot_path("hexapod").read_text())
    data["name"] = "hexapod_high_swing"
    for j in data["joints"]:
        if j["kind"] == "leg":
            j["swing_deg"], j["max_deg"] = 70.0, 80.0
    path = folder / "hexapod_high_swing.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def chain(ros, start_node_module, tmp_path_factory):
    link = tmp_path_factory.mktemp("bus") / "ax12"
    robots = ["hexapod", str(high_swing_robot(tmp_path_factory.mktemp("robots")))]
    env = SINGLE_THREADED_MATH
    # the executor first (as the loop does): its atlas is built before the bus runs beside it
    client = ActionClient(ros.node, ExecuteGait, "execute_gait")
    client.spin_executor = ros.executor  # goals are sent from its thread (see closed_loop.in_spin)
    procs = [start_node_module("executor_node", {"grid": 11, "robots": robots}, ready=client.server_is_ready,
                               timeout=120, env=env)]
    # the simulated robot serves the bus (its MuJoCo actuators are the servos), as `contact-planner loop` runs
    # it; stopped after the driver (the driver's shutdown policy needs the bus)
    # (the bus and the driver at a higher priority, as the loop runs them)
    procs.append(start_node_module("sim_robot_node", {"robot": "hexapod", "pose_topic": POSE, "engine": "mujoco",
                                                      "bus_link": str(link), **SIM_NODE_PARAMS["sim_robot_node"]},
                                   client=ros, topic=POSE, env=env, nice=EMULATOR_NICE))
    procs.append(start_node_module("driver_node", {"port": str(link), **SIM_NODE_PARAMS["driver_node"]},
                                   client=ros, topic="joint_states", nice=EMULATOR_NICE))
    procs.append(start_node_module("evaluation_node", {"robot": "hexapod", "pose_topic": POSE,
                                                       **SIM_NODE_PARAMS["evaluation_node"]},
                                   client=ros, topic="gait_evaluation", env=env))
    joints = []
    ros.node.create_subscription(JointState, "joint_states", joints.append, qos_profile_sensor_data)
    try:
        yield client, joints
    finally:
        for p in reversed(procs):  # the driver before the simulated robot that serves its bus
            p.stop()


def run_goal(client, cancel_after_feedback: int | None = None, timeout: float = 120.0, **fields):
    feedback, got = [], threading.Event()

    def on_fb(msg):
        feedback.append(msg.feedback)
        got.set()

    fut = in_spin(client.spin_executor, client.send_goal_async, ExecuteGait.Goal(**fields), feedback_callback=on_fb)
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(60.0), "no answer to the goal"
    handle = fut.result()
    assert handle.accepted
    if cancel_after_feedback is not None:
        deadline = time.monotonic() + timeout
        while len([f for f in feedback if f.state in ("running", "finished")]) < cancel_after_feedback \
                and time.monotonic() < deadline:
            got.wait(0.1)
            got.clear()
        in_spin(client.spin_executor, handle.cancel_goal_async)
    rfut = in_spin(client.spin_executor, handle.get_result_async)
    done2 = threading.Event()
    rfut.add_done_callback(lambda _f: done2.set())
    assert done2.wait(timeout), "no result"
    return rfut.result().result, feedback


def test_action_executes_and_measured_cycles_agree_with_the_offline_physics(chain, ros):
    """The MuJoCo world behind the bus, measured through its capture, against an offline MuJoCo run of
    the same set-points (the quasi-static cycles are reported beside them)."""
    client, _ = chain
    def subscribers():  # once the graph names them all (the evaluation's is there from its start)
        names = {i.node_name for i in ros.node.get_subscriptions_info_by_topic("/joint_states")}
        return names if "evaluation_node" in names and "_NODE_NAME_UNKNOWN_" not in names else None
    subs = ros.wait_until(subscribers, 15, "the joint_states subscribers' names")
    assert "sim_robot_node" not in subs, subs  # it serves the bus: it reads its own joints
    r, feedback = run_goal(client, **GOAL)
    n_valid = sum(m.valid for m in r.measured)
    # success exactly when every cycle was measured valid (a cycle the CPU-starved capture missed fails the goal)
    assert r.success == (n_valid == 2) and f"measured {n_valid} valid" in r.message, r.message
    cycles = [f for f in feedback if f.state in ("running", "finished")]
    assert [f.cycle_index for f in cycles] == [1, 2] and all(f.has_measurement for f in cycles)
    assert all(math.isfinite(f.tracking_error_rad) for f in cycles)
    assert {"approaching", "moving"} <= {f.state for f in feedback}
    assert len(r.simulated) == 2 and len(r.measured) == 2
    # every cycle is reported; one the (simulated, CPU-starved) capture missed says why, and is left out
    assert all(m.valid or m.reason for m in r.measured)
    physics = offline_physics(argparse.Namespace(robot="hexapod", period=GOAL["cycle_period_s"],
                                                 switch_duration=GOAL["switch_duration_s"]),
                              RunSpec("lateral", "lateral", False, GOAL["contact_switches"], GOAL["cycles"]),
                              r.gait_json)
    assert physics is not None and len(physics) == 2
    pairs = [(p, m) for p, m in zip(physics, r.measured, strict=True) if m.valid]
    assert pairs, [m.reason for m in r.measured]
    for p, m in pairs:  # lateral travel, as the offline run goes
        assert math.copysign(1, m.dy_bl) == math.copysign(1, p["dy_bl"])
    # the mean measured cycle within 10 % of the offline run's (the driver's ramps, the approach, scheduling)
    ms = [sum(v) / len(pairs) for v in zip(*[(m.dx_bl, m.dy_bl) for _, m in pairs], strict=True)]
    ps = [sum(v) / len(pairs) for v in zip(*[(p["dx_bl"], p["dy_bl"]) for p, _ in pairs], strict=True)]
    assert math.hypot(ms[0] - ps[0], ms[1] - ps[1]) <= 0.10 * math.hypot(*ps), (ps, ms)


def test_cancel_mid_run_stops_the_robot_and_returns_partial_results(chain):
    client, joints = chain
    r, feedback = run_goal(client, cancel_after_feedback=1, **{**GOAL, "cycles": 4})
    assert not r.success and r.message.startswith("canceled"), r.message
    assert 1 <= len(r.measured) < 4 and len(r.simulated) == 4
    time.sleep(1.5)  # stopped: after its ramp the driver holds; the reported joints stay put
    n = len(joints)
    time.sleep(1.0)
    still = [list(m.position) for m in joints[n:]]
    assert len(still) >= 3 and max(abs(a - b) for a, b in zip(still[0], still[-1], strict=True)) < 0.01


def test_rejected_gait_fails_with_the_drivers_reason(chain):
    client, _ = chain
    # the executor plans for a copy of the robot whose legs swing to 70 deg; the driver's limit is 60 deg
    r, feedback = run_goal(client, **{**GOAL, "robot": "hexapod_high_swing"})
    assert not r.success and "rejected" in r.message and "leg_" in r.message, r.message
    assert not [f for f in feedback if f.state in ("running", "finished")]

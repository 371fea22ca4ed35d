"""The interfaces: a PlanGait request round-trips an rclpy service; units, frames and the README's examples."""

import re
import threading
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from contact_planner_interfaces.srv import PlanGait


def test_plan_gait_round_trip_through_an_rclpy_service():
    rclpy.init()
    try:
        server = rclpy.create_node("plan_gait_echo_server")
        client_node = rclpy.create_node("plan_gait_echo_client")
        seen = []

        def handle(req, resp):
            seen.append((req.robot, req.direction, req.contact_switches))
            resp.success = req.contact_switches >= 0
            resp.message = f"{req.robot}/{req.direction}/{req.contact_switches}"
            return resp

        server.create_service(PlanGait, "plan_gait_echo", handle)
        client = client_node.create_client(PlanGait, "plan_gait_echo")
        executor = SingleThreadedExecutor()
        executor.add_node(server)
        executor.add_node(client_node)
        spin = threading.Thread(target=executor.spin, daemon=True)
        spin.start()
        assert client.wait_for_service(timeout_sec=10.0)
        req = PlanGait.Request(robot="hexapod", direction="lateral", contact_switches=6)
        future = client.call_async(req)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(10.0)
        resp = future.result()
        assert resp.success and resp.message == "hexapod/lateral/6"
        assert seen == [("hexapod", "lateral", 6)]
        executor.shutdown()
        server.destroy_node()
        client_node.destroy_node()
    finally:
        rclpy.try_shutdown()


IFACE = Path(__file__).resolve().parent.parent / "contact_planner_interfaces"


def _fields(path: Path):
    """(name, comment, all names) of every field line of an interface file (continuation comments joined)."""
    out = []
    for line in path.read_text().splitlines():
        body, _, comment = line.partition("#")
        parts = body.split()
        if len(parts) >= 2 and "=" not in parts[1] and not line.startswith(" "):
            out.append([parts[1], comment])
        elif not parts and comment and line.startswith(" ") and out:
            out[-1][1] += " " + comment
    return out


@pytest.mark.parametrize("path", sorted(p.relative_to(IFACE).as_posix() for p in IFACE.glob("*/*.*") if
                                        p.suffix in (".msg", ".srv", ".action")))
def test_every_body_length_field_says_bl_or_has_metres_beside_it(path):
    """REP-103: metres beside body lengths, or a note in the field that says BL."""
    fields = _fields(IFACE / path)
    names = {n for n, _ in fields}
    for name, comment in fields:
        if name.endswith("_bl"):
            assert "BL" in comment or name[:-3] + "_m" in names, (path, name)


def test_path_spec_degrees_beside_max_rotation_radians_and_publish_moves_the_robot():
    for path in ("srv/PlanGait.srv", "action/PlanGaitLong.action"):
        f = dict(_fields(IFACE / path))
        assert "DEGREES" in f["path"] and "rad" in f["max_rotation"] and "degrees" in f["max_rotation"], path
    assert "MOVES THE ROBOT" in dict(_fields(IFACE / "srv/PlanGait.srv"))["publish"]


def test_cycle_displacements_name_their_frame():
    from contact_planner.execution.evaluation import CycleReport
    from contact_planner.ros.evaluation_node import cycle_message
    from contact_planner.ros.messages import cycle_msg
    from contact_planner_interfaces.msg import CycleDisplacement

    assert CycleDisplacement.FRAME_ID == "cycle_start"
    m = cycle_msg("1.000000000", 0, {"dx_bl": 0.1, "dy_bl": 0.0, "dtheta_rad": 0.0}, None)
    assert m.header.frame_id == CycleDisplacement.FRAME_ID
    r = CycleReport(gait_id="g", index=0, start=1.0, end=2.0, dx_bl=0.1, dy_bl=0.0, dtheta_rad=0.0,
                    predicted=(0.1, 0.0, 0.0), valid=True)
    assert cycle_message(r).header.frame_id == CycleDisplacement.FRAME_ID


def test_readme_plans_with_plan_gait_and_moves_with_execute_gait():
    readme = (IFACE.parent / "README.md").read_text()
    calls = readme.split("ros2 service call /plan_gait")[1:]
    assert calls and not any("publish: true" in c.split("```")[0] for c in calls)
    for action in ("/execute_gait", "/plan_gait_long"):
        assert re.search(rf"ros2 action send_goal (--feedback )?{action} ", readme), action

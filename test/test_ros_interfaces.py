"""The built interfaces package with the real rclpy: a PlanGait request round-trips a service."""

import threading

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

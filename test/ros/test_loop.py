"""The closed loop end to end: real rclpy, driver_node through the real dynamixel-sdk on the bus that
sim_robot_node serves (its MuJoCo world's actuators are the servos; simulated motion capture),
evaluation_node and executor_node; goals through the execute_gait action. Short runs on a coarse grid.
`contact-planner loop` itself (the README's first command) is run once, short, and interrupted once.
"""

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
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


def _loop_cmd(*extra):
    return [sys.executable, "-m", "contact_planner.cli", "loop", "--direction", "lateral", "--no-pair",
            "--switches", "4", "--cycles", "2", "--period", "3", "--switch-duration", "0.5", "--grid", "11",
            "--repair-evaluations", "0", "--no-frames", *extra]  # verified in MuJoCo, not straightened (the
    # executor tests repair: test_executor_node; the default 24 candidates cost about 30 s of CPU here)


def test_the_loop_command_prints_the_table_and_exits_0(tmp_path):
    """... and records the run: `evaluate RUN` re-evaluates it offline to the live evaluation's cycles."""
    runs = tmp_path / "runs"
    out = subprocess.run(_loop_cmd("--log-dir", str(tmp_path), "--record-dir", str(runs)), capture_output=True,
                         text=True, timeout=300, env=dict(os.environ), stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out.stdout
    assert "predicted (BL, BL, rad)" in text and re.search(r"^\s+mean\s", text, re.M)
    assert "MuJoCo offline (BL, BL, rad)" in text and "planned and played in MuJoCo" in text, text  # verified
    agree = float(re.search(r"\|difference\| = ([0-9.]+)%", text).group(1))
    assert agree < 10.0, text
    assert not _alive(tmp_path)
    assert "[mujoco refine]" not in (tmp_path / "executor_node.log").read_text()  # --repair-evaluations 0
    record = Path(re.search(r"run record: (\S+)", text).group(1))
    assert record.parent == runs and (record / "summary.json").is_file()
    ev = subprocess.run([sys.executable, "-m", "contact_planner.cli", "evaluate", str(record), "--json"],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    offline = json.loads(ev.stdout)
    live = json.loads((record / "summary.json").read_text())["cycles"]  # the gait_evaluation messages
    assert len(offline["cycles"]) == len(live) == 2
    for a, b in zip(offline["cycles"], live, strict=True):
        assert a["valid"] == b["valid"] and a["index"] == b["index"]
        for k in ("dx_bl", "dy_bl", "dtheta_rad"):
            assert a[k] == pytest.approx(b[k], abs=1e-6), (k, a, b)
    # the printed measured column is those cycles
    rows = [ln.split() for ln in text.splitlines() if ln.split()[:1] in (["1"], ["2"]) and len(ln.split()) >= 13]
    assert len(rows) == 2, text  # cycle, then predicted, quasi-static, MuJoCo offline, measured (3 each)
    for cols, b in zip(rows, live, strict=True):
        assert [float(v) for v in cols[10:13]] == pytest.approx([b["dx_bl"], b["dy_bl"], b["dtheta_rad"]], abs=6e-4)
    listing = subprocess.run([sys.executable, "-m", "contact_planner.cli", "runs", str(runs)], capture_output=True,
                             text=True, timeout=60)
    assert record.name in listing.stdout and "1 run records" in listing.stdout, listing.stdout


def test_ctrl_c_cancels_stops_every_process_and_leaves_torque_off(tmp_path):
    p = subprocess.Popen(_loop_cmd("--cycles", "4", "--log-dir", str(tmp_path), "--no-record"), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=dict(os.environ), stdin=subprocess.DEVNULL)
    lines = []
    try:
        deadline = time.monotonic() + 240
        for line in p.stdout:
            lines.append(line)
            if "cycle 1/4" in line or time.monotonic() > deadline:
                break
        assert any("cycle 1/4" in s for s in lines), "".join(lines)
        p.send_signal(signal.SIGINT)
        rest, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    text = "".join(lines) + rest
    assert p.returncode == 130, text
    assert "cancelling the goal" in text and "stopping the nodes" in text
    assert not _alive(tmp_path)
    assert "servos after shutdown: torque off on all 8 servos" in text


def _alive(log_dir: Path) -> list[int]:
    """Pids the loop recorded that are still running."""
    pids = [int(s) for s in (log_dir / "pids").read_text().split()]
    return [pid for pid in pids if Path(f"/proc/{pid}").exists()
            and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]


CONFIRMED = ROOT / "config" / "gaits" / "hexapod-lateral-mujoco.json"


def test_a_stored_gait_replays_through_the_loop_beside_its_offline_physics(tmp_path):
    """`loop --gait FILE`: the stored gait MuJoCo confirms is replayed (not planned), measured, and put beside
    the offline MuJoCo run of the same set-points; upright (no TIPPED) and sideways as stored."""
    cmd = [sys.executable, "-m", "contact_planner.cli", "loop", "--gait", str(CONFIRMED), "--cycles", "1",
           "--grid", "11", "--log-dir", str(tmp_path), "--no-record"]  # the replay plans nothing: a coarse atlas
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=dict(os.environ),
                         stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out.stdout
    assert "hexapod-lateral-mujoco: 6 switches, 1 cycles" in text and "MuJoCo offline (BL, BL, rad)" in text, text
    row = next(ln.split() for ln in text.splitlines() if ln.split()[:1] == ["1"] and "tilt" in ln)
    assert "TIPPED" not in row and float(row[8]) > 0.45 and float(row[11]) > 0.45, text  # dy: offline, measured
    frames = sorted((tmp_path / "frames" / "hexapod-lateral-mujoco").glob("frame_*.png"))  # of the offline run
    assert len(frames) == 8 and all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in frames), frames
    assert not _alive(tmp_path)


def test_loop_gait_files_are_read_with_a_clear_error(tmp_path):
    from contact_planner.ros.closed_loop import gait_run

    spec = gait_run(str(CONFIRMED), 3)
    assert (spec.direction, spec.switches, spec.cycles, spec.pair) == ("lateral", 6, 3, False)
    assert json.loads(spec.gait_json)["robot"] == "hexapod"
    bad = tmp_path / "bad.json"
    cases = (("{", "cannot read a gait"), ('{"robot": "hexapod"}', "not a gait file"), ("[]", "not a gait"))
    for text, needle in cases:
        bad.write_text(text)
        with pytest.raises(ValueError, match=needle) as e:
            gait_run(str(bad), 1)
        assert str(bad) in str(e.value)
    with pytest.raises(ValueError, match="cannot read"):
        gait_run(str(tmp_path / "missing.json"), 1)
    both = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--gait", str(CONFIRMED),
                           "--direction", "forward"], capture_output=True, text=True, timeout=60)
    assert both.returncode == 2 and "--gait replays stored gaits" in both.stderr, both.stderr


def test_the_loops_runs_plan_on_the_true_model_by_default_and_pairs_only_on_a_fast_one():
    """Default runs: lateral then forward on the true model (single gaits: it plans no partner); a fast
    model keeps the paper's lateral pair; --pair with the true model is refused with the reason."""
    from contact_planner.cli.args import build_parser
    from contact_planner.cli.commands import COMMANDS
    from contact_planner.ros.closed_loop import runs_from_args

    def runs(*argv):
        return [(r.label, r.direction, r.pair, r.field_model) for r in
                runs_from_args(build_parser(COMMANDS).parse_args(["loop", *argv]))]

    def verified(*argv):
        return [r.verify for r in runs_from_args(build_parser(COMMANDS).parse_args(["loop", *argv]))]

    assert runs() == [("lateral", "lateral", False, "true"), ("forward", "forward", False, "true")]
    assert verified() == [True, True] and verified("--verify", "none") == [False, False]
    assert runs("--model", "potential") == [("lateral pair", "lateral", True, "potential"),
                                            ("forward", "forward", False, "potential")]
    assert runs("--model", "potential", "--no-pair")[0] == ("lateral", "lateral", False, "potential")
    assert runs("--direction", "lateral") == [("lateral", "lateral", False, "true")]
    assert runs("--direction", "lateral", "--model", "line") == [("lateral pair", "lateral", True, "line")]
    with pytest.raises(ValueError, match="true model plans single gaits"):
        runs("--pair")
    from contact_planner.execution.calibration import DEFAULT_REQUESTED, TRUE_REQUESTED
    from contact_planner.ros.closed_loop import requested_specs

    def requested(*argv):
        return [(r.label, r.field_model, r.verify) for r in
                requested_specs(build_parser(COMMANDS).parse_args(["loop", "--calibrate", *argv]))]

    assert requested() == [(g.label, "true", False) for g in TRUE_REQUESTED]  # re-planned on the loop's model
    assert requested("--model", "line") == [(g.label, "line", False) for g in DEFAULT_REQUESTED]
    bad = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--direction", "lateral", "--pair"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--pair: the true model plans single gaits" in bad.stderr, bad.stderr


def test_the_loops_repair_budget_reaches_the_executor_and_a_bad_one_is_refused():
    from contact_planner.cli.args import build_parser
    from contact_planner.cli.commands import COMMANDS
    from contact_planner.planning.request import MAX_REPAIR_EVALUATIONS
    from contact_planner.ros.closed_loop import executor_params, loop_runs

    def parse(*argv):
        return build_parser(COMMANDS).parse_args(["loop", *argv])

    assert "repair_evaluations" not in executor_params(parse())  # the node's default
    assert executor_params(parse("--repair-evaluations", "0"))["repair_evaluations"] == 0
    assert executor_params(parse("--repair-evaluations", "7", "--grid", "11")) == {
        "robots": ["hexapod"], "robot": "hexapod", "record_dir": executor_params(parse())["record_dir"],
        "pose_topic": "/vrpn_mocap/hexapod/pose", "record_evaluation": executor_params(parse())["record_evaluation"],
        "grid": 11, "repair_evaluations": 7}
    for n in (-1, MAX_REPAIR_EVALUATIONS + 1):
        assert "--repair-evaluations takes a count" in loop_runs(parse("--repair-evaluations", str(n)))
    bad = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--repair-evaluations", "-1"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--repair-evaluations takes a count in 0..1000, got -1" in bad.stderr, bad.stderr

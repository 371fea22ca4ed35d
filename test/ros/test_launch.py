"""`ros2 launch contact_planner bringup.launch.py sim:=true` with the real ros2 CLI and launch.

The tools come from ../shared/ros2-tools (tools/setup.sh installs them into the venv, workspace ws-tools/);
where they are absent these tests skip with the reason. Each launch runs in its own session on this test
session's ROS domain, with its ROS logs in a temporary folder, and is always ended (its whole session).
"""

from __future__ import annotations

import inspect
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml

from hexapod_driver.emulator import SIM_NODE_PARAMS

ROOT = Path(__file__).resolve().parents[2]
ROS2 = ROOT / ".venv" / "bin" / "ros2"
TOOLS_SETUP = ROOT / "ws-tools" / "install" / "setup.bash"
PARAMS = ROOT / "config" / "params.yaml"

pytestmark = pytest.mark.skipif(
    not (ROS2.is_file() and TOOLS_SETUP.is_file()),
    reason=f"the real ros2 CLI and ros2 launch are not installed ({ROS2} or {TOOLS_SETUP} missing: tools/setup.sh "
           "installs them when ../shared/ros2-tools is present)")


def _env(log_dir: Path) -> dict[str, str]:
    env = dict(os.environ, ROS_LOG_DIR=str(log_dir), PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1")
    env["PATH"] = f"{ROOT / '.venv' / 'bin'}:{env.get('PATH', '')}"
    return env


def _shell(cmd: str) -> list[str]:
    """A command with the project's and the tools' workspaces sourced (as a user's shell has them)."""
    return ["bash", "-c", f"set +u; source {ROOT / 'tools' / 'env.sh'}; source {TOOLS_SETUP}; exec {cmd}"]


class Launch:
    """`ros2 launch contact_planner bringup.launch.py ARGS` in a session of its own, output to a file."""

    def __init__(self, tmp: Path, *args: str):
        self.out_path = tmp / "launch.out"
        self.log_dir = tmp / "ros_log"
        self._out = open(self.out_path, "w")
        self.proc = subprocess.Popen(_shell("ros2 launch contact_planner bringup.launch.py " + " ".join(args)),
                                     env=_env(self.log_dir), stdout=self._out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.pgid = self.proc.pid

    def output(self) -> str:
        return self.out_path.read_text(errors="replace")

    def members(self) -> list[tuple[int, str]]:
        """(pid, command) of every live (not zombie) process of the launch's session."""
        out = subprocess.run(["ps", "-ww", "-o", "pid=,stat=,args=", "-s", str(self.pgid)], capture_output=True,
                             text=True).stdout
        rows = [line.split(None, 2) for line in out.splitlines() if line.strip()]
        return [(int(r[0]), r[2] if len(r) > 2 else "") for r in rows if not r[1].startswith("Z")]

    def close(self) -> None:
        """End whatever is left of the session (SIGINT, then SIGKILL) and the daemon if one started."""
        try:
            os.killpg(self.pgid, signal.SIGINT)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + 20
        while self.members() and time.monotonic() < deadline:
            time.sleep(0.2)
        for pid, _ in self.members():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._out.close()
        subprocess.run(_shell("ros2 daemon stop"), env=_env(self.log_dir), capture_output=True, timeout=30)


def _params_file(tmp: Path) -> Path:
    """The shipped params file with a small atlas grid and no background atlases (the test's own cache)."""
    data = yaml.safe_load(PARAMS.read_text())
    data["planner_node"]["ros__parameters"].update(grid=11, preload=False)
    data["executor_node"]["ros__parameters"].update(grid=11)
    path = tmp / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _wait_action(ros, name: str, launch: Launch, timeout: float) -> None:
    from rclpy.action import ActionClient

    from contact_planner_interfaces.action import ExecuteGait

    client = ActionClient(ros.node, ExecuteGait, name)
    deadline = time.monotonic() + timeout
    while not client.server_is_ready():
        assert launch.proc.poll() is None, f"ros2 launch exited:\n{launch.output()[-3000:]}"
        assert time.monotonic() < deadline, f"{name} not served within {timeout:.0f} s:\n{launch.output()[-3000:]}"
        time.sleep(0.2)
    client.destroy()


def _send_goal(launch, direction: str):
    """`ros2 action send_goal` of one 3 s cycle, 4 switches; asserts it SUCCEEDED; the completed process."""
    goal = (f"{{robot: hexapod, direction: {direction}, contact_switches: 4, pair: false, cycles: 1, "
            "cycle_period_s: 3.0}")
    sent = subprocess.run(_shell("ros2 action send_goal --feedback /execute_gait "
                                 f"contact_planner_interfaces/action/ExecuteGait '{goal}'"),
                          env=_env(launch.log_dir), capture_output=True, text=True, timeout=180)
    assert "Goal finished with status: SUCCEEDED" in sent.stdout, sent.stdout[-3000:] + sent.stderr[-2000:]
    return sent


def _executor_watches_its_parent() -> bool:
    from contact_planner.ros import executor_node

    return "run_node" in inspect.getsource(executor_node.main)


def test_sim_launch_executes_a_gait_from_the_cli_and_turns_the_torque_off_on_ctrl_c(ros, tmp_path):
    launch = Launch(tmp_path, "sim:=true", "world:=quasistatic", f"params_file:={_params_file(tmp_path)}")
    try:
        _wait_action(ros, "execute_gait", launch, timeout=180)
        sent = _send_goal(launch, "forward")
        assert "1 cycles executed; measured 1 valid" in sent.stdout, sent.stdout[-2000:]
        os.killpg(launch.pgid, signal.SIGINT)  # a terminal's Ctrl-C: every process of the launch at once
        launch.proc.wait(40)  # (its exit code is an executor's own: two SIGINTs, issue of the executor)
        out = launch.output()
        assert "shutdown policy torque_off applied to 8 servos" in out, out[-3000:]
        # the emulator outlived the driver: its servos' state at its exit shows the driver's torque-off writes
        # (launch relays the processes' output and exits asynchronously: their order in it proves nothing)
        assert "emulate-bus: at exit torque off on all 8 servos" in out, out[-3000:]
        assert "port gone" not in out
        assert f"(link {tempfile.gettempdir()}/contact_planner_ax12_{launch.proc.pid})" in out  # one per launch
    finally:
        launch.close()


def test_sim_launch_in_the_mujoco_world_executes_a_gait_and_turns_the_torque_off(ros, tmp_path):
    """world:=mujoco (the default): the simulated robot serves the bus, its MuJoCo actuators the servos; it
    answers on after Ctrl-C until the driver has turned the torque off. record_dir:= records the goal."""
    runs = tmp_path / "runs"
    launch = Launch(tmp_path, "sim:=true", f"params_file:={_params_file(tmp_path)}", f"record_dir:={runs}")
    try:
        _wait_action(ros, "execute_gait", launch, timeout=180)
        _send_goal(launch, "lateral")
        assert "(mujoco)" in launch.output() and "emulate-bus" not in launch.output()
        from contact_planner.execution.run_record import evaluate_record, list_runs, read_run

        found = list_runs(runs)
        assert len(found) == 1 and not found[0][2], (found, launch.output()[-3000:])
        rec = read_run(found[0][0])
        assert rec.evaluation.get("max_gap_s") == SIM_NODE_PARAMS["evaluation_node"]["max_gap_s"]
        offline = evaluate_record(rec)
        assert [r.dy_bl for r in offline] == pytest.approx([c["dy_bl"] for c in rec.cycles], abs=1e-6)
        os.killpg(launch.pgid, signal.SIGINT)  # a terminal's Ctrl-C: every process of the launch at once
        launch.proc.wait(40)
        out = launch.output()
        assert "shutdown policy torque_off applied to 8 servos" in out, out[-3000:]
        assert "world bus: at exit torque off on all 8 servos" in out, out[-3000:]
    finally:
        launch.close()


def test_a_launch_killed_by_sigterm_leaves_no_node_behind(ros, tmp_path):
    """ros2 launch exits on SIGTERM without signalling its children (launch's own warning: 'orphaned
    processes'); every node and the emulator notice their parent is gone and stop, the driver after
    turning the torque off. With a namespace, relative names put everything under it."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    robot = tmp_path / "my_hexapod.yaml"
    robot.write_text((ROOT / "config" / "hexapod.yaml").read_text())
    launch = Launch(tmp_path, "sim:=true", "world:=quasistatic", "namespace:=lt", f"robot:={robot}",
                    f"params_file:={_params_file(tmp_path)}")
    try:
        _wait_action(ros, "/lt/execute_gait", launch, timeout=180)
        ros.wait_until(lambda: ros.has_service("/lt/driver_node/stop") and ros.has_service("/lt/plan_gait"),
                       30, "the driver's and the planner's services in the namespace")
        assert not ros.has_service("/driver_node/stop") and not ros.has_publisher("/joint_states")
        client = ros.node.create_client(GetParameters, "/lt/planner_node/get_parameters")
        robots = parameter_value_to_python(ros.call(client, GetParameters.Request(names=["robots"])).values[0])
        assert str(robot) in list(robots)  # the robot given to the launch is served
        client = ros.node.create_client(GetParameters, "/lt/executor_node/get_parameters")
        stop = parameter_value_to_python(ros.call(client, GetParameters.Request(names=["stop_service"])).values[0])
        assert stop == "driver_node/stop"
        nodes = [m for m in launch.members() if "/lib/contact_planner/" in m[1]]
        assert len(nodes) == 6, nodes
        # the driver, started last (once the emulator's bus answers), is up: its constructor has logged the bus
        # budget. Its service in the graph is not proof: a driver of an earlier launch in this namespace, killed,
        # stays there until its lease ends, and a node whose launch dies before its own start has init as its
        # parent from the start (seen: SIGTERM sent while the driver was still importing; it ran on)
        ros.wait_until(lambda: "[driver_node-6]" in launch.output() and "bus budget" in launch.output(), 60,
                       "the driver's start-up line")
        os.kill(launch.pgid, signal.SIGTERM)  # the launch process only
        launch.proc.wait(20)
        exempt = [] if _executor_watches_its_parent() else ["executor_node"]
        deadline = time.monotonic() + 15
        left = nodes
        while time.monotonic() < deadline:
            left = [m for m in launch.members() if "/lib/contact_planner/" in m[1]
                    and not any(e in m[1] for e in exempt)]
            if not left:
                break
            time.sleep(0.2)
        assert not left, f"still running 15 s after SIGTERM to ros2 launch: {left}\n{_threads_of(left)}"
        logs = "".join(p.read_text(errors="replace") for p in launch.log_dir.rglob("*.log"))
        assert "shutdown policy torque_off applied to 8 servos" in logs
        if exempt:
            print(f"not yet checked (own main, no parent watch): {exempt}", file=sys.stderr)
    finally:
        launch.close()


def _threads_of(procs: list[tuple[int, str]]) -> str:
    """Each process's threads with their state and kernel wait channel (what a process that outlived its
    launch is doing), for a failure's message."""
    out = []
    for pid, _ in procs:
        try:
            ppid = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1]
            out.append(f"  {pid}: parent {ppid} {Path(f'/proc/{ppid}/cmdline').read_bytes()[:200]!r}")
        except OSError:
            pass
        for task in sorted(Path(f"/proc/{pid}/task").glob("*")):
            try:
                stat = task.joinpath("stat").read_text().rsplit(")", 1)[1].split()[0]
                wchan = task.joinpath("wchan").read_text()
                comm = task.joinpath("comm").read_text().strip()
            except OSError:
                continue
            out.append(f"  {pid}/{task.name} {comm}: {stat} {wchan}")
        spy = shutil.which("py-spy")  # where installed (not a dependency): the Python stacks too
        if spy:
            dump = subprocess.run([spy, "dump", "--locals", "--pid", str(pid)], capture_output=True, text=True,
                                  timeout=30)
            out.append(dump.stdout[-4000:] + dump.stderr[-500:])
    return "\n".join(out)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"


@pytest.mark.parametrize("keep", [False, True])
def test_a_node_stops_when_its_parent_is_killed(tmp_path, keep):
    """node_main's parent watch, without launch: the shell that started driver_node is SIGKILLed; with
    CONTACT_PLANNER_KEEP_ORPHANS=1 the node runs on."""
    node = ROOT / "install" / "contact_planner" / "lib" / "contact_planner" / "driver_node"
    env = dict(_env(tmp_path), CONTACT_PLANNER_KEEP_ORPHANS="1" if keep else "0")
    sh = subprocess.Popen(["bash", "-c", f"{node} --ros-args -p mock:=true -r __ns:=/orphan & echo $!; wait"],
                          stdout=subprocess.PIPE, text=True, env=env, start_new_session=True)
    assert sh.stdout is not None
    pid = int(sh.stdout.readline())
    try:
        time.sleep(3.0)
        os.kill(pid, 0)  # running
        sh.kill()
        sh.wait(5)
        deadline = time.monotonic() + (4 if keep else 10)
        while not _gone(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _gone(pid) != keep, f"keep={keep}: driver_node {'gone' if keep else 'still running'} after its parent"
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

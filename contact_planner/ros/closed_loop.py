"""`contact-planner loop`: the whole closed loop in one command, without `ros2 launch`.

Starts the chain as subprocesses on a ROS domain of its own (localhost only): `executor_node` (the
`execute_gait` action), `sim_robot_node`, `driver_node` on the emulated AX-12A bus through the real
dynamixel-sdk, and `evaluation_node`. `--world` chooses the simulated robot: `mujoco` (default: the
rigid-body world of the robot YAML, whose actuators serve the emulated bus themselves; the loop then also
plays the executed set-points through an offline MuJoCo run and shows its cycles, tilt and tipping beside
the quasi-static ones) or `quasistatic` (the emulator `contact-planner emulate-bus --link`, and the
planner's own model stepped on the joint angles the driver reports). The runs are planned on `--model`
(default `true`: lateral, then forward) and, with `--verify mujoco` (the default), played and repaired in
MuJoCo by the executor before they move. Then it executes each run through the action and prints, per
gait, the predicted, offline-simulated and measured displacement per cycle and their means. With
`--hardware` it talks to the real port and the motion-capture topic on the shell's ROS domain and starts
neither the emulator nor the simulated robot.

Every executed gait is recorded by the executor (`--record-dir`, default log/runs; execution.run_record)
and the record's folder printed. `--probe` runs the probe set (execution.calibration.PROBE_SET) and
identifies the model from its records (execution.identify, and the MuJoCo world: physics.world_fit;
`--identify`; the calibrated YAML in --calibrated-out);
`--calibrate` also runs the requested gaits before (held out of the fit) and after re-planning them on
the calibrated model (the executor restarted on it) and prints a before/after table. `--world-robot`
gives the simulated robot its own robot YAML (physics the planner is not told).

Ctrl-C (or SIGTERM) cancels the running goal (the driver ramps to hold), then
stops the nodes in order, the driver last of them (it applies its
`shutdown_policy`), then the emulator. Logs: `log/loop/<process>.log`, the
processes' ids in `log/loop/pids`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from contact_planner.core.robot import load_robot
from contact_planner.execution import identify as idf
from contact_planner.execution.calibration import (
    DEFAULT_REQUESTED,
    PROBE_MARGIN_M,
    PROBE_SET,
    TRUE_MARGIN_M,
    TRUE_REQUESTED,
    comparison_table,
    fit_models,
    gait_row,
)
from contact_planner.execution.executed_plan import build_execution, result_from_json
from contact_planner.execution.run_record import RunRecordError, find_record, read_run
from contact_planner.planning.request import DEFAULT_REPAIR_EVALUATIONS, FIELD_MODELS, MAX_REPAIR_EVALUATIONS
from contact_planner.reports.loop_table import motion_check, table
from contact_planner.ros.processes import Child, free_domain, node_exe, ros_args
from hexapod_driver import ax12
from hexapod_driver.bus import BusError, DynamixelBus
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EMULATED_LATENCY_TIMER_MS, EMULATED_NICE, SIM_NODE_PARAMS

ROOT = Path(__file__).resolve().parents[2]  # the repository (source tree)
AGREEMENT = 0.10  # measured vs offline-simulated mean cycle, relative to the simulated displacement
EMULATOR_NICE = EMULATED_NICE  # emulator and driver: the emulated servos answer within the reply wait when loaded
# the nodes' settings on the emulated bus and the simulated capture: hexapod_driver.emulator.SIM_NODE_PARAMS
# numpy's BLAS in every node on one thread: a planner or simulator burst leaves a core to the bus
SINGLE_THREADED_MATH = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class RunSpec:
    """One gait to execute: the action goal's plan fields."""

    label: str
    direction: str
    pair: bool
    switches: int
    cycles: int
    stable: bool = False
    stable_margin: float = 0.0
    gait_json: str = ""  # non-empty: replay this gait (the goal's gait_json) instead of planning
    field_model: str = ""  # the goal's field_model (request.FIELD_MODELS; "": the request's default)
    verify: bool = False  # the goal's verify: the plan played and repaired in MuJoCo before it runs


@dataclass
class RunOutcome:
    spec: RunSpec
    result: Any = None  # ExecuteGait.Result
    feedback: list = field(default_factory=list)
    error: str = ""
    agreement: float | None = None
    physics: list[dict] | None = None  # offline MuJoCo run of the executed set-points, per cycle
    record: Path | None = None  # the run record the executor wrote


def probe_specs() -> list[RunSpec]:
    """The probe set (execution.calibration.PROBE_SET) as the loop's runs."""
    return [RunSpec(g.label, g.direction, g.pair, g.switches, g.cycles, g.stable, g.stable_margin) for g in PROBE_SET]


def requested_specs(args: argparse.Namespace) -> list[RunSpec]:
    """The gaits `--calibrate` re-plans (on the loop's --model; not repaired in MuJoCo, so that the table
    compares the model's own predictions): the asked one (statically stable, as the probes), else the default
    set (calibration.TRUE_REQUESTED on the true model, DEFAULT_REQUESTED on a fast one)."""
    fm = getattr(args, "model", "")
    margin = TRUE_MARGIN_M if fm == "true" else PROBE_MARGIN_M
    if args.direction:
        return [RunSpec(s.label, s.direction, s.pair, s.switches, s.cycles, True, margin, field_model=fm)
                for s in runs_from_args(args)]
    return [RunSpec(g.label, g.direction, g.pair, g.switches, g.cycles, g.stable, g.stable_margin,
                    field_model=g.field_model if fm == "true" else fm)
            for g in (TRUE_REQUESTED if fm == "true" else DEFAULT_REQUESTED)]


def gait_run(path: str, cycles: int) -> RunSpec:
    """A stored gait file (Gait JSON, as config/gaits holds) as a run that replays it; ValueError naming the
    file when it cannot be read as one (the executor checks the gait itself, field by field)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"--gait {path}: cannot read a gait: {exc}") from None
    if not isinstance(d, dict) or not isinstance(d.get("direction"), str) or \
            not isinstance(d.get("switch_indices"), list):
        raise ValueError(f"--gait {path}: not a gait file (expected a Gait JSON object with direction and "
                         "switch_indices, as config/gaits holds)")
    return RunSpec(Path(path).stem, d["direction"], False, len(d["switch_indices"]), cycles,
                   gait_json=json.dumps(d))


def runs_from_args(args: argparse.Namespace) -> list[RunSpec]:
    """The runs the arguments ask for: stored gaits (--gait), one --direction, else lateral then forward.
    With the true model (--model true, the default) single gaits; with a fast model (potential, line) the
    lateral run is the gait pair unless --no-pair. ValueError for --pair with the true model (no partner)."""
    if getattr(args, "gait", None):
        return [gait_run(p, args.cycles) for p in args.gait]
    fm = getattr(args, "model", "")
    verify = getattr(args, "verify", "none") == "mujoco"
    if fm == "true" and args.pair:
        raise ValueError("--pair: the true model plans single gaits (no partner); --model potential plans pairs")
    if args.direction:
        pair = args.pair if args.pair is not None else (fm != "true" and args.direction != "forward")
        label = f"{args.direction}{' pair' if pair else ''}"
        return [RunSpec(label, args.direction, pair, args.switches, args.cycles, field_model=fm, verify=verify)]
    pair = fm != "true" and args.pair is not False
    lateral = RunSpec("lateral pair" if pair else "lateral", "lateral", pair, args.switches, args.cycles,
                      field_model=fm, verify=verify)
    return [lateral, RunSpec("forward", "forward", False, args.switches, args.cycles, field_model=fm, verify=verify)]


# ---------------------------------------------------------------------------- the chain
def robot_name(robot: str) -> str:
    """The name goals use for the loop's robot (a package robot's name, or the `name` of its YAML)."""
    return load_robot(robot).name


def evaluation_params(args: argparse.Namespace) -> dict[str, Any]:
    """evaluation_node's parameters in the loop (the run records keep them: `evaluate` re-evaluates alike)."""
    ev: dict[str, Any] = {"robot": args.robot, "pose_topic": args.mocap_topic, "up_axis": args.up_axis}
    if not args.hardware:
        ev.update(SIM_NODE_PARAMS["evaluation_node"])
    return ev


def sim_robot_params(args: argparse.Namespace) -> dict[str, Any]:
    """sim_robot_node's parameters in the loop: its robot is --world-robot's YAML when given (physics the planner
    is not told), else the planner's."""
    world = getattr(args, "world_robot", None) or args.robot
    return {"robot": world, "pose_topic": args.mocap_topic, "up_axis": args.up_axis,
            **SIM_NODE_PARAMS["sim_robot_node"], "engine": args.world}


def start_executor(args: argparse.Namespace, env: dict[str, str], log_dir: Path) -> Child:
    """The executor first: it loads (or builds) the atlas before the bus runs beside it."""
    return Child("executor_node", [node_exe("executor_node"), *ros_args(executor_params(args))], env, log_dir)


def executor_params(args: argparse.Namespace) -> dict[str, Any]:
    """executor_node's parameters in the loop: this robot only, the run records, --grid, --repair-evaluations."""
    exe: dict[str, Any] = {"robots": [args.robot], "robot": robot_name(args.robot)}  # served: this robot only
    if getattr(args, "record_dir", ""):
        ev = {k: v for k, v in evaluation_params(args).items() if k not in ("robot", "pose_topic")}
        exe.update({"record_dir": str(args.record_dir), "pose_topic": args.mocap_topic,
                    "record_evaluation": f"'{json.dumps(ev)}'"})  # a YAML string, not a mapping
    if args.grid:
        exe["grid"] = args.grid
    if getattr(args, "repair_evaluations", None) is not None:
        exe["repair_evaluations"] = args.repair_evaluations
    return exe


def start_chain(args: argparse.Namespace, env: dict[str, str], log_dir: Path) -> tuple[list[Child], Child | None]:
    """The emulator (unless --hardware), driver, simulated robot and evaluation; returns (nodes, emulator)."""
    ids = [c.servo_id for c in load_driver_config(args.robot).joints]
    emulator = None
    port = args.port
    sim = sim_robot_params(args)
    if not args.hardware and args.world == "mujoco":
        # the simulated robot serves the bus: its MuJoCo actuators are the servos the driver commands
        link = log_dir / "ax12_bus"
        if link.is_symlink():
            link.unlink()
        emulator = Child("sim_robot_node", [node_exe("sim_robot_node"), *ros_args({**sim, "bus_link": str(link)})],
                         env, log_dir, nice=EMULATOR_NICE)
        deadline = time.monotonic() + 60.0
        while not link.exists():
            if not emulator.alive() or time.monotonic() > deadline:
                emulator.wait(2)
                raise RuntimeError(f"the simulated robot's bus did not start:\n{emulator.tail()}")
            time.sleep(0.05)
        port = str(link)
    elif not args.hardware:
        link = log_dir / "ax12_bus"
        emulator = Child("emulator", [sys.executable, "-m", "contact_planner.cli", "emulate-bus",
                                      "--ids", ",".join(map(str, ids)), "--link", str(link)], env, log_dir,
                         capture_stdout=True, nice=EMULATOR_NICE)
        assert emulator.proc.stdout is not None  # capture_stdout
        if not emulator.proc.stdout.readline().strip():  # the device path, printed once the bus answers
            emulator.wait(2)
            raise RuntimeError(f"the emulated bus did not start:\n{emulator.tail()}")
        port = str(link)
    drv = {"port": port, "robot": args.robot, "shutdown_policy": args.shutdown_policy,
           "feedback_rate": args.feedback_rate}
    if not args.hardware:
        drv.update(SIM_NODE_PARAMS["driver_node"])
    nodes = [Child("driver_node", [node_exe("driver_node"), *ros_args(drv)], env, log_dir,
                   nice=0 if args.hardware else EMULATOR_NICE)]
    ev = evaluation_params(args)
    if not args.hardware and args.world != "mujoco":
        nodes.append(Child("sim_robot_node", [node_exe("sim_robot_node"), *ros_args(sim)], env, log_dir))
    nodes.append(Child("evaluation_node", [node_exe("evaluation_node"), *ros_args(ev)], env, log_dir))
    return nodes, emulator


def stop_chain(nodes: list[Child], emulator: Child | None, say, args=None) -> None:
    """The nodes first (driver last: its shutdown policy needs the bus), then the emulator (or the
    simulated robot that serves the bus).

    On the emulated bus the servos' torque is read back once the driver has gone, and reported.
    """
    driver = [c for c in nodes if c.name == "driver_node"]
    others = [c for c in nodes if c.name != "driver_node"]
    for group in (others, driver):
        for c in group:
            c.signal(signal.SIGINT)
        for c in group:
            if c.wait(10.0) is None:
                say(f"{c.name} did not stop on SIGINT within 10 s: killed")
    if emulator is not None:
        if driver and args is not None and emulator.alive():
            say(f"loop: servos after shutdown: {servo_torque(args)}")
        emulator.signal(signal.SIGTERM)
        emulator.wait(5.0)


def servo_torque(args) -> str:
    """'torque off on all N servos' / which are on, read on the bus the driver has released."""
    joints = load_driver_config(args.robot).joints
    bus = DynamixelBus(str(Path(args.log_dir) / "ax12_bus"), latency_timer_ms=EMULATED_LATENCY_TIMER_MS)
    try:
        bus.open()
        on = [c.name for c in joints if bus.read(c.servo_id, ax12.TORQUE_ENABLE)[0]]
    except BusError as exc:
        return f"not read ({exc})"
    finally:
        bus.close()
    return f"torque off on all {len(joints)} servos" if not on else f"torque ON: {', '.join(on)}"


def chain_ready(node, args) -> dict:
    """What the graph shows once the chain is up: the driver, the evaluation, the (simulated) capture."""
    def pub(topic):
        return lambda: bool(node.get_publishers_info_by_topic(topic))

    want = {"driver joint_states": pub("/joint_states"),
            "driver on joint_trajectory": lambda: bool(node.get_subscriptions_info_by_topic("/joint_trajectory")),
            "driver execution_status": pub("/execution_status"),
            "evaluation (gait_evaluation)": pub("/gait_evaluation")}
    if not args.hardware:
        want["simulated motion capture"] = pub(args.mocap_topic)
    return want


def wait_ready(node, want: dict, nodes: list[Child], timeout: float, interrupted: threading.Event) -> None:
    """Until every condition holds; a process that exits meanwhile fails with its log's tail."""
    deadline = time.monotonic() + timeout
    while True:
        dead = [c for c in nodes if not c.alive()]
        if dead:
            c = dead[0]
            raise RuntimeError(f"{c.name} exited with {c.proc.returncode}:\n{c.tail()}")
        if interrupted.is_set():
            raise RuntimeError("interrupted")
        missing = [k for k, f in want.items() if not f()]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"not ready within {timeout:.0f} s: {', '.join(missing)} (logs in "
                               f"{nodes[0].log_path.parent})")
        time.sleep(0.1)


def in_spin(executor, fn, *args, timeout: float = 10.0, **kwargs):
    """Call fn on the executor's spin thread and return its value.

    rclpy's ActionClient registers a request's future only after sending it, so a
    response that the spin thread handles first is dropped; calls made on the
    spin thread itself cannot be overtaken.
    """
    task = executor.create_task(lambda: fn(*args, **kwargs))
    done = threading.Event()
    task.add_done_callback(lambda _t: done.set())
    if not done.wait(timeout):
        raise RuntimeError(f"the ROS executor did not run {getattr(fn, '__name__', fn)} within {timeout:g} s")
    return task.result()


def execute(node, client, spec: RunSpec, args, say, interrupted: threading.Event, executor=None) -> RunOutcome:
    """One goal through the action; prints one line per cycle of feedback."""
    from contact_planner_interfaces.action import ExecuteGait  # type: ignore[attr-defined]

    out = RunOutcome(spec)
    goal = ExecuteGait.Goal(robot=robot_name(args.robot), direction=spec.direction, contact_switches=spec.switches,
                            pair=spec.pair, cycles=spec.cycles, cycle_period_s=args.period,
                            switch_duration_s=args.switch_duration, stable=spec.stable,
                            stable_margin=float(spec.stable_margin), gait_json=spec.gait_json,
                            field_model=spec.field_model, verify=spec.verify)

    def on_feedback(msg):
        f = msg.feedback
        out.feedback.append(f)
        if f.state.startswith("capture stopped"):
            say(f"  at {f.elapsed_s:5.1f} s: {f.state}")
        if f.state not in ("running", "finished"):  # progress (planning, approaching, moving): not printed
            return
        c = f.last_cycle
        meas = (f"measured dx {c.dx_bl:+.3f} dy {c.dy_bl:+.3f} BL, dtheta {c.dtheta_rad:+.3f} rad"
                + ("" if c.valid else f" (invalid: {c.reason})")) if f.has_measurement else "no measurement"
        e = f.tracking_error_rad
        err = "" if math.isnan(e) else f", tracking error {math.degrees(e):.1f} deg"
        say(f"  cycle {f.cycle_index}/{spec.cycles} at {f.elapsed_s:5.1f} s: {meas}{err}")

    fut = in_spin(executor, client.send_goal_async, goal, feedback_callback=on_feedback)
    if not _wait_future(fut, 30.0, interrupted):
        out.error = "interrupted" if interrupted.is_set() else "the action server did not answer the goal"
        return out
    handle = fut.result()
    if not handle.accepted:
        out.error = "the action server rejected the goal (another goal running?)"
        return out
    rfut = in_spin(executor, handle.get_result_async)
    limit = spec.cycles * (args.period + 20 * args.switch_duration) + 120.0
    if not _wait_future(rfut, limit, interrupted):
        if interrupted.is_set():
            say("  interrupted: cancelling the goal (the driver ramps to hold)")
            cfut = in_spin(executor, handle.cancel_goal_async)
            _wait_future(cfut, 5.0, None)
            _wait_future(rfut, 10.0, None)
            out.error = "interrupted"
        else:
            out.error = f"no result within {limit:.0f} s"
        if rfut.done():
            out.result = rfut.result().result
        return out
    out.result = r = rfut.result().result
    bad = [m for m in r.measured if not m.valid]
    if not r.success:
        out.error = r.message
    elif len(r.measured) - len(bad) < spec.cycles:  # completed = executed and every cycle measured
        why = f" (cycle {bad[0].cycle_index + 1}: {bad[0].reason})" if bad else ""
        out.error = f"{len(r.measured) - len(bad)} of {spec.cycles} cycles measured{why}"
    else:
        out.error = motion_check(r.simulated, r.measured)
    return out


def offline_physics(args: argparse.Namespace, spec: RunSpec, gait_json: str,
                    strip_dir: Path | None = None) -> list[dict]:
    """The executed set-points (the result's gait at the loop's timing, through the driver's command limiter
    at its control rate) in an offline MuJoCo run: per cycle dx, dy (BL), dtheta (rad) in the cycle's start
    frame, max tilt (deg), tipped. With `strip_dir`, eight PNG frames of the run spread over it go there.
    ValueError when the gait JSON cannot be executed (executed_plan.result_from_json says why)."""
    from contact_planner.physics.driven import driven_trajectory  # deferred: mujoco
    from contact_planner.physics.rollout import rollout  # deferred: mujoco

    robot = load_robot(getattr(args, "world_robot", None) or args.robot)  # the world the loop ran in
    ex = build_execution(robot, result_from_json(robot, gait_json), cycles=spec.cycles,
                         cycle_period_s=args.period, switch_duration_s=args.switch_duration)
    rec = None
    if strip_dir is not None:
        from contact_planner.physics.video import FrameRecorder  # deferred: mujoco

        rec = FrameRecorder(fps=2.0)
    run = rollout(robot, driven_trajectory(robot, ex.trajectory), frames=rec)  # the goals as the driver writes them
    if rec is not None and strip_dir is not None:
        try:
            rec.write_strip(strip_dir)
        finally:
            rec.close()
    return [{**c.displacement.to_dict(), "max_tilt_deg": c.max_tilt_deg, "tipped": c.tipped} for c in run.cycles]


def _wait_future(fut, timeout: float, interrupted: threading.Event | None) -> bool:
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    end = time.monotonic() + timeout
    while not done.is_set():
        if interrupted is not None and interrupted.is_set():
            return False
        if time.monotonic() > end:
            return False
        done.wait(0.1)
    return True


# ---------------------------------------------------------------------------- the command
def _run_all(args: argparse.Namespace, runs: list[RunSpec], outcomes: list[RunOutcome], client_side: tuple,
             nodes: list, env: dict, log_dir: Path, interrupted: threading.Event, say) -> None:
    """cmd_loop's runs in turn on the ready chain (each reported as it ends, its outcome appended to `outcomes`),
    then the probe or calibration phase when asked; stops at an interrupt. client_side: (node, action client,
    executor) of the loop's own ROS node."""
    node, client, executor = client_side

    def run_one(spec: RunSpec) -> RunOutcome:
        say(f"\n{args.robot} {spec.label}: {spec.switches} switches, {spec.cycles} cycles")
        out = execute(node, client, spec, args, say, interrupted, executor)
        outcomes.append(out)
        report_run(out, args, log_dir, say)
        return out

    for spec in runs:
        if interrupted.is_set():
            break
        run_one(spec)
    if (args.probe or args.calibrate) and not interrupted.is_set():
        restart = partial(restart_executor, args=args, env=env, log_dir=log_dir, node=node, client=client,
                          interrupted=interrupted)
        calibration_phase(args, runs, outcomes, nodes, restart, run_one, interrupted, log_dir, say)


def cmd_loop(args: argparse.Namespace) -> int:
    import rclpy  # first: importing it may re-execute this process (the ROS wheels' bootstrap)
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from contact_planner_interfaces.action import ExecuteGait  # type: ignore[attr-defined]

    def say(msg: str) -> None:
        print(msg, flush=True)

    runs = loop_runs(args)
    if isinstance(runs, str):
        print(f"contact-planner loop: error: {runs}", file=sys.stderr)
        return 2
    n_runs = len(runs) + (len(runs) - len(probe_specs()) if args.calibrate else 0)
    env, domain = loop_environment(args)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    mode = f"hardware: port {args.port}, motion capture {args.mocap_topic}" if args.hardware else \
        f"emulated AX-12A bus, simulated robot ({args.world} world) and motion capture"
    say(f"loop: {args.robot} on ROS domain {domain} ({mode}); logs in {log_dir}/")

    interrupted, spin_stop = threading.Event(), threading.Event()
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, lambda *_: interrupted.set())
    nodes, emulator, outcomes = [], None, []
    t_start = time.monotonic()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = executor = spin = None
    try:
        nodes = [start_executor(args, env, log_dir)]
        node = rclpy.create_node("contact_planner_loop", context=context)
        client = ActionClient(node, ExecuteGait, "execute_gait")
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin = threading.Thread(target=lambda: _spin(executor, context, spin_stop), daemon=True)
        spin.start()
        wait_ready(node, {"execute_gait action (atlas loaded)": client.server_is_ready}, nodes, args.ready_timeout,
                   interrupted)
        more, emulator = start_chain(args, env, log_dir)
        nodes += more
        (log_dir / "pids").write_text(" ".join(str(c.proc.pid) for c in [*nodes, emulator] if c) + "\n")
        wait_ready(node, chain_ready(node, args), nodes + ([emulator] if emulator else []), args.ready_timeout,
                   interrupted)
        say(f"loop: chain ready in {time.monotonic() - t_start:.1f} s")
        _run_all(args, runs, outcomes, (node, client, executor), nodes, env, log_dir, interrupted, say)
    except RuntimeError as exc:
        say(f"loop: FAILED: {exc}")
        outcomes.append(RunOutcome(runs[0], error=str(exc)))
    finally:
        say("loop: stopping the nodes (driver: shutdown policy " + args.shutdown_policy + ")")
        interrupted.set()
        spin_stop.set()
        _close_client(spin, executor, node, context)
        stop_chain(nodes, emulator, say, args)
        for s, h in old.items():
            signal.signal(s, h)
    return loop_exit_code(outcomes, n_runs, time.monotonic() - t_start, say)


def _close_client(spin: threading.Thread | None, executor, node, context) -> None:
    """The loop's own client node: its spin thread joined (its stop event set), executor, node and context
    shut down."""
    if spin is not None:
        spin.join(5.0)
    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()
    context.try_shutdown()


def calibration_phase(args: argparse.Namespace, runs: list[RunSpec], outcomes: list[RunOutcome], nodes: list[Child],
                       restart: Callable[..., Child], run_one: Callable[[RunSpec], RunOutcome],
                       interrupted: threading.Event, log_dir: Path, say: Callable[[str], None]) -> None:
    """After the probe runs (the first len(probe_specs()) outcomes): identify; with --calibrate, the executor
    again on the calibrated robot (nodes[0] replaced), the requested runs re-planned on it, the before/after table."""
    n = len(probe_specs())
    cal_path = identify_phase(args, outcomes[:n], outcomes[n:], log_dir, say)
    if not args.calibrate or interrupted.is_set():
        return
    nodes[0] = restart(nodes[0], robot_path=cal_path)
    before = outcomes[n:]
    after = [run_one(RunSpec(f"calibrated {s.label}", s.direction, s.pair, s.switches, s.cycles, s.stable,
                             s.stable_margin, field_model=s.field_model))
             for s in runs[n:] if not interrupted.is_set()]
    say("\n" + calibration_report(args, cal_path, before, after))


def loop_runs(args: argparse.Namespace) -> list[RunSpec] | str:
    """The runs the loop executes (probes first with --probe / --calibrate), or the reason the arguments are
    refused (the command exits 2 with it)."""
    if args.cycles < 1:
        raise ValueError(f"--cycles must be >= 1, got {args.cycles}")
    n = getattr(args, "repair_evaluations", None)
    if n is not None and not 0 <= n <= MAX_REPAIR_EVALUATIONS:
        return f"--repair-evaluations takes a count in 0..{MAX_REPAIR_EVALUATIONS}, got {n}"
    if getattr(args, "gait", None) and (args.probe or args.calibrate or args.direction):
        return "--gait replays stored gaits: it goes with neither --direction, --probe nor --calibrate"
    try:
        runs = runs_from_args(args)
    except ValueError as exc:
        return str(exc)
    if args.probe or args.calibrate:
        if not args.record_dir:
            return "--probe and --calibrate identify the model from the run records: drop --no-record"
        runs = probe_specs() + (requested_specs(args) if args.calibrate else [])
    return runs


def report_run(out: RunOutcome, args: argparse.Namespace, log_dir: Path, say: Callable[[str], None]) -> None:
    """After a run: the offline MuJoCo run of its set-points (in the simulated MuJoCo world), its table, its
    run record, its failure; the outcome gets `physics`, `agreement` and `record`."""
    spec = out.spec
    if out.result is not None and len(out.result.simulated):
        r = out.result
        if args.world == "mujoco" and not args.hardware:
            strip = log_dir / "frames" / spec.label.replace(" ", "-") if args.frames else None
            try:  # a replayed gait is not echoed in the result: the spec holds it
                out.physics = offline_physics(args, spec, r.gait_json or spec.gait_json, strip_dir=strip)
            except ValueError as exc:  # the table then compares with the quasi-static cycles: say why
                say(f"  no offline MuJoCo run of the executed gait: {exc}")
                strip = None
            if strip is not None:
                say(f"  frames of the offline MuJoCo run: {strip}/frame_00.png ...")
        text, agree = table(out)
        say(f"{args.robot} {spec.label} (gait {r.gait_id}): {r.message}")
        say(text)
        out.agreement = agree
    if out.result is not None and args.record_dir:
        out.record = find_record(args.record_dir, out.result.gait_id)
        say(f"  run record: {out.record}" if out.record else
            f"  no run record for gait {out.result.gait_id} in {args.record_dir} (see executor_node.log)")
    if out.error:
        say(f"{args.robot} {spec.label}: FAILED: {out.error}")


def loop_environment(args: argparse.Namespace) -> tuple[dict[str, str], int]:
    """The environment of the loop's processes and its ROS domain: the shell's on hardware, else a free one
    of its own with localhost-only discovery; also set in this process (its client node joins it)."""
    env = dict(os.environ)
    if args.hardware:
        domain = int(args.domain if args.domain is not None else env.get("ROS_DOMAIN_ID", "0") or 0)
    else:
        shell = env.get("ROS_DOMAIN_ID", "")
        domain = args.domain if args.domain is not None else free_domain({0, int(shell)} if shell.isdigit() else {0})
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env.pop("ROS_STATIC_PEERS", None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(SINGLE_THREADED_MATH)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})
    return env, domain


def loop_exit_code(outcomes: list[RunOutcome], n_runs: int, elapsed_s: float, say: Callable[[str], None]) -> int:
    """0 when all `n_runs` completed, 130 when interrupted, else 1; the summary line said."""
    completed = sum(1 for o in outcomes if not o.error and o.result is not None)
    if completed < n_runs:
        failed = [o for o in outcomes if o.error]
        why = failed[0].error.splitlines()[0] if failed else "interrupted"
        say(f"loop: {completed} of {n_runs} runs completed; first failure: {why}")
        return 130 if why == "interrupted" else 1
    say(f"loop: {n_runs} runs completed in {elapsed_s:.0f} s")
    return 0


IDENTIFY_MODELS = ("both", "quasi-static", "mujoco")  # `loop --identify`: which models the probe runs calibrate


def fit_models_of(name: str) -> list[idf.FitModel]:
    """The models `--identify NAME` fits in turn: the planner's quasi-static one, the MuJoCo world, or both."""
    if name == "quasi-static":
        return [idf.QUASI_STATIC]
    from contact_planner.physics.world_fit import WORLD  # deferred: mujoco

    return [WORLD] if name == "mujoco" else [idf.QUASI_STATIC, WORLD]


def identify_phase(args: argparse.Namespace, probes: list[RunOutcome], held: list[RunOutcome], log_dir: Path,
                   say) -> Path:
    """identify on the probe runs' records (the requested runs held out); the calibrated YAML's path."""
    try:
        recs = [read_run(o.record) for o in probes if o.record is not None]
        hold = [read_run(o.record) for o in held if o.record is not None]
        robot = load_robot(args.robot)
        fits, text = fit_models(robot, recs, hold, fit_models_of(getattr(args, "identify", "both")),
                                [str(o.record.name) for o in probes if o.record is not None],
                                Path(robot.source).read_text())
        out = Path(args.calibrated_out) if args.calibrated_out else log_dir / "calibrated.yaml"
        out.write_text(text)
    except (idf.IdentificationError, RunRecordError) as exc:
        raise RuntimeError(f"identify: {exc}") from None
    say("\nloop: identify on the probe runs" + (" (the requested runs held out)" if hold else "") + ":")
    for fit in fits:
        say(idf.format_fit(fit))
    say(f"loop: calibrated robot YAML: {out}")
    return out


def restart_executor(old: Child, args: argparse.Namespace, robot_path: Path, env: dict[str, str], log_dir: Path,
                     node, client, interrupted: threading.Event) -> Child:
    """The executor again, serving the calibrated robot (same name: the goals do not change)."""
    import copy

    old.signal(signal.SIGINT)
    old.wait(10.0)
    deadline = time.monotonic() + 10.0
    while client.server_is_ready() and time.monotonic() < deadline:  # the old server leaves the graph
        time.sleep(0.1)
    cal = copy.copy(args)
    cal.robot = str(robot_path)
    new = start_executor(cal, env, log_dir)
    wait_ready(node, {"execute_gait action (calibrated atlas loaded)": client.server_is_ready}, [new],
               args.ready_timeout, interrupted)
    return new


def calibration_report(args: argparse.Namespace, cal_path: Path, before: list[RunOutcome],
                       after: list[RunOutcome]) -> str:
    """The before/after table of the requested gaits (execution.calibration.comparison_table)."""
    rows_b, rows_a = [], []
    model, calibrated = load_robot(args.robot), load_robot(cal_path)
    world = next((m for m in fit_models_of(getattr(args, "identify", "both")) if m is not idf.QUASI_STATIC), None)
    for b, a in zip(before, after, strict=False):
        if b.record is None or a.record is None:
            continue
        rows_b.append(gait_row(b.spec, read_run(b.record), model, world))
        rows_a.append(gait_row(b.spec, read_run(a.record), calibrated, world))
    return "loop: before/after calibration (requested gaits; errors of the mean cycle):\n" + comparison_table(
        rows_b, rows_a)


def _spin(executor, context, stop: threading.Event) -> None:
    while context.ok() and not stop.is_set():
        executor.spin_once(timeout_sec=0.05)


def add_parser(sub) -> None:
    """Register `loop` on the CLI's subparsers."""
    lo = sub.add_parser("loop", help="the whole closed loop: emulated bus, driver, simulated robot, action, "
                                     "evaluation; tables of predicted, simulated and measured cycles")
    lo.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
    lo.add_argument("--direction", default=None,
                    help="one run in this direction (default: lateral, then forward)")
    lo.add_argument("--gait", action="append", default=None, metavar="FILE",
                    help="replay this stored gait instead of planning (Gait JSON; repeatable), e.g. the gaits "
                         "MuJoCo confirms: config/gaits/hexapod-lateral-mujoco.json, hexapod-forward-mujoco.json")
    lo.add_argument("--model", choices=FIELD_MODELS, default="true",
                    help="planning model: true (the default: static loads, a stability margin and a rotation "
                         "bound, gaits that stay upright in MuJoCo; seconds a plan) or a fast one (potential, "
                         "line: the paper's atlas models and their gait pairs, milliseconds, gaits that tip)")
    lo.add_argument("--verify", choices=("mujoco", "none"), default="mujoco",
                    help="mujoco (default): the executor plays each plan in the MuJoCo world first and repairs what "
                         "it does not confirm (a tipping plan re-planned stable, a turning one straightened; "
                         "seconds); none: execute the plan as planned")
    lo.add_argument("--repair-evaluations", type=int, default=None, metavar="N",
                    help="with --verify mujoco: MuJoCo candidates a repair may play to straighten a plan that "
                         f"turns (executor_node's repair_evaluations; default {DEFAULT_REPAIR_EVALUATIONS}, about "
                         "0.7 s each; 0: only the stable re-plan of a plan that tips)")
    lo.add_argument("--pair", dest="pair", action="store_true", default=None,
                    help="execute the gait pair (a fast --model)")
    lo.add_argument("--no-pair", dest="pair", action="store_false",
                    help="with a fast --model: the lateral run is a single gait, not the pair")
    lo.add_argument("--switches", type=int, default=6, help="contact switches per cycle")
    lo.add_argument("--cycles", type=int, default=5, help="cycles per run (the paper: 5)")
    lo.add_argument("--period", type=float, default=4.0, help="body motion per cycle, s")
    lo.add_argument("--switch-duration", type=float, default=0.4, help="per contact switch, s")
    _add_chain_options(lo)
    _add_identify_options(lo)
    lo.set_defaults(func=cmd_loop)


def _add_chain_options(lo) -> None:
    """`loop`'s options of the chain: the planner's grid, the world, the hardware, the nodes' logs and records."""
    lo.add_argument("--grid", type=int, default=None, help="atlas grid for the planner (default: robot YAML)")
    lo.add_argument("--world", choices=("mujoco", "quasistatic"), default="mujoco",
                    help="the simulated robot: the MuJoCo rigid-body world (default) or the quasi-static model")
    lo.add_argument("--hardware", action="store_true",
                    help="the real robot: --port and --mocap-topic, no emulator and no simulated robot")
    lo.add_argument("--port", default="/dev/ttyUSB0", help="servo bus device (with --hardware)")
    lo.add_argument("--mocap-topic", default="/vrpn_mocap/hexapod/pose",
                    help="geometry_msgs/PoseStamped of the robot's rigid body")
    lo.add_argument("--up-axis", default="z", choices=["z", "y"], help="motion capture's vertical axis")
    lo.add_argument("--feedback-rate", type=float, default=10.0,
                    help="driver reads per servo per second: the simulated robot's joint samples (default 10)")
    lo.add_argument("--shutdown-policy", default="torque_off", choices=["torque_off", "hold"],
                    help="what the driver leaves the servos in when the loop stops")
    lo.add_argument("--domain", type=int, default=None,
                    help="ROS domain (default: a free one; with --hardware the shell's ROS_DOMAIN_ID)")
    lo.add_argument("--ready-timeout", type=float, default=120.0, help="s to wait for the chain")
    lo.add_argument("--log-dir", default=str(ROOT / "log" / "loop"),
                    help="the nodes' logs, their process ids and the offline run's frames (default log/loop)")
    lo.add_argument("--record-dir", default=str(ROOT / "log" / "runs"),
                    help="run records (rosbag2 + summary.json) of every executed gait go here, one folder each "
                         "(default log/runs)")
    lo.add_argument("--no-record", dest="record_dir", action="store_const", const="",
                    help="write no run records")
    lo.add_argument("--no-frames", dest="frames", action="store_false",
                    help="write no PNG frames of the offline MuJoCo run (rendering them takes a few seconds a run)")


def _add_identify_options(lo) -> None:
    """`loop`'s options of the simulated robot's own physics and of the probe runs and identification."""
    lo.add_argument("--world-robot", default=None, metavar="FILE",
                    help="the simulated robot's own robot YAML (its physics: section may differ from --robot's: "
                         "values the planner is not told); default --robot")
    lo.add_argument("--probe", action="store_true",
                    help="run the probe set (execution.calibration.PROBE_SET: statically stable gaits forward, "
                         "lateral, 45 deg), record it and identify the model (--calibrated-out)")
    lo.add_argument("--calibrate", action="store_true",
                    help="probe set -> identify -> re-plan the requested gaits (--direction, else a default set) on "
                         "the calibrated model -> run them -> before/after table")
    lo.add_argument("--identify", choices=IDENTIFY_MODELS, default="both",
                    help="the models the probe runs calibrate: both (default: the planner's quasi-static model, "
                         "then the MuJoCo world behind plan's expected cycle: floor friction, head mass, servo "
                         "gain; about a minute more), quasi-static or mujoco")
    lo.add_argument("--calibrated-out", default=None, metavar="FILE",
                    help="the calibrated robot YAML (default <log-dir>/calibrated.yaml)")


"""Shared fixtures: a private atlas cache, ROS isolation for every ROS test, and the `slow` tier.

The README's test command (tools/test.sh) runs two tiers, side by side (the computation under SCHED_IDLE) or
one after the other (TIERS=in-turn): `realtime` (ROS nodes, the bus
emulator, anything with a wall-clock bound: REALTIME below) first in the CPU's queue, and the rest, pure
computation; each tier on two pytest-xdist workers (`--dist loadfile`: a file's tests in one worker, in
order, its module fixtures built once; the longest files first, LONGEST_FIRST). Each worker is a session of its
own here: its own ROS domain and node logs (log/<worker>/). The atlas cache is one per run
(CONTACT_PLANNER_TEST_CACHE, shared by tiers and workers; atomic writes), else one per session.
`slow` marks the ROS tests (everything under test/ros/ and every test using a ROS fixture) and the tests
named in SLOW_ELSEWHERE (each longer than about 5 s on a 2-core machine): `pytest -m "not slow"` is the
edit-test loop.

At import (before any rclpy.init) this session takes a ROS domain of its own (never the shell's
ROS_DOMAIN_ID, never 0, not held by another test session, no participant on it) with localhost-only
discovery, whatever the environment says: no test can reach a robot or another developer's nodes. It also
loads the nodes' Fast DDS profiles (hexapod_driver/fastdds_profiles.xml) unless the environment names a file.
Fixtures: `planner`, the hexapod's Planner at grid 11, one a session. ROS fixtures (helpers in ros_support.py):
- `ros`: a RosClient (private rclpy context, one client node spun in the background), module scope;
  `ros.node` creates publishers, subscriptions and clients, `ros.call(client, req)`, `ros.wait_until(...)`.
- `ros_function`: the same, function scope.
- `start_node`: factory `start_node("planner_node", {"grid": 11}, service="plan_gait")` -> NodeProcess,
  started, ready, and stopped (SIGTERM, wait, kill) when the test ends; `start_node_module` for module scope.
"""

import os
import re
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import LOG_DIR, NodeProcess, RosClient, isolate_ros_domain, stop_all_started  # noqa: E402

from hexapod_driver.node_main import use_dds_profiles  # noqa: E402

SHELL_ROS_DOMAIN_ID = os.environ.get("ROS_DOMAIN_ID")
ROS_DOMAIN_ID = isolate_ros_domain()
use_dds_profiles()  # the nodes' Fast DDS profiles for this process's own servers too (before any rclpy.init)


SLOW_ELSEWHERE = {  # file: test names (parametrised ones by their base name)
    "test_demo.py": {"test_demo_plays_a_planned_gait_on_the_emulated_bus",
                     "test_emulate_bus_link_names_the_pty_and_is_removed_at_exit"},
    "test_report.py": {"test_reproduce_writes_report_and_figures"},
    "test_physics.py": {"test_simulate_command_runs_both_engines_and_writes_a_video"},
    "test_cycle_sequence.py": {"test_every_entry_point_executes_the_same_sequence"},
    "test_path_refine.py": {"test_refinement_gains_travel_and_keeps_every_check"},
    "test_atlas.py": {"test_mirror_symmetry_of_connection_and_potentials", "test_cli_atlas_json_and_npz",
                      "test_mirror_symmetry_with_anisotropic_friction"},
    "test_constrained.py": {"test_heading_with_rotation_and_off_axis_bounds"},
    "test_driver_node.py": None,  # the whole file: driver_node processes
    "test_driver_trajectory_msg.py": {"test_every_planned_trajectory_passes_the_driver_after_the_message_round_trip"},
    "test_gait.py": {"test_objective_is_best_sum_of_gains_over_k_arcs", "test_cli_plan_with_constraints"},
    "test_approach.py": {"test_staged_approach_turns_the_robot_less_than_the_direct_one"},
    "test_physics_repair.py": {"test_default_fast_lateral_plan_goes_sideways_upright_in_mujoco",
                               "test_default_true_lateral_plan_turns_no_more_than_the_bound_in_mujoco",
                               "test_an_explicit_free_rotation_keeps_the_unbounded_plan"},
    "test_world_fit.py": {"test_the_world_fit_recovers_the_lab_physics_and_predicts_a_held_out_gait",
                          "test_the_command_fits_the_world_and_writes_a_physics_section"},
    "test_identify.py": {"test_identify_recovers_known_parameters_within_their_intervals",
                         "test_the_command_writes_a_robot_yaml_the_planner_accepts"},
    "test_calibration.py": {"test_the_loop_identifies_its_probe_runs_and_refuses_probing_without_records"},
    "test_physics_defaults.py": {
        "test_the_same_evaluation_budget_gives_the_same_gait_on_an_idle_and_a_loaded_machine",
        "test_planning_avoids_the_indeterminate_cells_never_leaving_them_to_the_tie_break"},
}


ROS_FIXTURES = {"ros", "ros_function", "start_node", "start_node_module"}
REALTIME_FOLDERS = {"ros", "driver", "cli"}  # nodes, the emulated bus on a pseudo-terminal, the demo on it
REALTIME_FILES = {  # a wall-clock bound in a test of the computation (a cancel, a latency, a servo's motion):
    # file: test names (None: the whole file); the searches in tests count evaluations, not seconds
    "test_plan_cancel.py": None, "test_planner_pool.py": None, "test_evaluation.py": None,
    "test_sim_robot.py": None, "test_approach.py": None,
    "test_request.py": {"test_the_work_of_a_request_is_bounded_before_computing"},
    "test_physics.py": {"test_world_bus_is_the_servo_chain_of_the_physics"},
}


LONGEST_FIRST = (  # files by their time, longest first (measured alone, each tier on two workers, 2026-12-25):
    # each tier's workers take whole files in this order (tools/test.sh turns off pytest-xdist's reordering by
    # test count), so that the last files to start are short ones and neither worker idles at the end;
    # the realtime tier's: 110-85 s the first three, 60-30 s the next seven (684 s in all);
    "test_loop_faults.py", "test_executor_node.py", "test_loop_command.py", "test_launch.py", "test_driver_node.py",
    "test_plan_long.py", "test_sim_robot.py", "test_node_signals.py", "test_planner_node.py", "test_loop.py",
    # the computation tier's: 70-45 s the first six, 30-15 s the next five (484 s in all)
    "test_physics_defaults.py", "test_report.py", "test_identify.py", "test_physics_repair.py",
    "test_calibration.py", "test_world_fit.py", "test_path_refine.py", "test_true_planning.py",
    "test_physics_refine.py", "test_physics.py", "test_se2_dp.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))  # stable: in order otherwise
    for item in items:
        path = Path(str(item.fspath))
        names = SLOW_ELSEWHERE.get(path.name, set())
        ros = path.parent.name == "ros" or ROS_FIXTURES & set(getattr(item, "fixturenames", ()))
        if ros or names is None or item.originalname in names:
            item.add_marker(pytest.mark.slow)
        timed = path.name in REALTIME_FILES and (REALTIME_FILES[path.name] is None
                                                 or item.originalname in REALTIME_FILES[path.name])
        if ros or path.parent.name in REALTIME_FOLDERS or timed:
            item.add_marker(pytest.mark.realtime)


@pytest.fixture(scope="session", autouse=True)
def _atlas_cache(tmp_path_factory):
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("CONTACT_PLANNER_TEST_CACHE"):  # tools/test.sh: one per run, both tiers
        cache = Path(os.environ["CONTACT_PLANNER_TEST_CACHE"])
        cache.mkdir(parents=True, exist_ok=True)
    elif os.environ.get("PYTEST_XDIST_WORKER"):  # the workers' base folders share a parent: one cache per run
        cache = root.parent / "atlas-cache"
        cache.mkdir(exist_ok=True)
    else:
        cache = tmp_path_factory.mktemp("atlas-cache")
    os.environ["CONTACT_PLANNER_CACHE"] = str(cache)
    os.environ.setdefault("MPLBACKEND", "Agg")
    yield


@pytest.fixture(scope="session")
def planner():
    """The hexapod's fast-model Planner on the coarse test grid (11 points an axis), one per session (per
    pytest-xdist worker): its atlas is built or read once, and its true-model planner keeps its tables
    between modules. Planning does not change it; a module that needs another planner defines its own."""
    from contact_planner.planning.planner import Planner

    return Planner("hexapod", grid=11)


@pytest.fixture(scope="module")
def ros():
    client = RosClient(f"test_client_{os.getpid()}")
    try:
        yield client
    finally:
        client.close()


@pytest.fixture
def ros_function():
    client = RosClient(f"test_client_fn_{os.getpid()}")
    try:
        yield client
    finally:
        client.close()


def _node_factory():
    started: list[NodeProcess] = []

    def start(executable, params=None, *, client=None, service=None, topic=None, ready=None, timeout=30.0,
              **kw):
        proc = NodeProcess(executable, params, **kw)
        started.append(proc)
        return proc.start(client, service=service, topic=topic, ready=ready, timeout=timeout)

    return start, started


@pytest.fixture
def start_node(request):
    start, started = _node_factory()
    try:
        yield start
    finally:
        for p in started:
            p.stop()
        keep_logs_of_failed(request, started)


@pytest.fixture(scope="module")
def start_node_module(request):
    start, started = _node_factory()
    failed_before = request.session.testsfailed
    try:
        yield start
    finally:
        for p in started:
            p.stop()
        if request.session.testsfailed > failed_before:
            keep_logs_of_failed(request, started, force=True)


def pytest_sessionfinish(session, exitstatus):
    stop_all_started()


_CALL_FAILED = pytest.StashKey[bool]()
NODE_LOG_TAIL = 6000  # characters of each node's log shown with a failed test


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when == "call":
        item.stash[_CALL_FAILED] = report.failed


def keep_logs_of_failed(request, procs, force: bool = False) -> None:
    """After a failed test: its nodes' logs (complete, the processes stopped) are printed (pytest shows them
    under "Captured stdout teardown") and copied to log/failed/<test>/, so a failure seen once in many runs
    can be read afterwards (force: a module-scoped fixture after a failure in its module)."""
    if not (force or request.node.stash.get(_CALL_FAILED, False)):
        return
    keep = LOG_DIR / "failed" / re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid)[-150:]
    keep.mkdir(parents=True, exist_ok=True)
    for p in procs:
        if p.log_path.is_file():
            shutil.copy(p.log_path, keep / p.log_path.name)
            print(f"----- {p.log_path.name} (last {NODE_LOG_TAIL} characters) -----\n{p.log(NODE_LOG_TAIL)}")

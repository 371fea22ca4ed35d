"""The common `main` of the project's nodes: bounded, signal-proof start-up, spin and shutdown.

`run_node(make_node, args)`:
- installs SIGINT and SIGTERM handlers first (rclpy's own are not installed): the first signal ends
  the spin within `POLL_S`, later ones are ignored (logged), so a second Ctrl-C from a launcher cannot
  interrupt the shutdown sequence (when run_node returns, both signals are ignored: the process is
  meant to exit);
- initialises rclpy, builds the node, spins it with a MultiThreadedExecutor (`threads` >= 2 workers: give
  long callbacks their own callback group and the parameter services stay responsive) or, for
  `threads=1`, a SingleThreadedExecutor (a node whose callbacks are all short and in one group: no
  thread hand-over, whose delays a loaded machine turns into seconds of late callbacks);
- a callback that raises is logged with its traceback and the node keeps spinning;
- a node with work to finish before it is destroyed (an action goal to cancel and answer) defines
  `on_stop_request() -> Callable[[], bool]`: called once after the signal, the executor keeps spinning
  while the returned callable says busy, for at most DRAIN_SHARE of `shutdown_timeout_s` from the signal;
- always calls `node.destroy_node()` (override it for a node's own cleanup: it runs once, after the
  spin stopped, with the context still up) and `rclpy.try_shutdown()`;
- loads the project's Fast DDS profiles (`use_dds_profiles`: a service's server waits up to 3 s, not
  0.1 s, for a just-discovered client before it answers) unless the environment names its own file;
- stops as on a signal when its parent process is gone (a launch killed with SIGKILL, or one whose
  SIGTERM did not reach its children): no node outlives the launch that started it
  (`CONTACT_PLANNER_KEEP_ORPHANS=1` keeps a node running, e.g. one started with `nohup ... &`);
- exits within `shutdown_timeout_s` of the signal whatever the node's constructor, a callback or a
  thread is doing (a watchdog armed by the signal calls `os._exit(1)` if the orderly shutdown has not
  finished by then), and `faulthandler` (a C thread that needs no GIL) dumps every thread's stack and
  exits with code 1 `HARD_SLACK_S` later, should a call that holds the GIL keep even the watchdog from
  running, or the interpreter's exit hang after `run_node` returned; and `ALARM_SLACK_S` after that, the
  kernel's SIGALRM (default action: the process is killed) ends it even where faulthandler cannot (its timer
  is cancelled by the interpreter's teardown).
Returns the exit code: 0 after a signal or an external shutdown, 1 if the node could not be built
(the reason on one line of stderr).
"""

from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

POLL_S = 0.1  # longest spin_once wait: how long a signal can go unnoticed (s)
DRAIN_SHARE = 0.6  # of shutdown_timeout_s: how long a node's on_stop_request work may keep the spin going
HARD_SLACK_S = 0.5  # after shutdown_timeout_s: faulthandler's exit, the bound that needs no Python thread (s)
ALARM_SLACK_S = 1.0  # after faulthandler's: the kernel's SIGALRM, the bound that needs no interpreter (s)
DDS_PROFILES = Path(__file__).with_name("fastdds_profiles.xml")
DDS_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_dds_profiles(environ: dict[str, str] | os._Environ[str] = os.environ) -> str | None:
    """Point Fast DDS at DDS_PROFILES (before rclpy.init) unless `environ` names a profiles file already or
    selects another RMW; returns the file now in use for Fast DDS (None: another RMW)."""
    rmw = environ.get("RMW_IMPLEMENTATION", "")
    if rmw and rmw != "rmw_fastrtps_cpp":
        return None
    for var in DDS_PROFILE_VARS:
        if environ.get(var):
            return environ[var]
    environ[DDS_PROFILE_VARS[0]] = str(DDS_PROFILES)
    return str(DDS_PROFILES)


def _say(text: str) -> None:
    """One line to stderr that cannot fail (a launch that is gone leaves a broken pipe behind)."""
    try:
        os.write(2, text.encode())
    except OSError:
        pass


def _arm_hard_exit(after_s: float) -> None:
    """The last resorts: faulthandler's C thread dumps all stacks to stderr and `_exit(1)`s in `after_s`; and
    the kernel ends the process with SIGALRM (its default action: the process is killed, status -14)
    ALARM_SLACK_S later.

    Armed once, at the stop request. The alarm needs no thread, no GIL and no interpreter: it also bounds a
    hang in the interpreter's teardown after run_node returned, where faulthandler's timer is cancelled."""
    try:
        faulthandler.dump_traceback_later(after_s, exit=True, file=sys.__stderr__ or 2)
    except (RuntimeError, ValueError, OSError, AttributeError):  # no usable stderr: the watchdog thread remains
        pass
    if hasattr(signal, "alarm"):
        signal.alarm(max(1, math.ceil(after_s + ALARM_SLACK_S)))


class StopRequest:
    """Set from a signal handler: a flag and its time, and the hard exit armed (no locks, no ROS calls)."""

    def __init__(self, hard_exit_s: float | None = None) -> None:
        self.signum: int | None = None
        self.at: float | None = None  # time.monotonic() of the first signal
        self.hard_exit_s = hard_exit_s

    def __call__(self, signum: int, _frame) -> None:
        if self.signum is None:
            self.signum, self.at = signum, time.monotonic()
            if self.hard_exit_s is not None:
                _arm_hard_exit(self.hard_exit_s)
        else:  # already shutting down: never interrupt the cleanup
            _say(f"[node_main] signal {signum} ignored: shutting down\n")

    def __bool__(self) -> bool:
        return self.signum is not None


class _Watchdog(threading.Thread):
    """Exits the process `timeout_s` after the stop request (its signal, or `arm()`), unless cancelled.

    Started before anything else, it polls the request's flag: the bound holds from the signal on, whatever
    the node's constructor or a callback is doing when it arrives."""

    def __init__(self, stop: StopRequest, timeout_s: float, name: str):
        super().__init__(name="node_main-watchdog", daemon=True)
        self.stop, self.timeout_s, self.node_name = stop, timeout_s, name
        self.cancelled = False
        self.armed_at: float | None = None
        # the parent as the process starts, taken here, in the caller's thread: the thread's own first lines may
        # run seconds later (a node's constructor holding the GIL in C on a loaded machine), when a launch killed
        # meanwhile has left init as the parent and the watch would never fire (seen: `parent` 1 in a driver_node
        # that outlived its launch)
        self.parent = None if os.environ.get("CONTACT_PLANNER_KEEP_ORPHANS") == "1" else os.getppid()

    def arm(self) -> None:
        if self.armed_at is None:
            self.armed_at = time.monotonic()
            if not self.stop:  # a signal armed it already
                _arm_hard_exit(self.timeout_s + HARD_SLACK_S)

    def run(self) -> None:
        parent = self.parent
        while not self.cancelled:
            if parent is not None and not self.stop and os.getppid() != parent:  # our launch (or shell) is gone
                self.stop(signal.SIGHUP, None)
                _say(f"[node_main] {self.node_name}: parent process {parent} gone: stopping\n")
            t0 = self.stop.at if self.stop.at is not None else self.armed_at
            if t0 is not None and time.monotonic() - t0 > self.timeout_s:
                _say(f"[node_main] {self.node_name}: shutdown not finished {self.timeout_s:.1f} s after "
                     "the stop request: exiting\n")
                os._exit(1)
            time.sleep(0.05)


def _join_threads(deadline: float) -> bool:
    """Join the non-daemon threads (executor workers) until `deadline`; True if all ended."""
    for th in threading.enumerate():
        if th is threading.main_thread() or th.daemon:
            continue
        th.join(max(0.0, deadline - time.monotonic()))
        if th.is_alive():
            return False
    return True


def _start(make_node: Callable[[], Node], name: str, threads: int):
    """The node and its executor; (None, None) after one clear line on stderr when the node cannot start (a bad
    parameter or file)."""
    try:
        node = make_node()
    except Exception as exc:  # a bad parameter or file at start-up: one clear line, exit code 1
        print(f"[{name}] failed to start: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return None, None
    executor = SingleThreadedExecutor() if threads <= 1 else MultiThreadedExecutor(num_threads=threads)
    executor.add_node(node)
    return node, executor


def _spin_while(executor, node: Node, go_on: Callable[[], bool]) -> None:
    """Spin while go_on(); an external shutdown ends it, a failed callback is logged and serving goes on."""
    while go_on():
        try:
            executor.spin_once(timeout_sec=POLL_S)
        except (ExternalShutdownException, KeyboardInterrupt):
            break
        except Exception:  # a failed callback: log it, keep serving
            node.get_logger().error(f"callback raised:\n{traceback.format_exc()}")


def _shut_down(executor, node: Node | None, deadline: float, watchdog: _Watchdog) -> None:
    """Executor, node and rclpy shut down by `deadline` (monotonic s); the watchdog called off when every thread
    ended; late signals ignored from here on."""
    try:
        if executor is not None:
            executor.shutdown(timeout_sec=max(0.0, deadline - time.monotonic()))
            pool = getattr(executor, "_executor", None)  # rclpy's ThreadPoolExecutor: idle workers exit
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)
        if node is not None:
            node.destroy_node()
    except Exception:
        traceback.print_exc()
    finally:
        rclpy.try_shutdown()
        if _join_threads(deadline):
            watchdog.cancelled = True  # all ended: no forced exit (run_node may be called in-process)
        for s in (signal.SIGINT, signal.SIGTERM):  # the process is ending: a late signal must not
            signal.signal(s, signal.SIG_IGN)        # kill it (interpreter exit resets Python handlers)


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None, *, threads: int = 2,
             shutdown_timeout_s: float = 5.0) -> int:
    """Run the node built by `make_node` until SIGINT/SIGTERM or an external shutdown (see module doc)."""
    stop = StopRequest(hard_exit_s=shutdown_timeout_s + HARD_SLACK_S)
    watchdog = _Watchdog(stop, shutdown_timeout_s, getattr(make_node, "__name__", "node"))
    watchdog.start()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)
    context = rclpy.get_default_context()
    node = executor = None
    name = getattr(make_node, "__name__", "node")
    code = 0
    use_dds_profiles()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        if not stop:
            node, executor = _start(make_node, name, threads)
            if node is None:
                code = 1
            else:
                name = node.get_name()
        if executor is not None and node is not None:
            _spin_while(executor, node, lambda: not stop and context.ok())
            drain = getattr(node, "on_stop_request", None) if stop else None
            if drain is not None and context.ok():  # the node's running work ends while the executor still spins
                busy = drain()
                end = (stop.at or time.monotonic()) + DRAIN_SHARE * shutdown_timeout_s
                _spin_while(executor, node, lambda: busy() and time.monotonic() < end and context.ok())
    except (ExternalShutdownException, KeyboardInterrupt):
        pass
    finally:
        watchdog.node_name = name
        watchdog.arm()  # an external shutdown or a failed start is bounded too
        _shut_down(executor, node, (stop.at if stop.at is not None else time.monotonic()) + shutdown_timeout_s,
                   watchdog)
    if stop and node is not None:
        _say(f"[{name}] stopped by signal {stop.signum}\n")
    return code

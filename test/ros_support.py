"""Helpers for ROS tests: an isolated domain, a client context, installed nodes as subprocesses.

- `isolate_ros_domain()` picks a ROS domain that no other test session on this machine holds (a lock
  file per domain) and that no running participant uses (its discovery port is free), never the shell's
  `ROS_DOMAIN_ID`, and sets it with localhost-only discovery in `os.environ` (conftest does this at
  import, before any `rclpy.init`, so node subprocesses inherit it).
- `RosClient`: a private rclpy context, one client node spun in a background thread, `wait_until` and `call`.
- `NodeProcess`: an installed node executable started as a subprocess, waited for (a service or a topic
  publisher in the graph, or an arbitrary condition) and always stopped (signal, wait, kill fallback).
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
NODE_DIR = ROOT / "install" / "contact_planner" / "lib" / "contact_planner"
LOG_DIR = ROOT / "log" / os.environ.get("PYTEST_XDIST_WORKER", "")  # a folder per pytest-xdist worker
LOCK_DIR = Path(os.environ.get("TMPDIR", "/tmp"))
RESEND_S = 5.0  # RosClient.call: a request without an answer this long is sent again (a dropped reply)
DOMAINS = range(1, 102)  # 0 is every robot's default; above 101 the DDS ports meet Linux's ephemeral range

_lock_fd: int | None = None
_domain: int | None = None
_started: list[NodeProcess] = []


def _ports_free(domain: int, participants: int = 4) -> bool:
    """True if no DDS participant of `domain` holds its unicast discovery port (7410 + 250 d + 2 p)."""
    for p in range(participants):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("0.0.0.0", 7410 + 250 * domain + 2 * p))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return False
            raise
        finally:
            s.close()
    return True


def choose_domain(avoid: set[int]) -> tuple[int, int]:
    """(domain, fd of its held lock): the first free domain, starting from a pid-based offset."""
    start = os.getpid() % len(DOMAINS)
    for k in range(len(DOMAINS)):
        d = DOMAINS[(start + k) % len(DOMAINS)]
        if d in avoid:
            continue
        path = LOCK_DIR / f"contact_planner-ros-test-domain-{d}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if _ports_free(d):
            return d, fd
        os.close(fd)
    raise RuntimeError("no free ROS domain for the tests (all of 1..101 in use)")


def isolate_ros_domain() -> int:
    """Pin this process (and its children) to a private ROS domain, localhost only; returns the domain."""
    global _lock_fd, _domain
    if _domain is not None:
        return _domain
    shell = os.environ.get("ROS_DOMAIN_ID", "").strip()
    avoid = {0}
    if shell.isdigit():
        avoid.add(int(shell))
    _domain, _lock_fd = choose_domain(avoid)
    os.environ["ROS_DOMAIN_ID"] = str(_domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_STATIC_PEERS"] = ""
    for k in ("ROS_LOCALHOST_ONLY", "ROS_DISCOVERY_SERVER", "ROS_SUPER_CLIENT",
              "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE", "CYCLONEDDS_URI"):
        os.environ.pop(k, None)
    return _domain


class RosClient:
    """A private rclpy context with one node spun in a background thread (SingleThreadedExecutor)."""

    def __init__(self, name: str = "test_client"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        self.node = None
        self._stop = threading.Event()
        self._thread = None
        rclpy.init(context=self.context)
        try:
            self.node = rclpy.create_node(name, context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
            self._thread.start()
        except BaseException:
            self.close()
            raise

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Stop spinning (joins the thread first: no executor shutdown races a wait), destroy, shut down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        try:
            if self._thread is not None:
                self.executor.shutdown(timeout_sec=1.0)
            if self.node is not None:
                self.node.destroy_node()
        finally:
            self.context.try_shutdown()

    def __enter__(self) -> RosClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def wait_until(cond: Callable[[], Any], timeout: float, what: str, poll: float = 0.05) -> Any:
        """Poll `cond` until it returns something truthy (returned), else AssertionError naming `what`."""
        deadline = time.monotonic() + timeout
        while True:
            got = cond()
            if got:
                return got
            if time.monotonic() >= deadline:
                raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
            time.sleep(poll)

    def call(self, client, request, timeout: float = 60.0, resend_s: float | None = RESEND_S):
        """Call a service (rclpy client of this node) and return the first response, or AssertionError on timeout.

        A server that has not yet matched this client's reply reader drops its answer ("failed to send
        response (timeout)" in its log, a DDS discovery race of a just-started node): with `resend_s`, the
        request is sent again after that long without an answer (the project's services answer a repeated
        request alike; pass None for one that must not be repeated)."""
        assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
        done = threading.Event()
        futs = []

        def send():
            f = client.call_async(request)
            f.add_done_callback(lambda _f: done.set())
            futs.append(f)

        send()
        deadline = time.monotonic() + timeout
        while not done.wait(max(0.0, min(deadline - time.monotonic(), resend_s or timeout))):
            if time.monotonic() >= deadline:
                for f in futs:
                    client.remove_pending_request(f)
                raise AssertionError(f"no answer from {client.srv_name} within {timeout:.1f} s")
            send()
        answered = next(f for f in futs if f.done())
        for f in futs:
            if f is not answered and not f.done():
                client.remove_pending_request(f)
        return answered.result()

    def has_service(self, name: str) -> bool:
        name = name if name.startswith("/") else "/" + name
        return any(n == name for n, _ in self.node.get_service_names_and_types())

    def has_publisher(self, topic: str) -> bool:
        topic = topic if topic.startswith("/") else "/" + topic
        return bool(self.node.get_publishers_info_by_topic(topic))


def _die_with_parent() -> None:  # runs in the child before exec: SIGTERM when the test process dies
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def ros_args(params: Mapping[str, Any] | None) -> list[str]:
    """`--ros-args -p k:=v ...` for a dict of parameters (bools as true/false, lists as [a, b])."""
    out = []
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, (list, tuple)):
            v = "[" + ", ".join(str(x) for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return ["--ros-args", *out] if out else []


class NodeProcess:
    """An installed node executable (its name, or a path) as a subprocess that is always stopped.

    NodeProcess("planner_node", {"grid": 11}).start(client, service="plan_gait") starts it, its output
    in log/test_<name>.log, and waits until the service (or `topic` publisher, or `ready()`) shows in
    the graph seen by `client` (a RosClient); a process that exits meanwhile fails with its log.
    `stop()` sends SIGTERM (or `sig`), waits, then kills; use it as a context manager or via fixtures.
    """

    def __init__(self, executable: str, params: Mapping[str, Any] | None = None, *, extra_args=(),
                 log_name: str | None = None, env: Mapping[str, str] | None = None, nice: int = 0):
        self.exe = Path(executable) if "/" in executable else NODE_DIR / executable
        self.nice = nice if os.geteuid() == 0 or nice >= 0 else 0  # raising a priority needs root
        args = [*ros_args(params)[1:], *extra_args]  # extra_args: more ROS arguments (-r remaps)
        self.cmd = [str(self.exe), *(["--ros-args", *args] if args else [])]
        self.log_path = LOG_DIR / f"test_{log_name or executable}.log"
        self.env = dict(os.environ, **(env or {}))
        self.proc: subprocess.Popen | None = None
        self.killed = False

    def start(self, client: RosClient | None = None, *, service: str | None = None, topic: str | None = None,
              ready: Callable[[], bool] | None = None, timeout: float = 30.0) -> NodeProcess:
        assert self.exe.is_file(), f"{self.exe} missing: run tools/setup.sh"
        LOG_DIR.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "w") as log:
            nice = self.nice

            def pre() -> None:  # in the child, before its threads exist: every thread gets the priority
                _die_with_parent()
                if nice:
                    os.nice(nice)

            self.proc = subprocess.Popen(self.cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                         stdin=subprocess.DEVNULL, preexec_fn=pre)
        _started.append(self)
        conds = [c for c in (ready,
                             (lambda: client.has_service(service)) if service else None,
                             (lambda: client.has_publisher(topic)) if topic else None) if c is not None]
        assert client is not None or not (service or topic), "waiting on the graph needs a RosClient"
        deadline = time.monotonic() + timeout
        try:
            while not all(c() for c in conds):
                if self.proc.poll() is not None:
                    raise AssertionError(f"{self.exe.name} exited with {self.proc.returncode}:\n{self.log()}")
                if time.monotonic() > deadline:
                    raise AssertionError(f"{self.exe.name} not ready within {timeout:.0f} s:\n{self.log()}")
                time.sleep(0.05)
        except BaseException:
            self.stop()
            raise
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log(self, tail: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-tail:]
        except OSError:
            return ""

    def send_signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int | None:
        """Send `sig`, wait up to `timeout` s, then SIGKILL (sets `killed`); returns the exit code."""
        if self.proc is None:
            return None
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.killed = True
                    self.proc.kill()
                    self.proc.wait(10)
        finally:
            if self in _started:
                _started.remove(self)
        return self.proc.returncode

    def __enter__(self) -> NodeProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def stop_all_started() -> None:
    """Stop every NodeProcess still running (the session's safety net)."""
    for p in list(_started):
        p.stop(timeout=5.0)

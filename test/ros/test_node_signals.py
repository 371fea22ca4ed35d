"""SIGTERM / SIGINT end the planner, evaluation and executor nodes, at any moment, within a bounded time.

20 tries per node, in parallel batches: half signalled at staggered moments of start-up (before or
while rclpy and the node come up), half once the node is up and spinning; plus two SIGINTs 50 ms apart
(a launcher's second Ctrl-C must not interrupt the shutdown).

A node signalled once up exits 0 after its orderly shutdown. The one exception counted (at most
MIDDLEWARE_HANGS of a node's tries): rclpy's own Node.destroy_node, after the node's cleanup has run, blocking
in the middleware with the GIL held until node_main's last resort (faulthandler) ends the process with code 1
within the bound. A fresh-clone run saw it once in 10 signalled planner_nodes (the main thread's latest frame in
rclpy/node.py destroy_node, at rmw's node teardown); the bound held, which is what this test is for.
"""

import re
import signal
import subprocess
import sys
import threading
import time

import pytest
from ros_support import NodeProcess

TRIES, BATCH = 20, 10
SHUTDOWN_S = 5.0  # node_main's bound: its watchdog exits the process (code 1) this long after the signal
EXIT_BOUND_S = SHUTDOWN_S + 1.5  # signal to process gone, with slack for a loaded machine's scheduler
MIDDLEWARE_HANGS = 1  # of a node's tries: the bound's last resort fired inside rclpy's own destroy_node


def middleware_hard_exit(log: str) -> bool:
    """The log of a hard exit (faulthandler's "Timeout") whose main thread was inside rclpy's Node.destroy_node
    itself (its latest frame in rclpy/node.py), called by run_node's shutdown: the middleware's teardown held
    the GIL, not the node's code."""
    if "Timeout (" not in log:
        return False
    for block in re.split(r"\n\s*Thread 0x", log):
        if "in run_node" in block:
            frames = re.findall(r'File "([^"]+)", line \d+ in (\w+)', block)
            return bool(frames) and frames[0][0].endswith("rclpy/node.py") and frames[0][1] == "destroy_node"
    return False


def _try_batch(ros, exe, params, batch, t0, hangs: list[int]):
    procs = []
    for k in batch:
        name = f"sig_{exe}_{k}"
        p = NodeProcess(exe, params, extra_args=["-r", f"__node:={name}"], log_name=f"signals_{k}")
        procs.append((k, name, p.start()))
    try:
        results, watchers = [], []
        ended = {}  # try -> seconds from its signal to the process gone

        def signal_it(k, p):
            sent = time.monotonic()
            if k == batch[0]:  # a launcher's double Ctrl-C
                p.send_signal(signal.SIGINT)
                time.sleep(0.05)
                p.send_signal(signal.SIGINT)
            else:
                p.send_signal(signal.SIGTERM)
            results.append((k, p, sent))

            def watch():
                try:
                    p.proc.wait(EXIT_BOUND_S + 5)
                    ended[k] = time.monotonic() - sent
                except subprocess.TimeoutExpired:
                    pass
            watchers.append(threading.Thread(target=watch, daemon=True))
            watchers[-1].start()

        up = {k for k in batch if k % 2 == 0}  # even tries: once the node is in the graph
        early = [(k, p) for k, _, p in procs if k not in up]  # odd tries: staggered over start-up
        for j, (k, p) in enumerate(early):
            time.sleep(max(0.0, t0 + 0.1 + 2.0 * j / max(1, len(early) - 1) - time.monotonic()))
            signal_it(k, p)
        names = {k: name for k, name, _ in procs if k in up}
        ros.wait_until(lambda: set(names.values()) <= set(ros.node.get_node_names()) or
                       any(not p.alive() for k, _, p in procs if k in up), 60, f"{exe} nodes up")
        for k, _, p in procs:
            if k in up:
                signal_it(k, p)
        for w in watchers:
            w.join()
        for k, p, _ in results:
            assert k in ended, f"try {k}: {exe} still running {EXIT_BOUND_S} s after the signal:\n{p.log()}"
            rc = p.proc.returncode
            assert ended[k] < EXIT_BOUND_S, f"try {k}: {exe} took {ended[k]:.1f} s to exit:\n{p.log()}"
            if rc == 1 and middleware_hard_exit(p.log()):
                hangs.append(k)
                print(f"try {k}: {exe}: rclpy's destroy_node held the GIL to the bound; ended in {ended[k]:.1f} s")
                continue
            if k in up:
                assert rc == 0, f"try {k}: {exe} exit code {rc}:\n{p.log()}"
                assert "stopped by signal" in p.log(), p.log()
            else:  # signalled during start-up: may die by the default action before node_main's handler
                assert rc in (0, -signal.SIGTERM, -signal.SIGINT, 130), f"try {k}: exit {rc}:\n{p.log()}"
        return ended
    finally:
        for _, _, p in procs:
            p.stop(timeout=1.0)


@pytest.mark.parametrize("exe,params", [("planner_node", {"grid": 11, "preload": False}),
                                        ("evaluation_node", {"pose_topic": "/sig_test/pose"}),
                                        ("executor_node", {"grid": 11, "preload": False})])
def test_signals_always_end_the_node(ros, exe, params):
    tries = list(range(TRIES))
    ended: dict[int, float] = {}
    hangs: list[int] = []
    for b in range(0, TRIES, BATCH):
        ended.update(_try_batch(ros, exe, params, tries[b:b + BATCH], time.monotonic(), hangs))
    print(f"{exe}: signal to exit max {max(ended.values()):.2f} s over {len(ended)} tries")
    assert len(hangs) <= MIDDLEWARE_HANGS, f"{exe}: rclpy's destroy_node held the GIL to the bound in tries {hangs}"


CI_HANG_LOG = """[INFO] [1798164903.841053113] [sig_planner_node_4]: serving plan_gait and plan_gait_long for centipede
Timeout (0:00:05.500000)!
Thread 0x00007f984ebfd6c0 (most recent call first):
  File "/x/build/contact_planner/hexapod_driver/node_main.py", line 136 in run
  File "/usr/lib/python3.11/threading.py", line 1045 in _bootstrap_inner

Thread 0x00007f985cbdc4c0 (most recent call first):
  File "/x/.venv/lib/python3.11/site-packages/rclpy/node.py", line 1965 in destroy_node
  File "/x/build/contact_planner/contact_planner/ros/planner_node.py", line 365 in destroy_node
  File "/x/build/contact_planner/hexapod_driver/node_main.py", line 184 in _shut_down
  File "/x/build/contact_planner/hexapod_driver/node_main.py", line 228 in run_node
  File "/x/build/contact_planner/contact_planner/ros/planner_node.py", line 400 in main
"""


def test_only_a_hang_inside_rclpys_own_destroy_node_is_taken_for_the_middlewares():
    """The CI log's shape is recognised; a hang in the node's own cleanup (its latest frame in project code), a
    log without faulthandler's timeout, or a dump without run_node are not."""
    assert middleware_hard_exit(CI_HANG_LOG)
    rclpy_frame = '  File "/x/.venv/lib/python3.11/site-packages/rclpy/node.py", line 1965 in destroy_node\n'
    assert rclpy_frame in CI_HANG_LOG
    own = CI_HANG_LOG.replace(rclpy_frame, "")
    assert not middleware_hard_exit(own)
    assert not middleware_hard_exit(CI_HANG_LOG.replace("Timeout (0:00:05.500000)!", ""))
    assert not middleware_hard_exit(CI_HANG_LOG.replace("in run_node", "in elsewhere"))


GIL_HOLDING_NODE = '''#!{python}
"""A node whose cleanup blocks in a C call that holds the GIL (ctypes.PyDLL): no Python thread can run."""
import ctypes
import sys

from rclpy.node import Node

from hexapod_driver.node_main import run_node


class GilHolder(Node):
    def __init__(self):
        super().__init__("gil_holder")

    def destroy_node(self):
        print("cleanup: blocking with the GIL held", flush=True)
        ctypes.PyDLL(None).sleep(60)
        super().destroy_node()


sys.exit(run_node(GilHolder, sys.argv))
'''


def test_a_cleanup_that_holds_the_gil_still_ends_within_the_bound(ros, tmp_path):
    """The Python watchdog cannot run while a C call holds the GIL: faulthandler's bound ends the process."""
    script = tmp_path / "gil_holder"
    script.write_text(GIL_HOLDING_NODE.format(python=sys.executable))
    script.chmod(0o755)
    p = NodeProcess(str(script), log_name="signals_gil").start(
        ready=lambda: "gil_holder" in ros.node.get_node_names())
    sent = time.monotonic()
    p.send_signal(signal.SIGTERM)
    try:
        p.proc.wait(EXIT_BOUND_S + 5)
    except subprocess.TimeoutExpired:
        pytest.fail(f"still running {EXIT_BOUND_S + 5} s after SIGTERM:\n{p.log()}")
    took = time.monotonic() - sent
    log = p.log()
    assert "cleanup: blocking with the GIL held" in log, log
    assert p.proc.returncode == 1 and took < EXIT_BOUND_S, (p.proc.returncode, took, log)
    assert "most recent call first" in log and "destroy_node" in log, log  # the stacks, for the bug report

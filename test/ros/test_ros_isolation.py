"""The ROS test isolation itself: a private domain per session, node processes that always stop."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import ROS_DOMAIN_ID, SHELL_ROS_DOMAIN_ID
from ros_support import NodeProcess


def test_session_domain_is_private_and_localhost_only():
    assert os.environ["ROS_DOMAIN_ID"] == str(ROS_DOMAIN_ID)
    assert ROS_DOMAIN_ID != 0 and str(ROS_DOMAIN_ID) != SHELL_ROS_DOMAIN_ID
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_another_session_gets_another_domain_even_if_its_shell_names_ours():
    # a second test session whose shell says ROS_DOMAIN_ID = ours must neither take ours (we hold it)
    # nor its shell's (the same number here), and must not land on 0
    code = "import ros_support; print(ros_support.isolate_ros_domain())"
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                         text=True, timeout=30, env=dict(os.environ, ROS_DOMAIN_ID=str(ROS_DOMAIN_ID)))
    assert out.returncode == 0, out.stderr
    other = int(out.stdout.strip())
    assert other not in (ROS_DOMAIN_ID, 0)


@pytest.fixture
def stubborn(tmp_path):
    script = tmp_path / "stubborn_node"
    script.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import signal, sys, time
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print("up", flush=True)
        if "--exit" in sys.argv:
            sys.exit(3)
        time.sleep(60)
    """))
    script.chmod(0o755)
    return str(script)


def test_node_process_is_killed_when_it_ignores_sigterm(stubborn):
    p = NodeProcess(stubborn, log_name="stubborn")
    p.start(ready=lambda: "up" in p.log(), timeout=20)
    assert p.alive()
    rc = p.stop(timeout=0.5)
    assert p.killed and rc == -signal.SIGKILL and not p.alive()


def test_node_process_that_exits_before_ready_fails_with_its_log(stubborn):
    p = NodeProcess(stubborn, extra_args=["--exit"], log_name="stubborn")
    with pytest.raises(AssertionError, match="exited with 3"):
        p.start(ready=lambda: False, timeout=20)
    assert not p.alive()

"""Child processes of the bring-up: the project's node executables on a private ROS domain.

`Child` runs one in its own session (a terminal's Ctrl-C reaches only the bring-up) with its log in a
file, and dies with its parent; `free_domain` finds a ROS domain nobody uses on this machine.
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import signal
import socket
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the repository (source tree)


class Child:
    """A subprocess in its own session (a terminal's Ctrl-C reaches only the bring-up), killed with us."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_dir: Path, capture_stdout=False,
                 nice: int = 0):
        self.name, self.cmd = name, cmd
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")

        def pre() -> None:
            _die_with_parent()
            if nice:
                try:
                    os.nice(nice)
                except OSError:  # not permitted: run at the normal priority
                    pass

        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE if capture_stdout else self._log,
                                     stderr=self._log, start_new_session=True, preexec_fn=pre, text=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(f"    {s}" for s in lines[-n:])

    def signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            return None
        finally:
            self._log.close()


def _die_with_parent() -> None:  # in the child before exec: SIGTERM when the bring-up dies
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def free_domain(avoid: set[int]) -> int:
    """A ROS domain (1..101) whose first discovery ports are free (no participant on it), pid-based start."""
    for k in range(101):
        d = 1 + (os.getpid() + k) % 101
        if d in avoid:
            continue
        socks = []
        try:
            for p in range(6):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("0.0.0.0", 7410 + 250 * d + 2 * p))
            return d
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                raise
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free ROS domain in 1..101")


def ros_args(params: dict) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        out += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    return out


def node_exe(name: str) -> str:
    path = ROOT / "install" / "contact_planner" / "lib" / "contact_planner" / name
    found = str(path) if path.is_file() else shutil.which(name)
    if not found:
        raise RuntimeError(f"{name} is not installed (run tools/setup.sh)")
    return found

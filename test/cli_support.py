"""`contact-planner` run in the test's own process: `run_cli("plan", "--json")` -> returncode, stdout, stderr.

The command's `main(argv)` with its output captured (argparse's exit on a bad argument is its return code
2), so a test pays no interpreter start-up and shares the session's imports and atlas cache; each entry
point keeps one subprocess smoke test of its own (test_atlas's bad robot, test_demo, test_loop).
`env` sets environment variables for the call and restores them after it.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass


@dataclass
class CliRun:
    returncode: int
    stdout: str
    stderr: str


def run_cli(*args: str, env: Mapping[str, str] | None = None) -> CliRun:
    from contact_planner.cli.commands import main

    out, err = io.StringIO(), io.StringIO()
    saved = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return CliRun(code, out.getvalue(), err.getvalue())

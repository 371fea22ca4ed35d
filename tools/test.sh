#!/usr/bin/env bash
# The test command: set up (idempotent), lint (ruff) and type-check (mypy, see mypy.ini), then run the
# whole suite with the built interfaces and the real rclpy and dynamixel-sdk, on TEST_WORKERS pytest-xdist
# workers (default 2, one a core of the CI machine; a file's tests stay in one worker; TEST_WORKERS=0 runs
# in this process). Extra args go to pytest (`./tools/test.sh -m "not slow"`: the edit-test loop).
# A ruff or mypy finding fails the command (after the suite has run, so that one run reports all).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/tools/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/tools/env.sh"
cd "$ROOT"
set +e
ruff check .
lint=$?
mypy
types=$?
python -m pytest -n "${TEST_WORKERS:-2}" --dist loadfile "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "tools/test.sh: pytest collected no tests: failing" >&2
  exit 1
fi
if [ "$lint" -ne 0 ] || [ "$types" -ne 0 ]; then
  echo "tools/test.sh: ruff (exit $lint) or mypy (exit $types) reported findings: failing" >&2
  [ "$rc" -ne 0 ] || rc=1
fi
exit "$rc"

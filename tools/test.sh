#!/usr/bin/env bash
# The test command: set up (idempotent), then run the whole suite with the
# built interfaces and the real rclpy and dynamixel-sdk. Extra args go to pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/tools/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/tools/env.sh"
cd "$ROOT"
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "tools/test.sh: pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"

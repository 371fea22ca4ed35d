#!/usr/bin/env bash
# The main job: set up (idempotent), then run contact-planner. With no
# arguments it runs the closed loop (`contact-planner loop`: emulated bus,
# driver, simulated robot, action, evaluation); any arguments are passed on,
# e.g. tools/run.sh demo, tools/run.sh atlas --robot centipede.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/tools/setup.sh"
# shellcheck source=/dev/null
source "$ROOT/tools/env.sh"
cd "$ROOT"
if [ "$#" -eq 0 ]; then
  set -- loop
fi
exec contact-planner "$@"

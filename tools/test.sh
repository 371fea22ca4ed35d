#!/usr/bin/env bash
# The test command: set up (idempotent), lint (ruff) and type-check (mypy, see mypy.ini), then run the
# whole suite with the built interfaces and the real rclpy and dynamixel-sdk. A ruff or mypy finding fails
# the command (after the suite has run, so that one run reports all).
#
# Without arguments the suite runs as two tiers (test/conftest.py): the `realtime` tests (ROS nodes, the
# emulated bus, wall-clock bounds; they mostly wait on real time: about 440 core-seconds in 330-360 s on two
# workers) on REALTIME_WORKERS pytest-xdist workers (default 2; a file's tests on one, in order; 1: in this
# process, in order), and the others, pure computation (about 500 core-seconds), on COMPUTE_WORKERS workers
# (default 2).
# TIERS=side-by-side (the default) runs the computation tier beside the realtime one under the Linux
# SCHED_IDLE policy (chrt --idle): it gets only the CPU time the realtime tier's processes leave; TIERS=in-turn
# runs it after the realtime tier. With nice 10 instead of SCHED_IDLE the emulated servos and the driver
# stalled for a second in 2 of 3 runs. Fresh-clone times: README.
# Each tier must collect tests (pytest's exit code 5 fails the command) and pass.
# With arguments, one pytest session gets them (`./tools/test.sh -m "not slow"`: the edit-test loop;
# `./tools/test.sh test/model -x`).
set -euo pipefail
case "${TIERS:-side-by-side}" in
  side-by-side|in-turn) ;;
  *) echo "tools/test.sh: TIERS=${TIERS}: expected side-by-side (the default) or in-turn" >&2; exit 2 ;;
esac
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

workers() {  # pytest-xdist options for N workers (0 or 1: in this process); files in the order of
  # test/conftest.py's LONGEST_FIRST, not pytest-xdist's by test count
  if [ "${1:-1}" -gt 1 ]; then echo "-n $1 --dist loadfile --no-loadscope-reorder"; fi
}

check() {  # name exit-code -> exit code, exit code 5 (no tests collected) as a failure
  if [ "$2" -eq 5 ]; then
    echo "tools/test.sh: the $1 tests: pytest collected no tests: failing" >&2
    return 1
  fi
  return "$2"
}

if [ "$#" -gt 0 ]; then
  python -m pytest "$@"
  check "selected" $?
  rc=$?
else
  export CONTACT_PLANNER_TEST_CACHE
  CONTACT_PLANNER_TEST_CACHE="$(mktemp -d -t contact-planner-test-cache.XXXXXX)"
  trap 'rm -rf "$CONTACT_PLANNER_TEST_CACHE"' EXIT
  started=$(date +%s)
  if [ "${TIERS:-side-by-side}" = "side-by-side" ]; then
    # the computation tier beside the realtime one, under SCHED_IDLE; its output follows the realtime tier's
    cp_log="$(mktemp -t contact-planner-computation.XXXXXX)"
    # shellcheck disable=SC2046
    chrt --idle 0 python -m pytest -m "not realtime" $(workers "${COMPUTE_WORKERS:-2}") > "$cp_log" 2>&1 &
    cp_pid=$!
    trap 'kill "$cp_pid" 2>/dev/null || true; rm -rf "$CONTACT_PLANNER_TEST_CACHE" "$cp_log"' EXIT
  fi
  # shellcheck disable=SC2046
  python -m pytest -m realtime $(workers "${REALTIME_WORKERS:-2}")
  check "realtime" $?
  rc_rt=$?
  rt_s=$(( $(date +%s) - started ))
  echo "----- the computation tier -----"
  if [ "${TIERS:-side-by-side}" = "side-by-side" ]; then
    wait "$cp_pid"
    check "computation" $?
    rc_cp=$?
    cat "$cp_log"
  else
    # shellcheck disable=SC2046
    python -m pytest -m "not realtime" $(workers "${COMPUTE_WORKERS:-2}")
    check "computation" $?
    rc_cp=$?
  fi
  echo "tools/test.sh: realtime tier exit $rc_rt ($rt_s s), computation tier exit $rc_cp," \
    "$(( $(date +%s) - started )) s in all"
  rc=$rc_rt
  [ "$rc" -ne 0 ] || rc=$rc_cp
fi
set -e
if [ "$lint" -ne 0 ] || [ "$types" -ne 0 ]; then
  echo "tools/test.sh: ruff (exit $lint) or mypy (exit $types) reported findings: failing" >&2
  [ "$rc" -ne 0 ] || rc=1
fi
exit "$rc"

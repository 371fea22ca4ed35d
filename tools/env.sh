# Source me: the project venv and, once built, the colcon install space.
# shellcheck shell=bash
_cp_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export VIRTUAL_ENV="$_cp_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
mkdir -p "$_cp_root/log"
if [ "${1:-}" != "--no-install" ] && [ -f "$_cp_root/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables
  set +u
  # shellcheck source=/dev/null
  source "$_cp_root/install/setup.bash"
  export PATH="$_cp_root/install/contact_planner/lib/contact_planner:$PATH"
fi
if [ "${1:-}" != "--no-install" ] && [ -f "$_cp_root/ws-tools/install/setup.bash" ]; then
  # the ros2 CLI's workspace (tools/setup.sh step 4): composition_interfaces for ros2 launch
  set +u
  # shellcheck source=/dev/null
  source "$_cp_root/ws-tools/install/setup.bash"
fi
unset _cp_root

#!/usr/bin/env bash
# The ROS wheels' exported CMake targets (rosidl_generator_py) name the include folders of the machine
# that built them: $LINK_ROOT/include/python3.11 (Python.h) and
# $LINK_ROOT/lib/python3.11/site-packages/numpy/_core/include (numpy's C headers). Every colcon build of
# an interface package against the wheels needs both to exist. This makes them machine-wide links to
# targets that outlive any checkout:
# - Python's headers: the base interpreter's own include folder (sys.base_prefix, never a venv);
# - numpy's headers: a copy per numpy version in $LINK_ROOT/share/contact_planner/numpy-<version>/include
#   (a venv lives in a checkout; a link into it dangles when the checkout is deleted).
# Idempotent; repairs dangling or checkout-pointing links on every run; atomic renames, so concurrent
# runs from several checkouts do not see half-written links or copies.
# Usage: include_links.sh PYTHON [LINK_ROOT]   (LINK_ROOT default /opt/python/cp311-cp311)
set -euo pipefail
PYTHON="$1"
LINK_ROOT="${2:-/opt/python/cp311-cp311}"

# shellcheck disable=SC2016
read -r pyinc npinc npver < <("$PYTHON" -c '
import os, sys, sysconfig, numpy
inc = sysconfig.get_paths(vars={"installed_base": sys.base_prefix, "base": sys.base_prefix})["include"]
print(os.path.realpath(inc), os.path.realpath(numpy.get_include()), numpy.__version__)')
[ -f "$pyinc/Python.h" ] || { echo "include_links: no Python.h in $pyinc" >&2; exit 1; }
[ -f "$npinc/numpy/arrayobject.h" ] || { echo "include_links: no numpy headers in $npinc" >&2; exit 1; }

store="$LINK_ROOT/share/contact_planner/numpy-$npver/include"
if [ ! -f "$store/numpy/arrayobject.h" ]; then
  mkdir -p "$(dirname "$store")"
  tmp="$(mktemp -d "$(dirname "$store")/.include.XXXXXX")"
  cp -R "$npinc/." "$tmp/"
  chmod -R a+rX "$tmp"
  mv -T "$tmp" "$store" 2>/dev/null || rm -rf "$tmp"  # another run finished first: keep its copy
fi

link() {  # link TARGET PATH: PATH becomes a symlink to TARGET (atomically), unless a real folder
  local target="$1" path="$2"
  if [ -L "$path" ] && [ "$(readlink "$path")" = "$target" ]; then
    return 0
  fi
  if [ -e "$path" ] && [ ! -L "$path" ]; then
    echo "include_links: $path is a real folder, left as it is" >&2
    return 0
  fi
  mkdir -p "$(dirname "$path")"
  ln -s "$target" "$path.tmp.$$"
  mv -T "$path.tmp.$$" "$path"
}
link "$pyinc" "$LINK_ROOT/include/python3.11"
link "$store" "$LINK_ROOT/lib/python3.11/site-packages/numpy/_core/include"

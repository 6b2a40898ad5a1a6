#!/usr/bin/env bash
# Run a command with the project's venv and catkin workspace sourced:
#   ./env.sh hvp scene --seed 3 --crop pepper --out out/scene
#   ./env.sh roslaunch harvest_view_planning sim.launch
# or `source env.sh` to do the same for the current shell. Run `make setup` first.
_hvp_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ ! -f "$_hvp_root/.catkin_ws/devel/setup.bash" ] || [ ! -x "$_hvp_root/.venv/bin/python" ]; then
  echo "env.sh: the workspace is not set up yet; run 'make setup' in $_hvp_root" >&2
  return 1 2>/dev/null || exit 1
fi
# catkin's setup.sh reads the positional arguments (--extend, --local, ...): hide ours from it,
# or `./env.sh hvp --help` would reach it instead of hvp.
_hvp_args=("$@")
set --
# shellcheck disable=SC1091
source "$_hvp_root/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_hvp_root/.catkin_ws/devel/setup.bash"
set -- "${_hvp_args[@]}"
unset _hvp_args
export PATH="$_hvp_root/scripts:$PATH"
export HVP_ROOT="$_hvp_root"
unset _hvp_root
if [ "${BASH_SOURCE[0]}" = "$0" ] && [ $# -gt 0 ]; then
  exec "$@"
fi

# Sourced by every launch script: the project's venv, the ROS environment defaults, and the
# parser for launch-style `key:=value` arguments.
# shellcheck shell=bash
EFE_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export EFE_ROOT
if [ -z "${EFE_SKIP_SETUP:-}" ]; then
  "$EFE_ROOT/launch_scripts/setup.sh"
fi
export VIRTUAL_ENV="$EFE_ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Never talk to a robot network by accident: discovery stays on this host unless asked.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
export PYTHONUNBUFFERED=1

# parse_launch_args "key1 key2 ..." ARGS...
# Accepts `key:=value` for the listed keys and everything after `--ros-args` verbatim.
# Sets LAUNCH_VALUES (associative: key -> value) and EXTRA_ROS_ARGS (array).
parse_launch_args() {
  local allowed=" $1 " arg key
  shift
  declare -gA LAUNCH_VALUES=()
  EXTRA_ROS_ARGS=()
  while [ $# -gt 0 ]; do
    arg="$1"
    case "$arg" in
      --ros-args) shift; EXTRA_ROS_ARGS=("$@"); return 0 ;;
      -h|--help) usage; exit 0 ;;
      *:=*)
        key="${arg%%:=*}"
        if [[ "$allowed" != *" $key "* ]]; then
          echo "$(basename "$0"): unknown argument '$key' (known:$allowed)" >&2; exit 2
        fi
        LAUNCH_VALUES[$key]="${arg#*:=}" ;;
      *) echo "$(basename "$0"): expected key:=value or --ros-args, got '$arg'" >&2; exit 2 ;;
    esac
    shift
  done
}

# node_keys NODE : the parameter names NODE declares (asked from the node modules themselves,
# so the scripts never keep a second list).
node_keys() {
  "$VIRTUAL_ENV/bin/efe-glean" node-params "$1"
}

# ros_params KEY... : `-p key:=value` for each given key that was set on the command line.
ros_params() {
  local key
  ROS_PARAMS=()
  for key in "$@"; do
    if [ -n "${LAUNCH_VALUES[$key]+x}" ]; then ROS_PARAMS+=(-p "$key:=${LAUNCH_VALUES[$key]}"); fi
  done
}

# start_node NODE ARGS... : exec one node with its launch-style arguments.
start_node() {
  local node="$1" keys
  shift
  keys="$(node_keys "$node")"
  parse_launch_args "$keys" "$@"
  # shellcheck disable=SC2086
  ros_params $keys
  exec "$VIRTUAL_ENV/bin/$node" --ros-args "${ROS_PARAMS[@]}" "${EXTRA_ROS_ARGS[@]}"
}

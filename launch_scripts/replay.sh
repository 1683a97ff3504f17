#!/usr/bin/env bash
# Replays a recorded bag with its recorded timing (and /clock from the bag):
#   launch_scripts/replay.sh BAG [rate:=2.0] [wait_for_subscribers:=0] [allow_damaged:=true] [--ros-args ...]
# It starts playing once a listener (ros2 topic echo, a recorder, a node) has matched, so
# nothing is lost to discovery; wait_for_subscribers:=0 plays at once.
set -euo pipefail
usage() { sed -n '2,5p' "$0" | sed 's/^# \{0,1\}//'; }
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
if [ $# -lt 1 ] || [[ "$1" == *:=* ]] || [ "$1" = --ros-args ]; then usage >&2; exit 2; fi
bag="$1"
shift
start_node replay "bag:=$bag" "$@"

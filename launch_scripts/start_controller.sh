#!/usr/bin/env bash
# Starts the controller node: launch_scripts/start_controller.sh [key:=value ...] [--ros-args ...]
# Keys are the node's parameters (`efe-glean node-params controller` lists them, with meanings).
set -euo pipefail
usage() { sed -n '2,3p' "$0" | sed 's/^# //'; }
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
start_node controller "$@"

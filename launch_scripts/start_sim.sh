#!/usr/bin/env bash
# Starts the maze_sim node: launch_scripts/start_sim.sh [key:=value ...] [--ros-args ...]
# Keys are the node's parameters (`efe-glean node-params maze_sim` lists them, with meanings).
set -euo pipefail
usage() { sed -n '2,3p' "$0" | sed 's/^# //'; }
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
start_node maze_sim "$@"

#!/usr/bin/env bash
# Starts the recorder node: launch_scripts/start_recorder.sh [key:=value ...] [--ros-args ...]
# Keys are the node's parameters (`efe-glean node-params recorder` lists them, with meanings).
set -euo pipefail
usage() { sed -n '2,3p' "$0" | sed 's/^# //'; }
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
start_node recorder "$@"

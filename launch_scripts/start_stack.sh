#!/usr/bin/env bash
# Starts the whole stack — recorder, simulator, controller, agent — as separate processes:
#   launch_scripts/start_stack.sh exp:=3 policy:=teacher seed:=7 step_mode:=realtime bag_dir:=/tmp/bags
# Every key:=value goes to each node that declares that parameter; stack keys: trials:=N (stop
# after N trials; 0 = run until Ctrl-C), record:=false (no recorder), view:=true (the live
# Foxglove view on ws://127.0.0.1:8765, view_port:=), ns:=robot1 (every node, topic and
# service in that namespace, but /clock and /diagnostics). Anything after
# --ros-args goes to every node. A node that dies (a crash, kill -9) is restarted after a
# back-off of 1, 2, 4 ... 30 s, with a line saying so; one that exits 2 (bad configuration)
# is not, and ends the stack. Ctrl-C or SIGTERM stops every process cleanly, the recorder
# last so that it loses nothing; the bag directory is printed at the end.
set -euo pipefail
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; }
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"

declare -A KEYS
all=" trials record view ns "
for node in recorder maze_sim controller agent view; do
  KEYS[$node]="$(node_keys "$node")"
  all+="${KEYS[$node]} "
done
parse_launch_args "$all" "$@"
trials="${LAUNCH_VALUES[trials]:-0}"
record="${LAUNCH_VALUES[record]:-true}"
view="${LAUNCH_VALUES[view]:-false}"
ns="${LAUNCH_VALUES[ns]:-}"
ns="/${ns#/}"
exp="${LAUNCH_VALUES[exp]:-2}"
policy="${LAUNCH_VALUES[policy]:-efe-glean}"
seed="${LAUNCH_VALUES[seed]:-0}"
if [ "$record" = true ]; then listeners=1; else listeners=0; fi
: "${LAUNCH_VALUES[bag_dir]:=$EFE_ROOT/runs}"
: "${LAUNCH_VALUES[bag_name]:=$(date +%Y%m%d-%H%M%S)-exp${exp}-${policy}-seed${seed}}"
LAUNCH_VALUES[run_args]="start_stack.sh $*"
# Start gates: each step's messages wait until every listener of the contract matched.
LAUNCH_VALUES[max_trials]="$trials"
sim_gate=$((1 + listeners)); hop_gate=$((1 + listeners))

pids=()
names=()
launch() {  # launch NODE GATE: supervise NODE in the background with its share of the keys
  local node="$1" gate="$2" key
  ROS_PARAMS=()
  for key in ${KEYS[$node]}; do
    if [ "$key" = wait_for_subscribers ]; then ROS_PARAMS+=(-p "$key:=$gate")
    elif [ -n "${LAUNCH_VALUES[$key]+x}" ]; then ROS_PARAMS+=(-p "$key:=${LAUNCH_VALUES[$key]}"); fi
  done
  if [ "$ns" != / ]; then ROS_PARAMS+=(-r "__ns:=$ns"); fi
  supervise "$node" "$VIRTUAL_ENV/bin/$node" --ros-args "${ROS_PARAMS[@]}" "${EXTRA_ROS_ARGS[@]}" &
  pids+=($!)
  names+=("$node")
}
supervise() {  # supervise NAME COMMAND...: run it, and again after a back-off when it dies
  local name="$1" delay=1 restarts=0 child status
  shift
  trap 'kill -TERM "$child" 2>/dev/null; wait "$child"; exit 0' TERM
  while :; do
    if [ "$name" = recorder ] && [ "$restarts" -gt 0 ]; then  # a new bag beside the first
      "$@" -p "bag_name:=${LAUNCH_VALUES[bag_name]}-restart$restarts" & child=$!
    else
      "$@" & child=$!
    fi
    echo "[start_stack] $name running (pid $child)"
    status=0; wait "$child" || status=$?
    case "$status" in
      0) exit 0 ;;  # done (the simulator after its trials)
      1|2) exit "$status" ;;  # refused its configuration, or a fault it reported (disk full)
    esac
    restarts=$((restarts + 1))
    echo "[start_stack] $name died (status $status); restarting it in $delay s" >&2
    sleep "$delay"
    delay=$((delay * 2 > 30 ? 30 : delay * 2))
  done
}

stopping=0
stop_all() {  # stop the nodes, then the recorder (each supervisor forwards SIGINT to its node)
  [ "$stopping" = 1 ] && return
  stopping=1
  local i
  for i in "${!pids[@]}"; do
    [ "${names[$i]}" = recorder ] || kill -TERM "${pids[$i]}" 2>/dev/null || true
  done
  for i in "${!pids[@]}"; do
    [ "${names[$i]}" = recorder ] || wait_or_kill "${pids[$i]}"
  done
  for i in "${!pids[@]}"; do
    if [ "${names[$i]}" = recorder ]; then kill -TERM "${pids[$i]}" 2>/dev/null || true
      wait_or_kill "${pids[$i]}"; fi
  done
}
wait_or_kill() {  # a supervisor, and its node, gone within 10 s
  local pid="$1" t
  for t in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  pkill -KILL -P "$pid" 2>/dev/null || true
  kill -KILL "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
}
trap 'stop_all; exit 130' INT TERM

if [ "$record" = true ]; then
  launch recorder 0
  # The recorder listens before anything is published, so the bag holds the whole run.
  "$VIRTUAL_ENV/bin/efe-glean" wait-topic "${ns%/}/cmd_vel" --subscribers 1 --timeout 30
fi
if [ "$view" = true ]; then launch view 0; fi
launch maze_sim "$sim_gate"
launch controller "$hop_gate"
launch agent "$hop_gate"

# The stack ends when the simulator has run its trials (it exits 0) or a node refuses its
# configuration (2); a node that dies is restarted by its supervisor, and a recorder that
# reports a fault (1, e.g. a full disk) leaves the rest running.
status=0
running=("${pids[@]}")
while :; do
  ended=0 name=""
  wait -n -p ended "${running[@]}" || status=$?
  for i in "${!pids[@]}"; do [ "${pids[$i]}" = "$ended" ] && name="${names[$i]}"; done
  if [ "$name" = recorder ] && [ "$status" = 1 ]; then
    echo "[start_stack] the recorder stopped (status 1); the stack runs on without it" >&2
    status=0
    keep=()
    for pid in "${running[@]}"; do [ "$pid" = "$ended" ] || keep+=("$pid"); done
    running=("${keep[@]}")
    continue
  fi
  break
done
stop_all
if [ "$record" = true ]; then
  echo "[start_stack] bag: ${LAUNCH_VALUES[bag_dir]}/${LAUNCH_VALUES[bag_name]}"
fi
exit "$status"

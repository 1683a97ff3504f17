#!/usr/bin/env bash
# The main job on the shipped defaults: one seeded Exp. 2 trial through the whole ROS stack
# (simulator, controller, agent, recorder as separate processes), recorded to MCAP; prints
# the outcome and where the bag is.
#   launch_scripts/run_demo.sh [seed:=7] [exp:=2] [any start_stack.sh argument]
# Environment: DEMO_BAG_DIR (default runs/), ROS_DOMAIN_ID (default 0).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
export EFE_SKIP_SETUP=1  # done once above
bag_dir="${DEMO_BAG_DIR:-$EFE_ROOT/runs}"
name="demo-$(date +%Y%m%d-%H%M%S)"
echo "[demo] one teacher trial through the ROS stack (domain $ROS_DOMAIN_ID), recording to $bag_dir/$name"
"$EFE_ROOT/launch_scripts/start_stack.sh" exp:=2 policy:=teacher seed:=7 trials:=1 \
  bag_dir:="$bag_dir" bag_name:="$name" "$@"
efe-glean bag info "$bag_dir/$name"
efe-glean bag outcome "$bag_dir/$name"

#!/usr/bin/env bash
# The main job on the shipped defaults: one seeded EFE-GLean Exp. 2 trial through the whole ROS
# stack (simulator, controller, agent, recorder as separate processes) with the shipped model
# and the paper's planner settings (N = 100 samples, 100 iterations), recorded to MCAP; then a
# figure of the run (maze, path, candidate plans, EFE and prior-preference variance).
#   launch_scripts/run_demo.sh [any efe-glean trial argument, e.g. --seed 3 --samples 30]
# Environment: DEMO_BAG_DIR (default runs/), ROS_DOMAIN_ID (default 0).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
bag_dir="${DEMO_BAG_DIR:-$EFE_ROOT/runs}"
name="demo-$(date +%Y%m%d-%H%M%S)"
echo "[demo] one EFE-GLean Exp. 2 trial through the ROS stack (domain $ROS_DOMAIN_ID), recording to $bag_dir/$name"
status=0
efe-glean trial --ros --exp 2 --agent efe-glean --seed 0 --bag-dir "$bag_dir" --bag-name "$name" "$@" \
  || status=$?
if [ "$status" -eq 2 ]; then exit 2; fi  # the stack did not run: the message says why
efe-glean bag info "$bag_dir/$name"
efe-glean report "$bag_dir/$name" --out "$bag_dir/$name.png"
efe-glean bag outcome "$bag_dir/$name"

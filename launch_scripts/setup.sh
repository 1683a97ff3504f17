#!/usr/bin/env bash
# Idempotent set-up: creates .venv, installs the pinned dependencies of requirements.lock and
# the package itself. A second run with nothing changed only compares two hashes (seconds).
# Usage: launch_scripts/setup.sh            (prints what it does; safe to call from other scripts)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating virtual environment $venv"
  "$python" -m venv "$venv"
fi

# Dependencies: each lock file is reinstalled only when it changes. EFE_WITH_RAY=1 adds the
# optional Ray extra (requirements-ray.lock) for `efe-glean experiment --executor ray`.
install_lock() {  # install_lock FILE HASH-FILE
  local hash
  hash="$(sha256sum "$1" | cut -d' ' -f1)"
  if [ "$(cat "$2" 2>/dev/null)" != "$hash" ]; then
    echo "[setup] installing pinned dependencies ($(basename "$1"))"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$1"
    echo "$hash" > "$2"
  fi
}
install_lock "$root/requirements.lock" "$venv/.deps-hash"
if [ "${EFE_WITH_RAY:-0}" = 1 ]; then
  install_lock "$root/requirements-ray.lock" "$venv/.ray-hash"
fi

# The package: installed like colcon installs it (not editable, so that the ament index
# marker, package.xml, params and launch files land in the venv's share/), refreshed only when
# a file it is built from changes.
pkg_hash="$(cd "$root" && find setup.py setup.cfg package.xml resource config launch \
  efe_glean_ros maze_sim msg_defs -type f ! -name '*.pyc' -print0 \
  | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$venv/.pkg-hash" 2>/dev/null)" != "$pkg_hash" ]; then
  echo "[setup] installing efe_glean_ros into $venv"
  rm -rf "$root/build" "$root"/*.egg-info
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
    --no-build-isolation --force-reinstall "$root"
  rm -rf "$root/build" "$root"/*.egg-info
  # Where `ros2 run` and `ros2 launch` look for a package's executables: <prefix>/lib/<pkg>/
  # (pip puts console scripts in bin/), so that a sourced ROS 2 install with this venv on
  # AMENT_PREFIX_PATH (env.sh) runs the nodes as a colcon install would.
  mkdir -p "$venv/lib/efe_glean_ros"
  "$venv/bin/python" -c 'from importlib.metadata import distribution as d
print("\n".join(e.name for e in d("efe_glean_ros").entry_points if e.group == "console_scripts"))' \
    | while read -r exe; do ln -sfn "../../bin/$exe" "$venv/lib/efe_glean_ros/$exe"; done
  echo "$pkg_hash" > "$venv/.pkg-hash"
fi

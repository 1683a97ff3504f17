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

# Dependencies: reinstall only when the lock file changes.
deps_hash="$(sha256sum "$root/requirements.lock" | cut -d' ' -f1)"
if [ "$(cat "$venv/.deps-hash" 2>/dev/null)" != "$deps_hash" ]; then
  echo "[setup] installing pinned dependencies (requirements.lock)"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/requirements.lock"
  echo "$deps_hash" > "$venv/.deps-hash"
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
  echo "$pkg_hash" > "$venv/.pkg-hash"
fi

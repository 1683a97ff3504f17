#!/usr/bin/env bash
# The test suite, from nothing: sets up .venv (pinned, with the Ray extra), lints, runs pytest.
#   launch_scripts/test.sh [pytest arguments]     e.g. launch_scripts/test.sh -k bag -x
set -euo pipefail
export EFE_WITH_RAY=1  # the suite runs an experiment on a local Ray cluster
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$EFE_ROOT"
echo "[test] ruff check"
ruff check .
echo "[test] pytest"
exec python -m pytest -p no:cacheprovider "$@"

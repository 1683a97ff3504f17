#!/usr/bin/env bash
# The test suite, from nothing: sets up .venv (pinned), lints, runs pytest.
#   launch_scripts/test.sh [pytest arguments]     e.g. launch_scripts/test.sh -k bag -x
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$EFE_ROOT"
echo "[test] ruff check"
ruff check .
echo "[test] pytest"
exec python -m pytest -p no:cacheprovider "$@"

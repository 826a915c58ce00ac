#!/usr/bin/env bash
# Run every test. Installs what is missing (venv, pinned wheels, colcon build) on first use.
# Extra arguments go to pytest, e.g. ./test.sh tests/test_dynamics.py -k wall
set -euo pipefail
cd "$(dirname "$0")"
# shellcheck disable=SC1091
source scripts/setup_env.sh
sapi_setup
exec python -m pytest "$@"

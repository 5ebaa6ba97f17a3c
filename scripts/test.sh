#!/usr/bin/env bash
# Set everything up (idempotent) and run the default test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
exec "${CAMP_VENV:-.venv}/bin/python" -m pytest "$@"

#!/usr/bin/env bash
# Set everything up (idempotent) and run the default test suite.
#
# The suite runs on two pytest-xdist workers (one OpenMP thread each; `--dist loadfile` keeps each
# file's module fixtures, e.g. a trained model, built once). Set CAMP_TEST_WORKERS=0 for one
# process, or pass your own `-n`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
workers="${CAMP_TEST_WORKERS:-2}"
parallel=()
case " $* " in
  *" -n "*|*" -n"[0-9]*|*" --numprocesses"*|*" -p no:xdist "*) ;;
  *) if [ "$workers" != 0 ]; then parallel=(-n "$workers" --dist loadfile); fi ;;
esac
if [ "${#parallel[@]}" -gt 0 ]; then
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
else
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
fi
exec "${CAMP_VENV:-.venv}/bin/python" -m pytest "${parallel[@]}" "$@"

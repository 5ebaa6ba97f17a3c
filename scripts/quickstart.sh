#!/usr/bin/env bash
# The README's main job on a fresh machine: set up; then
#   1. the method: evaluate the shipped CAMP and DP checkpoints (models/memory_t/, trained at the
#      cpu preset; Multi-Goals' at 4x its head steps) of Push-T and of the memory task
#      Multi-Goals, print their tables beside the paper's, write the plots and side-by-side
#      rollout videos (CAMP left, DP right);
#   2. a pipeline check: collect expert demonstrations -> train CAMP and DP (preset "smoke", tiny
#      networks: the rates mean nothing) -> evaluate -> table; replay one demonstration through
#      the simulator (checked exact) to a video.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT="${CAMP_OUT:-out/quickstart}"
TASK="${CAMP_TASK:-MemoryT/MultiGoals-v0}"
PRESET="${CAMP_PRESET:-smoke}"
EPISODES="${CAMP_SHOW_EPISODES:-20}"
SHOW_TASKS="${CAMP_SHOW_TASKS:-MemoryT/PushT-v0 MemoryT/MultiGoals-v0}"
# one thread: the smoke networks are too small to gain from two, and two threads per process
# next to any other busy job made this run take 4.5 min instead of 30 s (OpenMP waiting)
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
VENV="${CAMP_VENV:-.venv}"  # the venv setup.sh made (it honours $CAMP_VENV too)
for show in $SHOW_TASKS; do
  echo "== 1/2 the shipped checkpoints of $show ($EPISODES evaluation episodes each)"
  "$VENV/bin/python" scripts/show_shipped.py --task "$show" --episodes "$EPISODES" \
      --out "$OUT/shipped/${show#*/}"
done
echo "== 2/2 pipeline check: collect -> train (preset $PRESET) -> evaluate"
"$VENV/bin/camp-cli" bench --suite memory-t --preset "$PRESET" --task "$TASK" --out "$OUT/pipeline"
demos="$(ls "$OUT"/pipeline/demos/*.h5 | head -1)"
"$VENV/bin/camp-cli" replay --demos "$demos" --episode 0 --video "$OUT/pipeline/replay.mp4"
echo "done: shipped checkpoints in $OUT/shipped/<task>/ (summary.md, summary.png, camp_vs_dp.mp4);"
echo "      pipeline check in $OUT/pipeline/ (summary.md, videos/, replay.mp4)"

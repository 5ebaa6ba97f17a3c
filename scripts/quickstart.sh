#!/usr/bin/env bash
# The README's main job, end to end on a fresh machine: set up, collect a few expert
# demonstrations of a memory task, replay one through the simulator (checking it is exact) to a video.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT="${CAMP_OUT:-out/quickstart}"
TASK="${CAMP_TASK:-MemoryT/MultiGoals-v0}"
mkdir -p "$OUT"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
.venv/bin/camp-cli collect --task "$TASK" --episodes 5 --seed 0 --out "$OUT/demos.h5"
.venv/bin/camp-cli replay --demos "$OUT/demos.h5" --episode 0 --video "$OUT/episode0.mp4"
echo "done: demonstrations in $OUT/demos.h5, video in $OUT/episode0.mp4"

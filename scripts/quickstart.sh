#!/usr/bin/env bash
# The README's main job, end to end on a fresh machine: set up; collect expert demonstrations of a
# memory task; train CAMP and the memoryless Diffusion Policy (preset "smoke"); evaluate both;
# print the table; replay one demonstration through the simulator (checked exact) to a video.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT="${CAMP_OUT:-out/quickstart}"
TASK="${CAMP_TASK:-MemoryT/MultiGoals-v0}"
PRESET="${CAMP_PRESET:-smoke}"
# one thread: the smoke networks are too small to gain from two, and two threads per process
# next to any other busy job made this run take 4.5 min instead of 30 s (OpenMP waiting)
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
CLI="${CAMP_VENV:-.venv}/bin/camp-cli"  # the venv setup.sh made (it honours $CAMP_VENV too)
"$CLI" bench --suite memory-t --preset "$PRESET" --task "$TASK" --out "$OUT"
demos="$(ls "$OUT"/demos/*.h5 | head -1)"
"$CLI" replay --demos "$demos" --episode 0 --video "$OUT/replay.mp4"
echo "done: table in $OUT/summary.md, plot $OUT/summary.png, rollout videos in $OUT/videos/, replay $OUT/replay.mp4"

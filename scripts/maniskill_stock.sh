#!/usr/bin/env bash
# The rows of docs/results/maniskill_stock.md: motion-planned demos, a `cpu`-preset DP and CAMP,
# and ManiSkill-style 50-episode evaluations for stock ManiSkill tasks (state observations).
#
#   bash scripts/maniskill_stock.sh OUT_DIR [TASK ...]      (default: PickCube-v1 PushCube-v1)
#
# Resumable: a step whose output exists is skipped, and an interrupted training goes on from its
# run folder's train_state.pt. One OpenMP thread per process (these machines have 2 cores; run
# two copies with different tasks to use both). Cost on the 2-core machine: about 1.5 CPU-min to
# collect 100 demos, 20-30 CPU-min to train a model, 1-2 CPU-min to evaluate it.
set -euo pipefail

out=${1:?usage: bash scripts/maniskill_stock.sh OUT_DIR [TASK ...]}
shift
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(PickCube-v1 PushCube-v1)
: "${CAMP_CLI:=camp-cli}"
: "${METHODS=dp camp}"  # METHODS="" only collects
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

mkdir -p "$out/demos" "$out/runs" "$out/evals"
for task in "${tasks[@]}"; do
    demos="$out/demos/${task}__state__pd_ee_pose__100.h5"
    if [ ! -f "$demos" ]; then
        echo "[stock] $task: collecting 100 demonstrations"
        $CAMP_CLI collect --task "$task" --episodes 100 --seed 0 --control-mode pd_ee_pose \
            --out "${demos%.h5}.partial.h5"
        mv "${demos%.h5}.partial.json" "${demos%.h5}.json"
        mv "${demos%.h5}.partial.h5" "$demos"  # last: a file under the final name is complete
    fi
    for method in $METHODS; do
        run="$out/runs/${task}__${method}__s0"
        if [ ! -f "$run/checkpoint/config.json" ]; then
            echo "[stock] $task: training $method"
            $CAMP_CLI train --task "$task" --demos "$demos" --method "$method" --preset cpu \
                --seed 0 --device cpu --run-dir "$run"
        fi
        eval_json="$out/evals/${task}__${method}__s0.json"
        if [ ! -f "$eval_json" ]; then
            echo "[stock] $task: evaluating $method"
            $CAMP_CLI eval --task "$task" --policy "$run" --episodes 50 --ignore-terminations \
                --demos "$demos" --out "$eval_json"
        fi
    done
done
echo "[stock] done: $out/evals"

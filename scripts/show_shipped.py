"""Evaluate the checkpoints the repository ships, beside the paper's numbers, with a video.

For one task of ``models/memory_t/<Task>/<method>/`` (``camp`` and ``dp``): evaluates each on
``--episodes`` evaluation seeds (the committed tables use 50; the quickstart 20), prints a table
beside the paper's, writes the bar plot, and rolls CAMP and DP out side by side on the first
evaluation seed (the finished regions marked) into one mp4.

    python scripts/show_shipped.py --task MemoryT/MultiGoals-v0 --episodes 20 --out out/quickstart/shipped
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    from camp.evaluation import EVAL_SEED_OFFSET, evaluate_policy
    from camp.evaluation.bench import PAPER_RESULTS, markdown_table, plot_summary
    from camp.evaluation.video import side_by_side

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="MemoryT/MultiGoals-v0")
    p.add_argument("--models", default=str(ROOT / "models" / "memory_t"))
    p.add_argument("--methods", nargs="*", default=["camp", "dp"])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default="out/shipped")
    args = p.parse_args()
    folder = Path(args.models) / args.task.split("/")[-1]
    missing = [m for m in args.methods if not (folder / m / "model.safetensors").exists()]
    if missing:
        print(f"no shipped checkpoint for {missing} in {folder}: train one with camp-cli train "
              f"and ship it with camp-cli export", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    row = {}
    for m in args.methods:
        res = evaluate_policy(folder / m, args.task, episodes=args.episodes,
                              obs_mode=_obs_mode(folder / m), num_envs=args.workers,
                              out=out / f"{m}.json")
        d = res.to_dict()
        row[m] = {"success_rate": d["success_rate"], "ci95": d["ci95"],
                  "train_seeds": [_seed(folder / m)], "progress": d["progress"],
                  "paper": PAPER_RESULTS.get(args.task, {}).get(m)}
    summary = {"tasks": {args.task: row}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    table = markdown_table(summary, args.methods)
    (out / "summary.md").write_text(table)
    plot_summary(summary, args.methods, out / "summary.png")
    print(f"\nshipped checkpoints, {args.episodes} evaluation episodes each "
          f"(the committed table has 50):\n")
    print(table)
    video = out / "camp_vs_dp.mp4"
    runs = side_by_side({m.upper(): folder / m for m in args.methods}, args.task,
                        EVAL_SEED_OFFSET, video)
    print("side by side on the first evaluation seed: " + ", ".join(
        f"{k} {'success' if r.success else (r.failure or 'time-out')}" for k, r in runs.items()))
    print(f"wrote {out / 'summary.md'}, {out / 'summary.png'}, {video}")
    return 0


def _obs_mode(folder: Path) -> str:
    from camp.base import trained_obs_mode

    return trained_obs_mode(folder) or "state"


def _seed(folder: Path) -> int:
    return int(json.loads((folder / "config.json").read_text())["params"]["seed"])


if __name__ == "__main__":
    sys.exit(main())

"""Evaluate the checkpoints the repository ships, beside the paper's numbers, with a video.

For one task of ``models/memory_t/<Task>/<method>/`` (``camp`` and ``dp``): evaluates each on
``--episodes`` evaluation seeds (the committed tables use 50; the quickstart 20), prints a table
beside the paper's, writes the bar plot, and rolls CAMP and DP out side by side (the finished
regions marked) into one mp4, on ``--video-seed`` or else on the first evaluation seed where the
first method succeeds and the others fail (the first seed if there is none); it prints how many
seeds went each way, so the chosen episode is not mistaken for the average.

    python scripts/show_shipped.py --task MemoryT/MultiGoals-v0 --episodes 20 --out out/quickstart/shipped
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    from camp.evaluation import evaluate_policy
    from camp.evaluation.bench import PAPER_RESULTS, markdown_table, plot_summary
    from camp.evaluation.video import side_by_side

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="MemoryT/MultiGoals-v0")
    p.add_argument("--models", default=str(ROOT / "models" / "memory_t"))
    p.add_argument("--methods", nargs="*", default=["camp", "dp"])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default="out/shipped")
    p.add_argument("--video-seed", type=int, default=None,
                   help="evaluation seed of the side-by-side video (default: see above)")
    args = p.parse_args()
    folder = Path(args.models) / args.task.split("/")[-1]
    missing = [m for m in args.methods if not (folder / m / "model.safetensors").exists()]
    if missing:
        print(f"no shipped checkpoint for {missing} in {folder}: train one with camp-cli train "
              f"and ship it with camp-cli export", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    row, outcomes = {}, {}
    for m in args.methods:
        res = evaluate_policy(folder / m, args.task, episodes=args.episodes,
                              obs_mode=_obs_mode(folder / m), num_envs=args.workers,
                              out=out / f"{m}.json")
        d = res.to_dict()
        outcomes[m] = {e["seed"]: bool(e["success"]) for e in d["episodes"]}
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
    seed, why = _video_seed(outcomes, args.methods, args.video_seed)
    runs = side_by_side({m.upper(): folder / m for m in args.methods}, args.task, seed, video)
    print(f"side by side on seed {seed} ({why}): " + ", ".join(
        f"{k} {'success' if r.success else (r.failure or 'time-out')}" for k, r in runs.items()))
    print(f"wrote {out / 'summary.md'}, {out / 'summary.png'}, {video}")
    return 0


def _video_seed(outcomes: dict[str, dict[int, bool]], methods: list[str], asked: int | None
                ) -> tuple[int, str]:
    """The asked seed, else the first where ``methods[0]`` alone succeeds, with the counts of
    seeds where each method alone succeeded (the reader's check that the episode is one of many)."""
    seeds = sorted(outcomes[methods[0]])
    alone = {m: [s for s in seeds if outcomes[m][s] and not any(
        outcomes[o][s] for o in methods if o != m)] for m in methods}
    counts = ", ".join(f"{m.upper()} alone succeeded on {len(alone[m])}" for m in methods)
    if asked is not None:
        return asked, f"asked; of the {len(seeds)} evaluated: {counts}"
    if alone[methods[0]]:
        return alone[methods[0]][0], (f"the first where {methods[0].upper()} alone succeeded; of "
                                      f"the {len(seeds)}: {counts}")
    return seeds[0], f"the first evaluation seed; of the {len(seeds)}: {counts}"


def _obs_mode(folder: Path) -> str:
    from camp.base import trained_obs_mode

    return trained_obs_mode(folder) or "state"


def _seed(folder: Path) -> int:
    return int(json.loads((folder / "config.json").read_text())["params"]["seed"])


if __name__ == "__main__":
    sys.exit(main())

"""Copy a bench run's results (not its models or demos) into ``docs/results``.

    python scripts/publish_results.py RUN --name memory_t

writes ``docs/results/<name>.json`` (the summary, in the shape the issue asks for),
``<name>.md`` (the table), ``<name>.png`` (the bar plot), ``<name>_training_curves.png`` and
``<name>/evals/*.json`` (every evaluation, with per-episode seeds, outcomes and failure modes)
and the first ``--videos`` rollout videos of every model (green border: success).
The evaluations are what ``camp-cli bench`` checks to skip finished steps: copy them back into
a run folder's ``evals/`` to resume a reproduction across machines or sessions.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="the bench --out folder")
    ap.add_argument("--name", required=True, help="e.g. memory_t")
    ap.add_argument("--dest", type=Path, default=Path("docs/results"))
    ap.add_argument("--videos", type=int, default=1, help="rollout videos to keep per model")
    args = ap.parse_args()
    run, dest = args.run, args.dest
    if not (run / "summary.json").exists():
        raise SystemExit(f"{run} has no summary.json: run camp-cli bench --out {run} first")
    dest.mkdir(parents=True, exist_ok=True)
    for src, name in [("summary.json", f"{args.name}.json"), ("summary.md", f"{args.name}.md"),
                      ("summary.png", f"{args.name}.png"),
                      ("training_curves.png", f"{args.name}_training_curves.png")]:
        if (run / src).exists():
            shutil.copyfile(run / src, dest / name)
            print(f"{dest / name}")
    evals = dest / args.name / "evals"
    evals.mkdir(parents=True, exist_ok=True)
    for f in sorted((run / "evals").glob("*.json")):
        shutil.copyfile(f, evals / f.name)
    print(f"{evals}/ ({len(list(evals.glob('*.json')))} evaluations)")
    for model in sorted((run / "videos").glob("*")):
        keep = sorted(model.glob("*.mp4"))[: args.videos]
        for f in keep:
            out = dest / args.name / "videos" / model.name / f.name
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, out)


if __name__ == "__main__":
    main()

"""Copy a bench run's results (not its models or demos) into ``docs/results``.

    python scripts/publish_results.py RUN --name memory_t

writes ``docs/results/<name>.json`` (the summary, in the shape the issue asks for),
``<name>.md`` (the table), ``<name>.png`` (the bar plot), ``<name>_training_curves.png`` and
``<name>_outcomes.md`` (successes, time-outs and failure modes per model),
``<name>/evals/*.json`` (every evaluation, with per-episode seeds, outcomes and failure modes)
and the first ``--videos`` rollout videos of every model (green border: success).
The evaluations are what ``camp-cli bench`` checks to skip finished steps: copy them back into
a run folder's ``evals/`` to resume a reproduction across machines or sessions.
"""

from __future__ import annotations

import argparse
import collections
import json
import shutil
from pathlib import Path


#: progress keys that mark a task's memory failure inside a time-out, for tasks that have no
#: failure state (the episode runs on): an Open-Door episode that re-enters a locked handle it
#: had already pulled has made the task's memory error, though it ends by the step limit
MEMORY_FAILURES_IN_TIMEOUTS = {"locked_rehooks_max": "rehooked_locked_handle"}


def outcome_table(evals: list[Path]) -> str:
    """Markdown: per evaluation, successes, time-outs and each task failure mode, and the mean
    steps: whether a policy lacked the skill (time-outs) or the memory (the task's failure).
    A time-out that made a memory error of :data:`MEMORY_FAILURES_IN_TIMEOUTS` is counted in its
    column, marked "(in time-outs)", as well as in the time-outs ("-" where the evaluation did
    not measure it)."""
    rows, modes, in_timeouts = [], set(), set()
    for f in evals:
        r = json.loads(f.read_text())
        eps = r["episodes"]
        fails = collections.Counter(e["failure"] for e in eps if e["failure"] is not None)
        timeouts = [e for e in eps if not e["success"] and e["failure"] is None]
        modes |= set(fails)
        for key, mode in MEMORY_FAILURES_IN_TIMEOUTS.items():
            hits = sum(1 for e in timeouts if e.get("progress", {}).get(key, 0) > 0)
            if any(key in e.get("progress", {}) for e in eps):
                fails[mode] = hits
                in_timeouts.add(mode)
        rows.append((f.stem, r["n_success"], len(eps), len(timeouts), fails, r["mean_steps"]))
    modes = sorted(modes) + sorted(in_timeouts)
    names = [f"`{m}` (in time-outs)" if m in in_timeouts else f"`{m}`" for m in modes]
    head = "| model | success | time-outs | " + "".join(f"{n} | " for n in names) + "mean steps |"
    lines = [head, "|---|---|---|" + "---|" * len(modes) + "---|"]
    for name, ok, n, to, fails, steps in rows:
        cells = "".join(f"{fails.get(m, '-' if m in in_timeouts else 0)} | " for m in modes)
        lines.append(f"| {name} | {ok}/{n} | {to} | {cells}{steps:.0f} |")
    return "\n".join(lines) + "\n"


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
    # a data-scaling table's plot is data_scaling.png (summary.png may be left from a one-count run)
    scaling = "scaling" in json.loads((run / "summary.json").read_text())
    plot = "data_scaling.png" if scaling else "summary.png"
    for src, name in [("summary.json", f"{args.name}.json"), ("summary.md", f"{args.name}.md"),
                      (plot, f"{args.name}.png"),
                      ("training_curves.png", f"{args.name}_training_curves.png")]:
        if (run / src).exists():
            shutil.copyfile(run / src, dest / name)
            print(f"{dest / name}")
    evals = dest / args.name / "evals"
    evals.mkdir(parents=True, exist_ok=True)
    for f in sorted((run / "evals").glob("*.json")):
        shutil.copyfile(f, evals / f.name)
    print(f"{evals}/ ({len(list(evals.glob('*.json')))} evaluations)")
    (dest / f"{args.name}_outcomes.md").write_text(outcome_table(sorted(evals.glob("*.json"))))
    print(dest / f"{args.name}_outcomes.md")
    for model in sorted((run / "videos").glob("*")):
        keep = sorted(model.glob("*.mp4"))[: args.videos]
        for f in keep:
            out = dest / args.name / "videos" / model.name / f.name
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, out)


if __name__ == "__main__":
    main()

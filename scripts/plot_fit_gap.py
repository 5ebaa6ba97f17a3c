"""The fit gap of many models beside their success: does fitting by heart go with failing?

    python scripts/plot_fit_gap.py docs/results/fit_gap/*.json \
        --evals docs/results/fit_gap/evals --evals docs/results/ablations_chunk/evals ... \
        --out docs/results/fit_gap/fit_gap

reads ``camp-cli fit-gap`` reports and, for every model in them, its evaluation (the first
``--evals`` folder holding ``<model>.json``), and writes ``<out>.md`` (one row per model: the
head loss on training and held-out demonstrations, their ratio, the success rate) and
``<out>.png`` (success against the ratio, one marker per report). It prints the rank
correlation of ratio and success over the models of each report that have an evaluation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def method_of(model: str) -> str:
    """``MemoryT_MultiGoals-v0__camp-novq__320__s1`` -> ``camp-novq 320 s1``."""
    parts = model.split("__")
    return " ".join(parts[1:]) if len(parts) >= 4 else model


def find_eval(model: str, folders: list[Path]) -> dict | None:
    for folder in folders:
        path = folder / f"{model}.json"
        if path.exists():
            return json.loads(path.read_text())
    return None


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho (average ranks for ties)."""
    def ranks(a):
        order = np.argsort(a, kind="stable")
        r = np.empty(len(a))
        r[order] = np.arange(len(a))
        for v in np.unique(a):
            r[a == v] = r[a == v].mean()
        return r
    rx, ry = ranks(np.asarray(x, float)), ranks(np.asarray(y, float))
    return float(np.corrcoef(rx, ry)[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("reports", nargs="+", type=Path)
    ap.add_argument("--evals", action="append", type=Path, default=[],
                    help="Folders of evaluations <model>.json (first match wins).")
    ap.add_argument("--out", required=True, type=Path, help="Output stem (.md and .png).")
    args = ap.parse_args()

    lines = ["| report | model | train L_DP | held-out L_DP | ratio | success |",
             "|---|---|---|---|---|---|"]
    groups = {}
    for report in args.reports:
        data = json.loads(report.read_text())
        pts = []
        for m in data["models"]:
            ev = find_eval(m["model"], args.evals)
            succ = "" if ev is None else f"{100 * ev['success_rate']:.0f}% ({ev['n_success']}/" \
                                         f"{ev['n_episodes']})"
            lines.append(f"| {report.stem} | {method_of(m['model'])} | {m['train_loss']:.5f} | "
                         f"{m['heldout_loss']:.5f} | {m['ratio']:.2f} | {succ} |")
            if ev is not None:
                pts.append((m["ratio"], 100 * ev["success_rate"], method_of(m["model"])))
        groups[report.stem] = pts
        if len(pts) >= 3:
            rho = rank_correlation(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
            print(f"{report.stem}: Spearman rho(ratio, success) = {rho:+.2f} over {len(pts)} models")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for (name, pts), marker in zip(groups.items(), "osD^v<>p*"):
        if not pts:
            continue
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], marker=marker, label=name, s=36)
        for x, y, label in pts:
            ax.annotate(label.rsplit(" ", 2)[0] if name.endswith("switches") else label,
                        (x, y), fontsize=6, xytext=(3, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ticks = [t for t in (1, 2, 3, 5, 10, 20, 50, 100)
             if min(p[0] for g in groups.values() for p in g) / 1.5 <= t
             <= max(p[0] for g in groups.values() for p in g) * 1.5]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set_xlabel("held-out / training head loss (log)")
    ax.set_ylabel("success (%)")
    ax.set_title("Fit gap and success, one point per model")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out.with_suffix(".png"), dpi=130)
    print(f"wrote {args.out.with_suffix('.md')} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()

"""Pictures of what a memory holds, drawn from :func:`camp.evaluation.memory_probe.probe_memory`
reports (their JSON, so that saved reports can be drawn again without the models).

:func:`plot_probe`
    One model: how often each feature set gets every hidden flag right across the episode (from
    its first to its last tenth), and how the steps spread over the codebook.
:func:`plot_probe_comparison`
    Several models side by side (the ablation switches, say; reports with one label are pooled
    seeds): the probes' accuracy from ``h_t``, the code and the code index, ``L_rec`` at the end
    of the warm-up and after training, and the codes in use.

``camp-cli probe --plot`` and ``camp-cli probe-compare`` draw them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: the feature sets drawn, in this order, with the names the report gives them
FEATURES = ("lstm h_t", "code m_t", "code index (lookup)", "code m_t + observation",
            "observation")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _flag_rows(report: dict) -> tuple[str | None, list[dict]]:
    """The first flags target of a report and its rows (``None, []`` when it has none)."""
    for row in report["rows"]:
        if row["kind"] == "flags":
            target = row["target"]
            return target, [r for r in report["rows"] if r["target"] == target]
    return None, []


def plot_probe(report: dict, path: str | Path) -> Path:
    """Draw one model's report: accuracy over the episode per feature set (or held-out R^2 per
    feature set for a task whose hidden variable is values), and its codebook's use."""
    plt = _pyplot()
    path = Path(path)
    counts = report.get("code_counts")
    fig, axes = plt.subplots(1, 2 if counts else 1, figsize=(11 if counts else 6, 3.8),
                             squeeze=False)
    ax = axes[0, 0]
    target, rows = _flag_rows(report)
    if target is not None:
        by_name = {r["features"]: r for r in rows}
        for name in FEATURES:
            over = by_name.get(name, {}).get("over_episode")
            if over:
                x = (np.arange(len(over)) + 0.5) * 100 / len(over)
                ax.plot(x, over, marker="o", label=f"{name} ({by_name[name]['all_right']:.2f})")
        ax.set_xlabel("part of the episode (%)")
        ax.set_ylabel(f"every '{target}' flag right (held out)")
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7, title="features (over the episode)", title_fontsize=7)
    else:
        names = [r["features"] for r in report["rows"]]
        r2 = [float(np.nanmean(r["per_dim"])) for r in report["rows"]]
        ax.barh(np.arange(len(names)), r2)
        ax.set_yticks(np.arange(len(names)), [f"{n} ({r['target']})" for n, r in
                                              zip(names, report["rows"])], fontsize=7)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel("held-out R^2 (mean over dimensions; 0 is the mean's)")
    ax.set_title(f"{Path(report['model']).name}: L_rec {report['rec_loss']:.2f}", fontsize=9)
    if counts:
        ax = axes[0, 1]
        c = np.sort(np.asarray(counts))[::-1]
        used = c[c > 0]
        ax.bar(np.arange(len(used)), used, width=1.0)
        ax.set_xlim(-0.5, len(c) - 0.5)  # the empty right end is the dead codes
        ax.set_yscale("log")
        ax.set_xlabel("codes, most used first (none drawn: dead)")
        ax.set_ylabel("steps quantized to the code")
        ax.set_title(f"codebook: perplexity {report['perplexity']:.1f}, {report['codes_used']} of "
                     f"{report['num_codes']} used", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_probe_comparison(reports: dict[str, Sequence[dict]], path: str | Path) -> Path:
    """Draw several models' reports side by side; ``reports`` maps a label to the reports of its
    seeds (bars are their mean, dots each seed)."""
    plt = _pyplot()
    path = Path(path)
    labels = list(reports)
    if not labels:
        raise ValueError("no reports to compare")
    x = np.arange(len(labels))
    fig, axes = plt.subplots(3, 1, figsize=(max(7.0, 1.1 * len(labels) + 2), 10.5))

    def bars(ax, series: dict[str, list[list[float | None]]]) -> None:
        width = 0.8 / len(series)
        for i, (name, per_label) in enumerate(series.items()):
            pos = x - 0.4 + width * (i + 0.5)
            means = [np.mean([v for v in vals if v is not None]) if any(v is not None for v in vals)
                     else np.nan for vals in per_label]
            ax.bar(pos, means, width, label=name)
            for p, vals in zip(pos, per_label):
                pts = [v for v in vals if v is not None]
                ax.plot([p] * len(pts), pts, "k.", ms=4)
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)

    def per_label(getter) -> list[list[float | None]]:
        return [[getter(r) for r in reports[lab]] for lab in labels]

    def all_right(features: str):
        def get(r: dict) -> float | None:
            _, rows = _flag_rows(r)
            return next((row["all_right"] for row in rows if row["features"] == features), None)
        return get

    bars(axes[0], {name: per_label(all_right(name)) for name in
                   ("lstm h_t", "code m_t", "code index (lookup)", "observation")})
    axes[0].set_ylabel("every hidden flag right (held-out steps)")
    axes[0].set_ylim(0, 1)
    axes[0].legend(fontsize=7)
    axes[0].set_title("linear probes of the hidden flags", fontsize=9)
    bars(axes[1], {"end of warm-up (training demos)":
                   per_label(lambda r: r.get("rec_loss_before_finetune")),
                   "after training (probe demos)": per_label(lambda r: r.get("rec_loss"))})
    axes[1].set_ylabel("L_rec")
    axes[1].legend(fontsize=7)
    axes[1].set_title("reconstruction of the past", fontsize=9)
    bars(axes[2], {"codes used": per_label(lambda r: r.get("codes_used")),
                   "perplexity": per_label(lambda r: r.get("perplexity"))})
    axes[2].set_ylabel("codes (of the codebook)")
    axes[2].legend(fontsize=7)
    axes[2].set_title("codebook use (none without VQ)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def load_reports(pairs: Sequence[tuple[str, str | Path]]) -> dict[str, list[dict[str, Any]]]:
    """``(label, report.json)`` pairs into :func:`plot_probe_comparison`'s mapping (a label given
    twice pools its reports), with a clear error for a file that is not a probe report."""
    import json

    out: dict[str, list[dict]] = {}
    for label, file in pairs:
        try:
            report = json.loads(Path(file).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{file}: not a readable JSON probe report ({e}); write one with "
                             f"camp-cli probe --out") from e
        if not isinstance(report, dict) or "rows" not in report or "rec_loss" not in report:
            raise ValueError(f"{file} is not a probe report (no 'rows' / 'rec_loss'); write one "
                             f"with camp-cli probe --out")
        out.setdefault(label, []).append(report)
    return out

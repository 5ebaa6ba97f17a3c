"""Learning curves: evaluate a training run's snapshots and plot success against head steps and
against CPU minutes.

A recipe should be chosen by evidence: a curve that still rises says "more steps", one that is
flat says "change something else". ``fit(..., snapshot_every=N)`` (``camp-cli train
--snapshot-every N``) saves the policy every ``N`` head steps under ``RUN/snapshots/step_<N>/``;
:func:`evaluate_snapshots` rolls each out on the same evaluation seeds (results cached in the
snapshot's ``eval.json``, so a curve grows as the training goes on), and :func:`write_curves`
puts several runs (seeds, recipes) side by side as JSON, a markdown table and a plot.

    camp-cli curve --task MemoryT/PushT-v0 --run runs/pusht_dp_s0 --run runs/pusht_dp_s1 \\
        --episodes 50 --out docs/results/curves/pusht_dp
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from camp.evaluation.bench import progress_cell
from camp.evaluation.rollouts import evaluate_policy, wilson_interval


def snapshot_folders(run_dir: str | Path) -> list[Path]:
    """The run's snapshot folders, in step order (the final checkpoint is not one)."""
    root = Path(run_dir) / "snapshots"
    return sorted(p for p in root.glob("step_*") if (p / "snapshot.json").exists())


def evaluate_snapshots(run_dir: str | Path, task_id: str, episodes: int = 50, seed: int = 0,
                       obs_mode: str | None = None, workers: int = 1, every: int = 1,
                       progress: bool = True) -> list[dict[str, Any]]:
    """Evaluate every ``every``-th snapshot of ``run_dir`` not yet evaluated with these settings;
    return one point per evaluated snapshot (step, CPU minutes, success with its interval, and
    the progress measures).

    Each snapshot's result is kept in its ``eval.json``; a snapshot evaluated with other
    settings (episodes, seed, task) is evaluated again.
    """
    from camp.base import trained_obs_mode

    points = []
    folders = snapshot_folders(run_dir)
    if not folders:
        raise ValueError(f"{run_dir} has no snapshots; train it with --snapshot-every N "
                         "(fit(..., snapshot_every=N))")
    for i, folder in enumerate(folders):
        if i % every and i != len(folders) - 1:
            continue
        info = json.loads((folder / "snapshot.json").read_text())
        settings = {"task": task_id, "episodes": episodes, "seed": seed}
        cached = folder / "eval.json"
        result = json.loads(cached.read_text()) if cached.exists() else None
        if result is None or result.get("curve_settings") != settings:
            mode = obs_mode or trained_obs_mode(folder) or "state"
            res = evaluate_policy(folder, task_id, episodes=episodes, seed=seed, obs_mode=mode,
                                  workers=workers, progress=progress)
            result = res.to_dict()
            result["curve_settings"] = settings
            cached.write_text(json.dumps(result, indent=2))
        points.append(curve_point(info, result))
    return points


def curve_point(info: dict, result: dict) -> dict[str, Any]:
    """One point of a curve from a snapshot's ``snapshot.json`` and its evaluation."""
    prog = result.get("progress") or {}
    return {"step": int(info["step"]), "cpu_minutes": float(info["cpu_s"]) / 60.0,
            "success_rate": float(result["success_rate"]), "ci95": list(result["ci95"]),
            "n_episodes": int(result["n_episodes"]), "failures": result.get("failures", {}),
            "progress": prog}


def write_curves(runs: dict[str, list[dict]], out: str | Path, title: str = "",
                 plotted: Sequence[str] | None = None) -> dict[str, Path]:
    """Write ``out.json``, ``out.md`` (a table per run) and ``out.png`` (success and, where the
    task measures one, its progress against head steps and against CPU minutes) of the runs
    named in ``plotted`` (default: all; the tables hold every run)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = {"json": out.with_suffix(".json"), "md": out.with_suffix(".md"),
             "png": out.with_suffix(".png")}
    paths["json"].write_text(json.dumps({"title": title, "runs": runs}, indent=2))
    lines = [f"# {title}" if title else "# Learning curves", ""]
    for name, pts in runs.items():
        lines += [f"## {name}", "", "| head steps | CPU min | success [95% CI] | progress | "
                  "failures |", "|---|---|---|---|---|"]
        for p in pts:
            fails = ", ".join(f"{k} {v}" for k, v in sorted(p["failures"].items())) or "-"
            lo, hi = p["ci95"]
            lines.append(f"| {p['step']} | {p['cpu_minutes']:.1f} | {100 * p['success_rate']:.0f} "
                         f"[{100 * lo:.0f}, {100 * hi:.0f}] | {progress_cell(p['progress'])} | "
                         f"{fails} |")
        lines.append("")
    paths["md"].write_text("\n".join(lines))
    plot_curves(runs if plotted is None else {n: runs[n] for n in plotted}, paths["png"], title)
    return paths


#: the progress measure a curve's second row draws: the first a task has (key, label, top)
_PLOTTED_MEASURES = (("coverage_max", "mean max coverage", 1.0),
                     ("goals_done_max", "mean goals reached", 3.0),
                     ("blocks_placed_max", "mean blocks placed", 2.0),
                     ("red_in_buffer_max", "red parked (share)", 1.0))


def plot_curves(runs: dict[str, list[dict]], path: Path, title: str = "") -> Path:
    """Success (with its interval) and the task's progress measure against head steps and CPU
    minutes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measure = next((m for m in _PLOTTED_MEASURES
                    if any(m[0] in p["progress"] for pts in runs.values() for p in pts)), None)
    has_cov = measure is not None
    nrows = 2 if has_cov else 1
    fig, axes = plt.subplots(nrows, 2, figsize=(11, 3.6 * nrows), squeeze=False)
    for name, pts in runs.items():
        if not pts:
            continue
        for col, xkey in enumerate(("step", "cpu_minutes")):
            x = np.array([p[xkey] for p in pts])
            y = np.array([p["success_rate"] for p in pts])
            lo = np.array([p["ci95"][0] for p in pts])
            hi = np.array([p["ci95"][1] for p in pts])
            ax = axes[0, col]
            line, = ax.plot(x, 100 * y, marker="o", label=name)
            ax.fill_between(x, 100 * lo, 100 * hi, alpha=0.15, color=line.get_color())
            if has_cov:
                c = [p["progress"].get(measure[0], np.nan) for p in pts]
                axes[1, col].plot(x, c, marker="o", color=line.get_color(), label=name)
    for col, label in enumerate(("head steps", "CPU minutes")):
        axes[0, col].set_ylabel("success % (strict)")
        axes[0, col].set_ylim(0, 100)
        axes[-1, col].set_xlabel(label)
        if has_cov:
            axes[1, col].set_ylabel(measure[1])
            axes[1, col].set_ylim(0, measure[2])
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pooled(points_per_run: Sequence[list[dict]]) -> list[dict]:
    """Pool runs of the same recipe (other training seeds) step by step: the success over all
    their episodes with its interval, CPU minutes averaged; steps missing in a run are left out."""
    steps = sorted(set.intersection(*[{p["step"] for p in pts} for pts in points_per_run]))
    out = []
    for s in steps:
        ps = [next(p for p in pts if p["step"] == s) for pts in points_per_run]
        n = sum(p["n_episodes"] for p in ps)
        k = int(round(sum(p["success_rate"] * p["n_episodes"] for p in ps)))
        prog = {}
        for key in sorted({k2 for p in ps for k2 in p["progress"]}):
            prog[key] = float(np.mean([p["progress"][key] for p in ps if key in p["progress"]]))
        fails: dict[str, int] = {}
        for p in ps:
            for key, v in p["failures"].items():
                fails[key] = fails.get(key, 0) + v
        out.append({"step": s, "cpu_minutes": float(np.mean([p["cpu_minutes"] for p in ps])),
                    "success_rate": k / n, "ci95": list(wilson_interval(k, n)), "n_episodes": n,
                    "failures": fails, "progress": prog})
    return out


__all__ = ["snapshot_folders", "evaluate_snapshots", "curve_point", "write_curves",
           "plot_curves", "pooled"]

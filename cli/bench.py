"""``camp-cli bench``: the reproduction pipeline (demos -> train -> eval -> table), resumable."""

from __future__ import annotations

import click

from cli import RESUME_HINT


@click.command()
@click.option("--suite", default="memory-t", show_default=True,
              help="Benchmark suite: memory-t (Memory-T-Bench) or memory-manip (Memory-Manip-Bench).")
@click.option("--preset", default="cpu", show_default=True, help="smoke, cpu or paper.")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Run folder.")
@click.option("--task", "tasks", multiple=True, help="Only these tasks (repeatable).")
@click.option("--method", "methods", multiple=True,
              help="Methods (repeatable): camp, dp, dp-history, ptp, act, camp-raw, camp-dft, "
                   "camp-novq, camp-joint, camp-freeze, camp-finetune. Default: camp and dp.")
@click.option("--demos", "n_demos", type=click.IntRange(min=1), default=None,
              help="Demonstrations per task (default: the preset's).")
@click.option("--train-seed", "train_seeds", type=int, multiple=True,
              help="Training seeds (repeatable; default: the preset's).")
@click.option("--episodes", "eval_episodes", type=click.IntRange(min=1), default=None,
              help="Evaluation episodes per model (default: the preset's).")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Rollout processes.")
@click.option("--obs-mode", default=None,
              help="Observation mode of demos and evaluation (default: the preset's; state for "
                   "memory-manip).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override an estimator hyperparameter (JSON value), e.g. --set "
                   "finetune_steps=8000; each method takes the ones it has. Use a fresh --out "
                   "for each setting.")
@click.option("--action-noise", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="Collect DART-style demonstrations with this much noise on the executed "
                   "actions (a fraction of the action range; see camp-cli collect).")
@click.option("--videos", "n_videos", type=click.IntRange(min=0), default=2, show_default=True,
              help="Evaluation episodes recorded as videos per model.")
@click.option("--table-only", is_flag=True,
              help="Only write the table from the evaluations already in --out (collect, train "
                   "and evaluate nothing): a long run's results so far.")
@click.option("--quiet", is_flag=True)
def bench(suite: str, preset: str, out: str, tasks: tuple, methods: tuple, n_demos: int | None,
          train_seeds: tuple, eval_episodes: int | None, workers: int | None,
          obs_mode: str | None, overrides: tuple, action_noise: float, n_videos: int,
          table_only: bool, quiet: bool) -> None:
    """Collect, train CAMP and DP, evaluate, and write a table beside the paper's numbers."""
    from camp.evaluation.bench import BenchConfig, run_bench
    from cli.train import _parse_overrides

    cfg = BenchConfig(suite=suite, preset=preset, out=out, tasks=list(tasks),
                      methods=list(methods) or ["camp", "dp"], n_demos=n_demos,
                      train_seeds=list(train_seeds) or None, eval_episodes=eval_episodes,
                      workers=workers, obs_mode=obs_mode,
                      overrides=_parse_overrides(overrides), action_noise=action_noise,
                      n_videos=n_videos, table_only=table_only)
    click.get_current_context().meta[RESUME_HINT] = "the same command resumes where this stopped"
    try:
        run_bench(cfg, progress=not quiet)
    except ValueError as e:
        raise click.ClickException(str(e)) from e
    click.echo((click.open_file(f"{out}/summary.md").read()))

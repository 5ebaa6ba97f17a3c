"""``camp-cli bench``: the reproduction pipeline (demos -> train -> eval -> table), resumable."""

from __future__ import annotations

from pathlib import Path

import click

from cli import RESUME_HINT


@click.command()
@click.option("--suite", default="memory-t", show_default=True,
              help="Benchmark suite: memory-t (Memory-T-Bench), memory-manip (Memory-Manip-Bench), "
                   "or the paper's analyses on Multi-Goals: ablations (Table 3: every switch, "
                   "2 seeds) and data-scaling (CAMP and DP at 80, 160, 240, 320 demos, 2 seeds).")
@click.option("--preset", default="cpu", show_default=True, help="smoke, cpu or paper.")
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Run folder.")
@click.option("--task", "tasks", multiple=True, help="Only these tasks (repeatable).")
@click.option("--method", "methods", multiple=True,
              help="Methods (repeatable): camp, dp, dp-history, ptp, act, camp-raw, camp-dft, "
                   "camp-novq, camp-joint, camp-freeze, camp-finetune. Default: the suite's "
                   "(camp and dp for the benchmarks).")
@click.option("--demos", "n_demos", type=click.IntRange(min=1), multiple=True,
              help="Demonstrations per task (default: the preset's); repeat it for a "
                   "data-scaling run over several counts.")
@click.option("--train-seed", "train_seeds", type=int, multiple=True,
              help="Training seeds (repeatable; default: the preset's).")
@click.option("--episodes", "eval_episodes", type=click.IntRange(min=1), default=None,
              help="Evaluation episodes per model (default: the preset's).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes for rollouts: evaluation and demonstration collection (with --jobs, "
                   "one each unless given).")
@click.option("--obs-mode", default=None,
              help="Observation mode of demos and evaluation (default: the preset's; state for "
                   "memory-manip).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override an estimator hyperparameter (JSON value), e.g. --set "
                   "finetune_steps=8000; each method takes the ones it has. Use a fresh --out "
                   "for each setting: a folder's models of another setting are refused.")
@click.option("--action-noise", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="Collect DART-style demonstrations with this much noise on the executed "
                   "actions (a fraction of the action range; see camp-cli collect).")
@click.option("--videos", "n_videos", type=click.IntRange(min=0), default=2, show_default=True,
              help="Evaluation episodes recorded as videos per model.")
@click.option("--table-only", is_flag=True,
              help="Only write the table from the evaluations already in --out (collect, train "
                   "and evaluate nothing): a long run's results so far.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Run the (task, method, seed) jobs on this many local worker processes (one "
                   "OpenMP thread each), then write the table. A SIGTERM or Ctrl-C stops "
                   "them too; they save their training state and the same command resumes.")
@click.option("--shard", default=None, metavar="I/N",
              help="Be worker I of N (0-based): run the jobs j with j %% N == I, e.g. one per "
                   "machine sharing --out; then `--table-only` writes the table from what "
                   "they wrote.")
@click.option("--memory-from", type=click.Path(exists=True, file_okay=False), default=None,
              help="Another bench folder: each CAMP job takes its memory pretraining from the "
                   "job of the same name there (or its camp job, for camp-freeze, "
                   "camp-finetune, camp-novq) when that one kept it; a variant of the head "
                   "training then skips its pretraining, to the same result.")
@click.option("--quiet", is_flag=True)
def bench(suite: str, preset: str, out: str, tasks: tuple, methods: tuple, n_demos: tuple,
          train_seeds: tuple, eval_episodes: int | None, workers: int | None,
          obs_mode: str | None, overrides: tuple, action_noise: float, n_videos: int,
          table_only: bool, jobs: int, shard: str | None, memory_from: str | None,
          quiet: bool) -> None:
    """Collect, train CAMP and DP, evaluate, and write a table beside the paper's numbers."""
    from camp.evaluation.bench import BenchConfig, run_bench, run_sharded
    from cli.train import _parse_overrides

    part = None
    if shard is not None:
        try:
            i, n = (int(x) for x in shard.split("/"))
        except ValueError:
            raise click.BadParameter(f"{shard!r} is not I/N (e.g. 0/4)", param_hint="--shard")
        if not 0 <= i < n:
            raise click.BadParameter(f"I must be in [0, {n - 1}]", param_hint="--shard")
        part = (i, n)
    if part is not None and jobs > 1:
        raise click.UsageError("--shard makes this process one worker; --jobs starts workers: "
                               "pass one of them")

    cfg = BenchConfig(suite=suite, preset=preset, out=out, tasks=list(tasks),
                      methods=list(methods) or None,
                      n_demos=n_demos[0] if len(n_demos) == 1 else None,
                      demo_counts=list(n_demos) if len(n_demos) > 1 else None,
                      train_seeds=list(train_seeds) or None, eval_episodes=eval_episodes,
                      workers=workers, obs_mode=obs_mode,
                      overrides=_parse_overrides(overrides), action_noise=action_noise,
                      n_videos=n_videos, table_only=table_only, shard=part,
                      memory_from=Path(memory_from) if memory_from else None)
    click.get_current_context().meta[RESUME_HINT] = "the same command resumes where this stopped"
    try:
        if jobs > 1 and not table_only:
            run_sharded(cfg, jobs, progress=not quiet)
        else:
            run_bench(cfg, progress=not quiet)
    except (ValueError, RuntimeError) as e:
        raise click.ClickException(str(e)) from e
    if part is None:
        click.echo(Path(out, "summary.md").read_text())

"""``camp-cli probe`` and ``camp-cli handover``: what a trained memory holds, and whether the
policy acts on it (:mod:`camp.evaluation.memory_probe`)."""

from __future__ import annotations

import tempfile

import click


@click.command()
@click.option("--policy", "policy_dir", required=True, type=click.Path(exists=True, file_okay=False),
              help="A saved CAMP policy (or a run folder holding one).")
@click.option("--demos", required=True, type=click.Path(exists=True, dir_okay=False),
              help="Demonstrations with env_states (camp-cli collect records them), e.g. the "
                   "training demos or fresh ones.")
@click.option("--task", "task_id", default=None,
              help="Task whose hidden state to probe for (default: the demos' task).")
@click.option("--hidden", default=None,
              help="START:STOP columns of flat env_states to probe for instead of what the "
                   "task names (any task).")
@click.option("--episodes", type=click.IntRange(min=2), default=None,
              help="Use only the first N demonstrations.")
@click.option("--rollouts", type=click.IntRange(min=0), default=0, show_default=True,
              help="Also score the h_t probe on this many of the policy's own episodes.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write a JSON report.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG: each feature set's accuracy over the episode, the codebook's use.")
def probe(policy_dir: str, demos: str, task_id: str | None, hidden: str | None,
          episodes: int | None, rollouts: int, out: str | None, plot: str | None) -> None:
    """Linear probes of the hidden task state from the memory, codebook use and L_rec."""
    from camp.base import load, trained_obs_mode
    from camp.data import load_dataset
    from camp.evaluation.memory_probe import (format_probe, memory_targets, probe_memory,
                                              probe_rollouts, trace_memory, write_json)

    ds = load_dataset(demos, episodes=episodes, load_env_states=True)
    task_id = task_id or ds.env_id
    if task_id is None:
        raise click.UsageError(f"{demos} does not record its task: pass --task")
    eps = list(ds)
    targets = memory_targets(task_id, [ep.env_states for ep in eps], hidden,
                             lengths=[len(ep.actions) for ep in eps])
    est = load(policy_dir, device="cpu")
    trace = trace_memory(est, eps)
    report = probe_memory(est, eps, targets, model_name=policy_dir, trace=trace)
    if rollouts:
        probe_rollouts(est, report, trace, targets, task_id, rollouts,
                       trained_obs_mode(policy_dir) or "state", hidden)
    click.echo(format_probe(report))
    if out:
        write_json(report.to_dict(), out)
        click.echo(f"wrote {out}")
    if plot:
        from camp.evaluation.probe_figures import plot_probe

        click.echo(f"wrote {plot_probe(report.to_dict(), plot)}")


@click.command("probe-compare")
@click.argument("reports", nargs=-1, required=True, metavar="LABEL=REPORT.json...")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The PNG to write.")
def probe_compare(reports: tuple[str, ...], out: str) -> None:
    """Draw several camp-cli probe reports side by side (a label given twice pools its seeds):
    the probes' accuracy, L_rec after the warm-up and after training, the codebook's use."""
    from camp.evaluation.probe_figures import load_reports, plot_probe_comparison

    pairs = []
    for item in reports:
        label, sep, file = item.partition("=")
        if not sep or not label or not file:
            raise click.BadParameter(f"{item!r}: give each report as LABEL=REPORT.json, e.g. "
                                     f"camp=probe_camp.json", param_hint="REPORTS")
        pairs.append((label, file))
    try:
        grouped = load_reports(pairs)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="REPORTS") from e
    click.echo(f"wrote {plot_probe_comparison(grouped, out)}")


@click.command()
@click.option("--policy", "policy_dirs", required=True, multiple=True,
              type=click.Path(exists=True, file_okay=False),
              help="A saved policy (repeatable: every one gets the same handovers).")
@click.option("--task", "task_id", default=None,
              help="Task (default: the one the first policy was trained on).")
@click.option("--episodes", type=click.IntRange(min=1), default=40, show_default=True,
              help="Fresh expert demonstrations to hand over from (seeds 200,000 up).")
@click.option("--after", type=click.IntRange(min=1), default=None,
              help="Hand over once the hidden state has changed this many times (default: "
                   "the task's decision point, e.g. Multi-Goals' second region done, Find-Soda's "
                   "first drawer found empty).")
@click.option("--budget", type=click.IntRange(min=1), default=None,
              help="Policy steps after the handover (default: 200 on Memory-T, a Memory-Manip "
                   "search's whole episode limit).")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write a JSON report.")
def handover(policy_dirs: tuple[str, ...], task_id: str | None, episodes: int, after: int | None,
             budget: int | None, out: str | None) -> None:
    """Teacher-force an expert's history into the policy, then let it decide where to go."""
    import json

    from camp.base import load, trained_obs_mode
    from camp.evaluation.memory_probe import fresh_demos, handover as run, handover_setting
    from camp.evaluation.memory_probe import write_json

    first = json.loads((_folder(policy_dirs[0]) / "config.json").read_text())
    task_id = task_id or first.get("spec", {}).get("env_id")
    if task_id is None:
        raise click.UsageError("the policy does not record its task: pass --task")
    obs_mode = trained_obs_mode(policy_dirs[0]) or "state"
    after, budget, what = handover_setting(task_id, after, budget)
    click.echo(f"{task_id}: handing over at {what}, then {budget} policy steps; {episodes} fresh "
               f"expert demonstrations")
    with tempfile.TemporaryDirectory() as tmp:
        demos = fresh_demos(task_id, episodes, tmp, obs_mode=obs_mode)
    report = {}
    for policy_dir in policy_dirs:
        outcomes = run(load(policy_dir, device="cpu"), task_id, demos, after=after,
                       budget=budget, obs_mode=obs_mode)
        n = sum(v for k, v in outcomes.items() if k != "no handover point")
        cells = ", ".join(f"{k} {v}" for k, v in outcomes.most_common())
        click.echo(f"{policy_dir}: {n} handovers: {cells}; success "
                   f"{100 * outcomes['success'] / max(n, 1):.0f}%")
        report[policy_dir] = dict(outcomes)
    if out:
        write_json({"task": task_id, "after": after, "budget": budget, "outcomes": report}, out)
        click.echo(f"wrote {out}")


def _folder(path: str):
    from camp.base import saved_folder

    return saved_folder(path)

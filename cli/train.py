"""``camp-cli train``: fit CAMP, a baseline or an ablation on a demonstration file."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import click

from cli import RESUME_HINT


def _parse_overrides(pairs: tuple[str, ...]) -> dict:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise click.BadParameter(f"{pair!r} is not KEY=VALUE (e.g. --set finetune_steps=500)")
        key, value = pair.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value  # a bare string, e.g. --set recon_target=dft
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


@click.command()
@click.option("--task", required=True, help="Task id the demos come from, e.g. MemoryT/MultiGoals-v0.")
@click.option("--demos", "demos", required=True, type=click.Path(exists=True, dir_okay=True),
              help="Demonstrations (.h5 with its .json, or a Diffusion Policy .zarr).")
@click.option("--method", default="camp", show_default=True,
              help="camp; a baseline: dp, dp-history, ptp, act; or an ablation: camp-raw, "
                   "camp-dft, camp-novq, camp-joint, camp-freeze, camp-finetune.")
@click.option("--preset", default="cpu", show_default=True,
              type=click.Choice(["smoke", "cpu", "paper"]), help="Hyperparameter preset.")
@click.option("--out", type=click.Path(file_okay=False),
              help="Folder for run folders ({task}__{method}__{seed}__{time}).")
@click.option("--run-dir", type=click.Path(file_okay=False),
              help="This run folder instead of a new one under --out; a fit stopped there "
                   "(Ctrl-C, SIGTERM, a crash) goes on from its last saved state.")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda, ...")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a hyperparameter (JSON value), e.g. --set finetune_steps=500.")
@click.option("--num-processes", type=click.IntRange(min=1), default=1, show_default=True,
              help="Data-parallel training on this many processes (torchrun; one GPU each "
                   "with CUDA): the batch is split between them, gradients are averaged, rank "
                   "0 writes the run folder.")
@click.option("--snapshot-every", default=0, show_default=True, type=click.IntRange(min=0),
              help="Save the policy every N head steps under RUN/snapshots/ (the points of a "
                   "learning curve: camp-cli curve); 0 saves none.")
@click.option("--memory-from", type=click.Path(exists=True),
              help="CAMP: take the memory pretraining from this run folder (or its "
                   "pretrained_memory.pt) instead of repeating it; it must be this setting's up "
                   "to the head training (another commitment, rec_weight, step count, U-Net...) "
                   "on the same demos and seed, and the fit then ends as if it had pretrained.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
def train(task: str, demos: str, method: str, preset: str, out: str | None, run_dir: str | None,
          seed: int, device: str, overrides: tuple[str, ...], num_processes: int,
          snapshot_every: int, memory_from: str | None, quiet: bool) -> None:
    """Train a policy on demonstrations; the run folder holds config, metrics and checkpoint/.

    The training state is saved in the run folder every few minutes and when stopped; the same
    command with ``--run-dir`` set to that folder resumes it (with any --num-processes).
    """
    from camp.data import load_dataset
    from camp.policies import METHODS, make_policy
    from camp.training import run_name

    if method not in METHODS:
        raise click.BadParameter(f"unknown method {method!r}; choose from {sorted(METHODS)}",
                                 param_hint="--method")
    dataset = load_dataset(demos)
    if dataset.env_id is not None and dataset.env_id != task:
        raise click.UsageError(f"{demos} holds demonstrations of {dataset.env_id}, not {task}: "
                               f"pass --task {dataset.env_id} or other demos")
    est = make_policy(method, preset=preset, seed=seed, device=device, verbose=not quiet,
                      **_parse_overrides(overrides))
    if (out is None) == (run_dir is None):
        raise click.UsageError("pass --out (a new run folder in it) or --run-dir (that folder)")
    folder = Path(run_dir) if run_dir is not None else Path(out) / run_name(task, method, seed)
    click.get_current_context().meta[RESUME_HINT] = \
        f"resume: the same command with --run-dir {folder}"
    if _finished(folder, est, task, demos, snapshot_every):
        return
    if num_processes > 1 and "LOCAL_RANK" not in os.environ:
        _launch(num_processes, folder, task, demos, method, preset, seed, device, overrides,
                snapshot_every, quiet, memory_from)
        return
    main = os.environ.get("RANK", "0") == "0"  # under torchrun, rank 0 speaks
    if main:
        click.echo(f"training {method} ({preset}) on {len(dataset)} demos of {task} -> {folder}")
    try:
        est.fit(dataset, run_dir=folder, snapshot_every=snapshot_every, memory_from=memory_from)
    except (ValueError, FileNotFoundError) as e:
        if memory_from is None:
            raise
        raise click.UsageError(str(e)) from e
    if main:
        _say_next(task, demos, folder, snapshot_every)


def _finished(folder: Path, est, task: str, demos: str, snapshot_every: int) -> bool:
    """True (and says so) when ``folder`` holds this command's finished training: rerunning the
    command that made it is then a no-op, not a new training over its checkpoint. A finished
    training of another setting is refused, naming the fix."""
    from camp.base import describe_differences, setting_differences

    done = folder / "checkpoint" / "meta.json"
    if not done.exists() or (folder / "train_state.pt").exists():
        return False  # nothing trained yet, or a training to resume
    differ = setting_differences(folder / "checkpoint", est)
    if differ:
        shown = describe_differences(differ)
        raise click.UsageError(f"{folder} holds a finished training of another setting ({shown}): "
                               f"pass a new --run-dir, or delete {folder / 'checkpoint'} to "
                               "train this one over it")
    click.echo(f"{folder} holds this training, finished: nothing to do")
    _say_next(task, demos, folder, snapshot_every)
    return True


def _say_next(task: str, demos: str, folder: Path, snapshot_every: int) -> None:
    """Where the policy is and the commands that evaluate it."""
    click.echo(f"saved {folder / 'checkpoint'}")
    click.echo(f"evaluate it: camp-cli eval --task {task} --policy {folder / 'checkpoint'} "
               f"--episodes 50 --demos {demos} --out {folder / 'eval.json'}")
    if snapshot_every:
        click.echo(f"its learning curve: camp-cli curve --task {task} --run {folder} "
                   f"--out {folder / 'curve'}")


def _launch(n: int, folder: Path, task: str, demos: str, method: str, preset: str, seed: int,
            device: str, overrides: tuple[str, ...], snapshot_every: int, quiet: bool,
            memory_from: str | None = None) -> None:
    """Run this training on ``n`` processes under torchrun, all in the one run folder."""
    from camp.distributed import launch_command

    args = ["train", "--task", task, "--demos", str(demos), "--method", method, "--preset",
            preset, "--run-dir", str(folder), "--seed", str(seed), "--device", device]
    for pair in overrides:
        args += ["--set", pair]
    if snapshot_every:
        args += ["--snapshot-every", str(snapshot_every)]
    if memory_from:
        args += ["--memory-from", str(memory_from)]
    if quiet:
        args.append("--quiet")
    click.echo(f"training {method} ({preset}) on {n} processes (torchrun) -> {folder}")
    rc = subprocess.call(launch_command(n, args))
    if rc != 0:
        raise click.ClickException(f"the {n}-process training exited with status {rc}; "
                                   f"resume: the same command with --run-dir {folder}")

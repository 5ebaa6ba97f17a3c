"""Frame strips of the Memory-Manip-Bench tasks: what the two cameras show at the moments that matter.

Usage::

    python scripts/maniskill_frame_strips.py [--task ID ...] [--seed 0] [--out maniskill_tasks/docs]

For every task, one expert episode (state mode; the cameras are rendered only at the chosen
steps) in which the expert's first attempt fails: the hidden variable is set so that its last
choice is the right one. Frames: the start; the end of every attempt's decisive waypoint (the
definition's ``EVIDENCE_WAYPOINT``: an empty drawer pulled out, a locked handle pulled, ...), the
last one showing the hidden evidence; for Block-Swap, the end of every release instead, the
second one being the mid-task frame in which A is empty and unmarked; and the end of the
episode (the plan's last waypoint held: the right drawer open, the door swung, ...). Top row: third-person
camera, bottom row: wrist camera, both at the observation resolution (128 x 128), unscaled.
Writes ``<out>/<TaskName>.png``.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import click
import numpy as np


def definition_of(task_id: str):
    """The definition module of a task id (``MemoryManip/FindSoda-v1`` -> ``memory_manip.find_soda``)."""
    name = task_id.split("/")[-1].rsplit("-", 1)[0]
    snake = "".join("_" + c.lower() if c.isupper() else c for c in name).lstrip("_")
    return importlib.import_module(f"memory_manip.{snake}")


def strip_frames(task_id: str, seed: int) -> tuple[list[dict], list[str]]:
    """Camera frames (``{"third_rgb", "wrist_rgb"}``) of one expert episode and what each one shows."""
    import maniskill_tasks

    definition = definition_of(task_id)
    env = maniskill_tasks.make_env(task_id, obs_mode="state", ignore_terminations=True)
    expert = maniskill_tasks.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset()
    options = None
    if definition.EVIDENCE_WAYPOINT is not None:
        options = definition.target_options(env.unwrapped.episode, int(expert.order[-1]))
        obs, info = env.reset(seed=seed, options=options)
        expert.reset()
    key = definition.EVIDENCE_WAYPOINT or "release"
    frames, notes = [env.unwrapped.render_cameras()], ["start"]
    label = expert.current_label
    for _ in range(env.max_episode_steps):
        a = expert.act(obs, info)
        if label.startswith(key) and expert.current_label != label:
            frames.append(env.unwrapped.render_cameras())
            notes.append(label)
        label = expert.current_label
        obs, _, _, trunc, info = env.step(a)
        if expert.done or trunc:
            break
    frames.append(env.unwrapped.render_cameras())
    notes.append(f"end ({label}; {'success' if info['is_success'] else 'no success'})")
    env.close()
    return frames, notes


@click.command()
@click.option("--task", "tasks", multiple=True, help="task id(s); default: all")
@click.option("--seed", default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False), default="maniskill_tasks/docs", show_default=True)
def main(tasks: tuple, seed: int, out: str) -> None:
    """Write one frame strip PNG per task."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import imageio.v2 as imageio

    import maniskill_tasks

    Path(out).mkdir(parents=True, exist_ok=True)
    for task_id in tasks or maniskill_tasks.TASK_IDS:
        frames, notes = strip_frames(task_id, seed)
        gap = np.full((frames[0]["third_rgb"].shape[0], 2, 3), 255, np.uint8)
        rows = [np.concatenate(sum(([f[k], gap] for f in frames), [])[:-1], axis=1) for k in ("third_rgb", "wrist_rgb")]
        image = np.concatenate([rows[0], np.full((2, rows[0].shape[1], 3), 255, np.uint8), rows[1]], axis=0)
        path = Path(out) / f"{task_id.split('/')[-1].rsplit('-', 1)[0]}.png"
        imageio.imwrite(path, image)
        print(f"{path}: " + " | ".join(notes))


if __name__ == "__main__":
    main()

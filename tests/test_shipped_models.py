"""The checkpoints the repository ships (models/memory_t/<Task>/<method>/ and
models/memory_manip/<Task>/<method>/) load with today's code, record the task their folder
names, and act in it: a change of the checkpoint format or of a policy's inference path that
would strand them fails here, not in a newcomer's quickstart."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from project_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.parent for p in (ROOT / "models" / "memory_t").glob("*/*/model.safetensors"))
SHIPPED_MANIP = sorted(p.parent for p in (ROOT / "models" / "memory_manip").glob("*/*/model.safetensors"))
MANIP_EVALS = ROOT / "docs" / "results" / "memory_manip" / "evals"


def test_the_quickstart_task_ships_camp_and_dp():
    folder = ROOT / "models" / "memory_t" / "MultiGoals-v0"
    assert (folder / "camp" / "model.safetensors").exists()
    assert (folder / "dp" / "model.safetensors").exists()


@pytest.mark.parametrize("folder", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_shipped_checkpoint_loads_and_acts_in_its_task(folder: Path):
    from camp import envs
    from camp.base import load, trained_obs_mode
    from camp.evaluation import EVAL_SEED_OFFSET
    from camp.evaluation.rollouts import recorded_task

    policy = load(folder)
    assert json.loads((folder / "config.json").read_text())["method"] == folder.name
    assert recorded_task(folder)["env_id"] == f"MemoryT/{folder.parent.name}"
    # inference weights only: the training weights and the per-step history stay out of the repository
    assert not (folder / "model_raw.safetensors").exists()
    task = f"MemoryT/{folder.parent.name}"
    env = envs.make_env(task, obs_mode=trained_obs_mode(folder) or "state")
    actor = policy.as_policy()
    actor.reset()
    obs, _ = env.reset(seed=EVAL_SEED_OFFSET)
    sim = env.unwrapped.sim
    start = _gap(sim)
    path = []
    for _ in range(24):
        action = actor.act(obs)
        assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))
        obs, *_ = env.step(action)
        path.append(tuple(sim.agent.position))
    if len(sim.blocks) > 1:
        # the Swap tasks begin the same way in every episode (red to the buffer): the policy
        # follows its demonstrator (the shipped ones stay within 18 px of the expert here)
        expert_path = _expert_path(task, EVAL_SEED_OFFSET, len(path))
        assert np.hypot(*(np.subtract(path, expert_path)).T).max() < 40.0
    else:
        # the first push side and goal vary between episodes: it must at least go for the block
        # (the experts it imitates reach it within about 20 steps)
        assert _gap(sim) < min(start, 120.0), (start, _gap(sim))


@pytest.mark.parametrize("folder", SHIPPED_MANIP, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_shipped_manip_checkpoint_replays_its_committed_first_episode(folder: Path):
    """The first episode of the committed Table 2 evaluation, again: the same seed, outcome,
    failure and length (the evaluation is deterministic on one thread), from the inference
    weights alone."""
    import torch

    from camp.base import trained_obs_mode
    from camp.evaluation import evaluate_policy
    from camp.evaluation.rollouts import recorded_task

    task = f"MemoryManip/{folder.parent.name}"
    assert recorded_task(folder)["env_id"] == task
    assert json.loads((folder / "config.json").read_text())["method"] == folder.name
    assert not (folder / "model_raw.safetensors").exists()
    committed = json.loads((MANIP_EVALS / f"{task.replace('/', '_')}__{folder.name}__320__s0.json")
                           .read_text())["episodes"][0]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        res = evaluate_policy(str(folder), task, episodes=1, seed=0,
                              obs_mode=trained_obs_mode(folder) or "state", progress=False)
    finally:
        torch.set_num_threads(threads)
    (ep,) = res.to_dict()["episodes"]
    assert {k: ep[k] for k in ("seed", "success", "failure", "steps")} == \
        {k: committed[k] for k in ("seed", "success", "failure", "steps")}


def test_the_quickstart_video_shows_an_episode_that_differs_and_says_how_often():
    show = load_script("show_shipped")
    outcomes = {"camp": {10: False, 11: True, 12: True, 13: True},
                "dp": {10: True, 11: True, 12: False, 13: False}}
    seed, why = show._video_seed(outcomes, ["camp", "dp"], None)
    assert seed == 12  # the first where CAMP alone succeeds, not the first where both do
    assert "CAMP alone succeeded on 2" in why and "DP alone succeeded on 1" in why
    assert show._video_seed(outcomes, ["camp", "dp"], 11)[0] == 11  # asked wins
    # neither alone: the first evaluation seed, still with the counts
    same = {"camp": {10: True, 11: False}, "dp": {10: True, 11: False}}
    seed, why = show._video_seed(same, ["camp", "dp"], None)
    assert seed == 10 and "CAMP alone succeeded on 0" in why


def _gap(sim) -> float:
    """The pusher's distance to the nearest block."""
    return min(float(np.hypot(*(np.subtract(sim.agent.position, b.position)))) for b in sim.blocks)


def _expert_path(task: str, seed: int, steps: int) -> list:
    import pusht_tasks

    env = pusht_tasks.make_env(task)
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(expert.act(obs, info))
        out.append(tuple(env.unwrapped.sim.agent.position))
    return out

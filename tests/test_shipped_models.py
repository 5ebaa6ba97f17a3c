"""The checkpoints the repository ships (models/memory_t/<Task>/<method>/) load with today's code,
record the task their folder names, and act in it: a change of the checkpoint format or of a
policy's inference path that would strand them fails here, not in a newcomer's quickstart."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.parent for p in (ROOT / "models" / "memory_t").glob("*/*/model.safetensors"))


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
    # inference weights only: the training weights and the history stay out of the repository
    assert not (folder / "model_raw.safetensors").exists()
    env = envs.make_env(f"MemoryT/{folder.parent.name}",
                        obs_mode=trained_obs_mode(folder) or "state")
    actor = policy.as_policy()
    actor.reset()
    obs, _ = env.reset(seed=EVAL_SEED_OFFSET)
    sim = env.unwrapped.sim

    def gap() -> float:  # pusher to the nearest block
        return min(float(np.hypot(*(np.subtract(sim.agent.position, b.position))))
                   for b in sim.blocks)

    start = gap()
    for _ in range(24):
        action = actor.act(obs)
        assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))
        obs, *_ = env.step(action)
    # it goes for the block (the experts it imitates reach it within about 20 steps)
    assert gap() < min(start, 120.0), (start, gap())

"""ManiSkill's own replay_trajectory tool replays our demonstrations, hidden variable included."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

maniskill_tasks = pytest.importorskip("maniskill_tasks")
from maniskill_tasks.replay import main as replay_main  # noqa: E402
from maniskill_helpers import read_tree as _read, record_demo as record  # noqa: E402

TASK = "MemoryManip/OpenDoor-v1"


def _replayed(path: Path) -> dict:
    out = path.parent / (path.stem.split(".")[0] + ".state.pd_ee_pose.physx_cpu.h5")
    with h5py.File(out, "r") as f:
        assert list(f.keys()) == ["traj_0"], "the replay did not end in success (no trajectory saved)"
        return _read(f["traj_0"])


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    env = maniskill_tasks.make_env(TASK)
    path = tmp_path_factory.mktemp("replay") / "demo.h5"
    # a demo that opens the unlocked door at the first push (so it pushes no other door) ...
    expert = maniskill_tasks.make_expert(env)
    for seed in range(50):
        env.reset(seed=seed)
        expert.reset()
        if expert.order[0] == env.unwrapped.privileged_info()["unlocked"]:
            break
    meta = record(env, seed=seed, path=path)
    # ... and a second seed whose unlocked door is another one, for the state-restore test
    unlocked = env.unwrapped.privileged_info()["unlocked"]
    other = None
    for s in range(seed + 1, seed + 50):
        env.reset(seed=s)
        if env.unwrapped.privileged_info()["unlocked"] != unlocked:
            other = s
            break
    env.close()
    return path, meta, other


def test_replay_by_actions_reproduces_the_demo(demo):
    path, _, _ = demo
    replay_main(["--traj-path", str(path), "--save-traj"])
    new = _replayed(path)
    with h5py.File(path, "r") as f:
        old = _read(f["traj_0"])
    assert bool(new["success"][-1])
    np.testing.assert_array_equal(new["env_states"]["task"]["episode"], old["env_states"]["task"]["episode"])
    np.testing.assert_allclose(new["env_states"]["articulations"]["doors"], old["env_states"]["articulations"]["doors"],
                               atol=1e-5)


def test_replay_restores_the_hidden_variable_from_env_states(demo, tmp_path):
    """Reset to a seed whose unlocked door differs, then restore the recorded first state: the
    actions only open a door again if the hidden variable came back with the state."""
    path, meta, other = demo
    moved = tmp_path / "moved.h5"
    moved.write_bytes(path.read_bytes())
    meta = copy.deepcopy(meta)
    meta["episodes"][0].update(episode_seed=other, reset_kwargs={"seed": other})
    moved.with_suffix(".json").write_text(json.dumps(meta))
    # control: from the other seed's own start the recorded actions push the wrong doors
    replay_main(["--traj-path", str(moved), "--save-traj"])
    with pytest.raises(AssertionError, match="did not end in success"):
        _replayed(moved)
    replay_main(["--traj-path", str(moved), "--save-traj", "--use-first-env-state"])
    new = _replayed(moved)
    assert bool(new["success"][-1])
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(new["env_states"]["task"]["episode"][0], f["traj_0/env_states/task/episode"][0])

"""Evaluation on several envs in parallel processes gives the serial evaluation's results,
episode for episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import camp
from camp.evaluation import evaluate_policy
from camp.evaluation.demos import collect_demonstrations

TASK = "MemoryT/MultiGoals-v0"


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    d = tmp_path_factory.mktemp("vec")
    collect_demonstrations(TASK, 3, 0, d / "mg.h5", obs_mode="keypoints", progress=False)
    est = camp.CAMP(preset="smoke", seed=0, verbose=False).fit(d / "mg.h5")
    est.save(d / "camp")
    return d / "camp", est


@pytest.fixture
def one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)  # the serial run's threads, as each process gets
    yield
    torch.set_num_threads(old)


def _frames(path) -> np.ndarray:
    import imageio.v2 as imageio

    return np.stack(imageio.mimread(path, memtest=False))


def test_parallel_evaluation_equals_serial(policy, one_thread, tmp_path):
    """Same per-episode results, and the same trajectories: the videos of the first episodes
    (every step's frame, rendered in the worker processes) are identical."""
    path, est = policy
    kw = dict(episodes=5, seed=3, obs_mode="keypoints", progress=False, max_episode_steps=40,
              n_videos=2)
    serial = evaluate_policy(path, TASK, video_dir=tmp_path / "serial", **kw)
    parallel = evaluate_policy(path, TASK, num_envs=2, threads_per_env=1,
                               video_dir=tmp_path / "parallel", **kw)
    # the fitted estimator itself travels to the processes too
    pickled = evaluate_policy(est, TASK, num_envs=2, threads_per_env=1,
                              **{**kw, "n_videos": 0, "episodes": 2})
    assert [e.seed for e in serial.episodes] == [1_000_003 + i for i in range(5)]
    for res in (parallel, pickled):
        n = len(res.episodes)
        assert [(e.seed, e.success, e.steps, e.failure, e.success_once, e.success_at_end)
                for e in res.episodes] == [
            (e.seed, e.success, e.steps, e.failure, e.success_once, e.success_at_end)
            for e in serial.episodes[:n]]
        assert res.config["num_envs"] == 2
    ours = [_frames(e.video) for e in serial.episodes[:2]]
    theirs = [_frames(e.video) for e in parallel.episodes[:2]]
    for a, b in zip(ours, theirs):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(ours[0], ours[1])  # two episodes do differ


def test_parallel_evaluation_refuses_an_unpicklable_policy():
    class Local:
        def reset(self):
            pass

        def act(self, obs):
            return lambda: None

    with pytest.raises(ValueError, match="cannot be pickled"):
        evaluate_policy(Local(), TASK, episodes=2, num_envs=2, progress=False)


def test_a_policy_that_fails_to_load_in_the_processes_is_an_error_not_a_hang(tmp_path):
    """A worker process that cannot load the policy raises its error in the parent (a failing
    ``Pool`` initializer would otherwise start new processes forever)."""
    (tmp_path / "broken").mkdir()
    with pytest.raises(FileNotFoundError, match="is not a saved policy"):
        evaluate_policy(tmp_path / "broken", TASK, episodes=2, num_envs=2, threads_per_env=1,
                        progress=False, max_episode_steps=2)

"""Evaluation helpers that need no trained policy: the confidence interval and seed hygiene."""

from __future__ import annotations

import pytest

from camp.evaluation import EVAL_SEED_OFFSET, evaluate_policy, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.7864, abs=1e-3) and hi == pytest.approx(0.9565, abs=1e-3)
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and 0.05 < hi < 0.08  # never the degenerate [0, 0] of the normal interval
    lo, hi = wilson_interval(50, 50)
    assert hi == pytest.approx(1.0) and 0.92 < lo < 0.95


def test_evaluation_refuses_demonstration_seeds():
    with pytest.raises(ValueError, match="demonstration seeds"):
        evaluate_policy(object(), "MemoryT/PushT-v0", episodes=3, seed=0,
                        exclude_seeds=[EVAL_SEED_OFFSET + 1])


def test_evaluation_refuses_non_policies():
    with pytest.raises(TypeError, match="reset"):
        evaluate_policy(object(), "MemoryT/PushT-v0", episodes=1, seed=0)


class _HoldStill:
    """A real (if useless) rollout policy: the pusher keeps aiming at the workspace centre."""

    def reset(self):
        pass

    def act(self, obs):
        import numpy as np

        return np.array([256.0, 256.0], np.float32)


def test_another_episode_limit_is_applied_and_recorded():
    res = evaluate_policy(_HoldStill(), "MemoryT/MultiGoals-v0", episodes=2, seed=0,
                          progress=False, max_episode_steps=7)
    assert [ep.steps for ep in res.episodes] == [7, 7] and res.success_rate == 0.0
    assert res.config["env_kwargs"]["max_episode_steps"] == 7
    with pytest.raises(ValueError, match="max_episode_steps"):
        evaluate_policy(_HoldStill(), "MemoryT/MultiGoals-v0", episodes=1, max_episode_steps=0)


def test_side_by_side_video_runs_each_policy_on_the_same_episode(tmp_path):
    """Two policies, one mp4 twice as wide as a panel; finished Multi-Goals regions are marked."""
    import imageio.v2 as imageio
    import numpy as np

    import pusht_tasks
    from camp.evaluation.video import mark_progress, side_by_side

    out = side_by_side({"a": _HoldStill(), "b": _HoldStill()}, "MemoryT/MultiGoals-v0", 3,
                       tmp_path / "ab.mp4", size=128)
    assert set(out) == {"a", "b"} and out["a"].steps == out["b"].steps == 250
    frame = imageio.get_reader(tmp_path / "ab.mp4").get_data(0)
    assert frame.shape == (128, 2 * 128 + 6, 3)
    env = pusht_tasks.make_env("MemoryT/MultiGoals-v0", render_mode="rgb_array", render_size=128)
    env.reset(seed=0)
    plain = env.render()
    assert np.array_equal(mark_progress(plain, env), plain)  # nothing done yet: nothing drawn
    env.unwrapped._done[1] = True
    assert not np.array_equal(mark_progress(plain, env), plain)

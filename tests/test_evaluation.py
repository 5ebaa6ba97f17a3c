"""Evaluation: the confidence interval, seed hygiene, and what it counts for scripted policies
whose outcomes are known (a success is a success, a memory failure is counted with its kind)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pusht_tasks
from camp.evaluation import (EVAL_SEED_OFFSET, EpisodeResult, EvalResult, evaluate_policy,
                             wilson_interval)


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


# ------------------------------------------------------------------ outcomes a user relies on
TASK = "MemoryT/MultiGoals-v0"


class _ExpertTwin:
    """A scripted policy: the task's expert acting in a twin of the evaluated env.

    ``reset(seed)`` resets the twin with the episode's seed, so the twin follows the evaluated
    env step for step (the test checks every observation). With ``forget_seeds`` the twin's
    progress is wiped on those episodes once the first region is done and left, and a fresh
    expert starts over: a memoryless policy, which goes back to that region (Multi-Goals'
    ``repeated_goal``, the failure the tables count).
    """

    def __init__(self, forget_seeds=()):
        self.forget_seeds = set(forget_seeds)
        self.steps = {}

    def reset(self, seed=None):
        self.seed = seed
        self.env = pusht_tasks.make_env(TASK)
        self.obs, self.info = self.env.reset(seed=seed)
        self.expert = pusht_tasks.make_expert(self.env)
        self.expert.reset(seed=0)
        self.forgot = False
        self.steps[seed] = 0

    def act(self, obs):
        np.testing.assert_array_equal(obs, self.obs)  # the twin shows what the evaluated env does
        u = self.env.unwrapped
        if self.seed in self.forget_seeds and not self.forgot and u.privileged_info()["left"].any():
            u._reset_progress()  # forget what was done (the physics is untouched)
            self.expert = pusht_tasks.make_expert(self.env)
            self.expert.reset(seed=0)  # the same visit order: the first region again
            self.forgot = True
        action = self.expert.act(self.obs, self.info)
        self.obs, _, _, _, self.info = self.env.step(action)
        self.steps[self.seed] += 1
        return action


#: What `_ExpertTwin` did on the evaluation seeds the tests below use (actions and the
#: observations it saw), recorded by `python tests/test_evaluation.py`; replaying it costs
#: only the env steps, not the expert's planning (mutation testing runs these tests per mutant)
RECORDED = Path(__file__).parent / "data" / "multigoals_expert_episodes.npz"
RECORDED_SEEDS = {"expert": [EVAL_SEED_OFFSET + i for i in (0, 1, 2, 4)],
                  "forget": [EVAL_SEED_OFFSET + 5]}


class _Replay:
    """A scripted policy: plays back `_ExpertTwin`'s recorded actions for the episode's seed
    (the memoryless twin's on ``forget_seeds``), checking that the evaluated env shows the
    observations the twin saw -- a change of the task's dynamics fails here, not silently."""

    def __init__(self, forget_seeds=()):
        self.forget_seeds = set(forget_seeds)
        self.data = dict(np.load(RECORDED))
        self.steps = {}

    def reset(self, seed=None):
        kind = "forget" if seed in self.forget_seeds else "expert"
        self.actions = self.data[f"{kind}_{seed}_actions"]
        self.obs = self.data[f"{kind}_{seed}_obs"]
        self.seed, self.i = seed, 0
        self.steps[seed] = 0

    def act(self, obs):
        np.testing.assert_array_equal(
            obs, self.obs[self.i], err_msg="the task's dynamics changed: re-record the episodes "
            "with `python tests/test_evaluation.py`")
        action = self.actions[self.i]
        self.i += 1
        self.steps[self.seed] += 1
        return action


def record_episodes(path=RECORDED) -> None:
    """Run `_ExpertTwin` on the recorded seeds and save its actions and observations."""
    out = {}
    for kind, seeds in RECORDED_SEEDS.items():
        for seed in seeds:
            twin = _ExpertTwin(forget_seeds=seeds if kind == "forget" else ())
            env = pusht_tasks.make_env(TASK)
            obs, _ = env.reset(seed=seed)
            twin.reset(seed=seed)
            acts, seen = [], []
            while True:
                seen.append(obs)
                acts.append(twin.act(obs))
                obs, _, terminated, truncated, _ = env.step(acts[-1])
                if terminated or truncated:
                    break
            out[f"{kind}_{seed}_actions"] = np.asarray(acts, np.float32)
            out[f"{kind}_{seed}_obs"] = np.asarray(seen)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)


def test_scripted_successes_and_memory_failures_are_counted(tmp_path):
    """Two episodes: the expert's success is counted as one; the memoryless twin's return to a
    finished region is a failure with its kind, in the result and in the JSON written."""
    base = EVAL_SEED_OFFSET + 4
    policy = _Replay(forget_seeds=[base + 1])
    res = evaluate_policy(policy, TASK, episodes=2, seed=4, progress=False, out=tmp_path / "r.json")
    ok, bad = res.episodes
    assert (ok.seed, bad.seed) == (base, base + 1)
    assert ok.success and ok.success_once and ok.success_at_end and ok.failure is None
    assert not bad.success and not bad.success_once and bad.failure == "repeated_goal"
    assert [ok.steps, bad.steps] == [policy.steps[base], policy.steps[base + 1]]
    assert bad.steps < pusht_tasks.make_env(TASK).spec.max_episode_steps  # ended by the failure
    assert res.success_rate == 0.5 and res.ci95 == wilson_interval(1, 2)
    assert res.mean_steps == (ok.steps + bad.steps) / 2
    d = json.loads((tmp_path / "r.json").read_text())
    assert d == json.loads(json.dumps(res.to_dict()))
    assert d["n_success"] == 1 and d["n_episodes"] == 2 and d["failures"] == {"repeated_goal": 1}
    assert d["success_once"] == 0.5 and d["success_at_end"] == 0.5


def test_every_episode_of_a_perfect_policy_is_a_success():
    policy = _Replay()
    res = evaluate_policy(policy, TASK, episodes=3, seed=0, progress=False)
    assert [e.success for e in res.episodes] == [True, True, True]
    assert [e.seed for e in res.episodes] == [EVAL_SEED_OFFSET + i for i in range(3)]
    d = res.to_dict()
    assert res.success_rate == 1.0 and d["n_success"] == 3 and d["failures"] == {}
    assert res.ci95 == wilson_interval(3, 3)


def test_success_counts_once_reached_even_if_lost_later():
    """ManiSkill's two conventions: success at any step and success at the final step."""
    e = [EpisodeResult(seed=0, success=True, steps=5, success_once=True, success_at_end=False),
         EpisodeResult(seed=1, success=False, steps=9, failure="repeated_goal"),
         EpisodeResult(seed=2, success=True, steps=4, success_once=True, success_at_end=True)]
    d = EvalResult(env_id=TASK, success_rate=2 / 3, ci95=wilson_interval(2, 3), mean_steps=6.0,
                   episodes=e).to_dict()
    assert d["n_success"] == 2 and d["n_episodes"] == 3
    assert d["success_once"] == 2 / 3 and d["success_at_end"] == 1 / 3
    assert d["failures"] == {"repeated_goal": 1}


if __name__ == "__main__":
    record_episodes()
    print(f"wrote {RECORDED}")

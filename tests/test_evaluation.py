"""Evaluation: the confidence interval, seed hygiene, and what it counts for scripted policies
whose outcomes are known (a success is a success, a memory failure is counted with its kind)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import pusht_tasks
from needs import need
from camp.evaluation import (EVAL_SEED_OFFSET, EpisodeResult, EvalResult, difference_interval,
                             evaluate_policy, wilson_interval)
from camp.evaluation.rollouts import rollout, summarize_progress


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.7864, abs=1e-3) and hi == pytest.approx(0.9565, abs=1e-3)
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and 0.05 < hi < 0.08  # never the degenerate [0, 0] of the normal interval
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and 0.92 < lo < 0.95  # exactly: a 100% bar's error must not be negative



def test_difference_interval_matches_newcombes_published_values():
    # Newcombe (1998), Statistics in Medicine 17, Table II, method 10 (hybrid score)
    lo, hi = difference_interval(56, 70, 48, 80)
    assert lo == pytest.approx(0.0524, abs=1e-4) and hi == pytest.approx(0.3339, abs=1e-4)
    lo, hi = difference_interval(9, 10, 3, 10)
    assert lo == pytest.approx(0.1705, abs=1e-4) and hi == pytest.approx(0.8090, abs=1e-4)
    # swapping the two policies mirrors the interval; equal rates hold 0 symmetrically
    assert difference_interval(3, 10, 9, 10) == pytest.approx((-0.8090, -0.1705), abs=1e-4)
    lo, hi = difference_interval(0, 50, 0, 50)
    assert lo == pytest.approx(-hi) and 0.05 < hi < 0.1
    assert difference_interval(50, 50, 0, 50)[1] == 1.0  # never past 100 points
    assert difference_interval(1, 0, 0, 5) == (-1.0, 1.0)  # no episodes: nothing known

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



# ------------------------------------------------------------------ the contract of the API
class _Counting(gym.Env):
    """A task of no physics that never ends by itself and reports no ``is_success``: what
    `rollout` does with the step limit and a missing success flag, without a simulator."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(1, self.t, np.float32), 0.0, False, False, {}


class _Zero:
    def reset(self):
        pass

    def act(self, obs):
        return np.zeros(1, np.float32)


def test_rollout_stops_at_the_step_limit_and_needs_a_success_flag():
    env = _Counting()
    assert env.spec is None  # no registered limit: rollout's own cap of 10,000 steps
    ep = rollout(_Zero(), env, seed=3)
    assert ep.steps == 10_000 and env.t == 10_000
    assert not ep.success and not ep.success_once and not ep.success_at_end and ep.failure is None
    assert ep.seed == 3 and ep.video is None and ep.progress == {}
    assert rollout(_Zero(), env, seed=3, max_steps=5).steps == 5 == env.t
    env.spec = gym.envs.registration.EnvSpec("Test/Counting-v0", max_episode_steps=7)
    assert rollout(_Zero(), env, seed=3).steps == 7  # a registered limit, without a TimeLimit
    assert rollout(_HoldStill(), pusht_tasks.make_env(TASK), seed=0, max_steps=4).steps == 4


class _SolvedAtStepTwo(_Counting):
    """Solved from its second step on, and going on (as a ManiSkill task does after success);
    it renders a grey frame whose brightness tells the step."""

    render_mode = "rgb_array"

    def step(self, action):
        obs, r, term, trunc, _ = super().step(action)
        return obs, r, term, trunc, {"is_success": self.t >= 2}

    def render(self):
        return np.full((32, 32, 3), 40 + 30 * self.t, np.uint8)


def test_a_video_is_green_from_the_step_an_episode_is_solved(tmp_path):
    import imageio.v2 as imageio

    ep = rollout(_Zero(), _SolvedAtStepTwo(), seed=0, video=tmp_path / "v.mp4", max_steps=4)
    assert ep.success and ep.success_once and ep.success_at_end and ep.steps == 4
    frames = np.stack(imageio.mimread(ep.video, memtest=False)).astype(float)
    green = [bool(f[1, 16, 1] > 160 and f[1, 16, 0] < 100) for f in frames]
    assert green == [False, False, True, True, True]  # reset, step 1, then solved from step 2
    inside = frames[:, 8:-8, 8:-8].mean(axis=(1, 2, 3))
    np.testing.assert_allclose(inside, [40, 70, 100, 130, 160], atol=4)  # each step's own frame


def test_rollout_video_shows_every_step_and_marks_the_outcome(tmp_path):
    """The mp4 holds the reset frame and one frame per step; the frames of a solved episode
    get a green border from the step it is solved, a failed episode's last frame a red one."""
    import imageio.v2 as imageio

    def border(frame):  # the mean colour of the 4 px border, against the frame's inside
        edge = np.concatenate([frame[:3].reshape(-1, 3), frame[-3:].reshape(-1, 3)])
        return edge.mean(0)

    env = pusht_tasks.make_env(TASK, render_mode="rgb_array", render_size=48)
    ep = rollout(_HoldStill(), env, EVAL_SEED_OFFSET, video=tmp_path / "fail.mp4", max_steps=3)
    assert ep.video == str(tmp_path / "fail.mp4")
    frames = np.stack(imageio.mimread(ep.video, memtest=False)).astype(float)
    assert len(frames) == 1 + 3
    env.reset(seed=EVAL_SEED_OFFSET)
    assert np.abs(frames[0] - env.render()).mean() < 3  # the reset frame, unmarked (mp4 is lossy)
    for f in frames[:-1]:
        assert np.abs(border(f) - [220, 40, 40]).max() > 60  # not red before the end
    r, g, b = border(frames[-1])
    assert r > 180 and g < 90 and b < 90  # red: failed
    base = RECORDED_SEEDS["expert"][0]
    policy = _Replay()
    ep = rollout(policy, env, base, video=tmp_path / "ok.mp4")
    frames = np.stack(imageio.mimread(ep.video, memtest=False)).astype(float)
    assert ep.success and len(frames) == 1 + ep.steps == 1 + policy.steps[base]
    r, g, b = border(frames[-1])
    assert g > 160 and r < 90 and b < 110  # green: solved
    r, g, b = border(frames[len(frames) // 2])
    assert not (g > 160 and r < 90)  # mid-episode, not yet solved: no border


def _last_bar(err: str) -> str:
    """The progress bar's final state in the captured stderr (tqdm redraws it after ``\\r``)."""
    return [line for line in err.replace("\n", "\r").split("\r") if line.strip()][-1].strip()


def test_evaluation_records_what_it_ran(monkeypatch, capsys):
    """The config written with the results says what ran: task, seeds, observation mode, env
    arguments, the policy, the process count, wall time, package versions; the progress bar
    counts episodes and successes."""
    from camp.data import versions
    from camp.evaluation import rollouts

    clock = iter([1000.0, 1003.1416])
    monkeypatch.setattr(rollouts, "time", type("Clock", (), {"time": staticmethod(lambda: next(clock))}))
    res = evaluate_policy(_HoldStill(), TASK, episodes=2, seed=7, max_episode_steps=3)
    assert res.env_id == TASK and res.config == {
        "env_id": TASK, "episodes": 2, "seed": 7, "obs_mode": "state",
        "env_kwargs": {"max_episode_steps": 3}, "eval_seeds": [EVAL_SEED_OFFSET + 7, EVAL_SEED_OFFSET + 8],
        "policy": "_HoldStill", "num_envs": 1, "threads_per_env": torch.get_num_threads(),
        "wall_s": 3.1, "versions": versions()}
    bar = _last_bar(capsys.readouterr().err)
    assert bar.startswith(f"eval {TASK}: 100%") and " 2/2 [" in bar and bar.endswith("success=0/2]")
    assert "ep/s" in bar or "s/ep" in bar
    monkeypatch.undo()  # the real clock again
    evaluate_policy(_HoldStill(), TASK, episodes=1, max_episode_steps=1, progress=False)
    assert "eval" not in capsys.readouterr().err  # progress=False: no bar
    d = res.to_dict()
    assert d["ci95"] == [0.0, wilson_interval(0, 2)[1]] and d["mean_steps"] == 3.0
    assert d["progress"] == summarize_progress(res.episodes) and "goals_done_final" in d["progress"]
    assert res.episodes[0].progress["goals_done_final"] == 0


def test_evaluation_defaults_fifty_episodes_from_seed_zero_with_a_bar(capsys):
    res = evaluate_policy(_HoldStill(), TASK, max_episode_steps=1)
    assert [e.seed for e in res.episodes] == [EVAL_SEED_OFFSET + i for i in range(50)]
    assert " 50/50 [" in _last_bar(capsys.readouterr().err)


def test_videos_of_the_first_three_episodes_by_default(tmp_path):
    res = evaluate_policy(_HoldStill(), TASK, episodes=4, seed=2, max_episode_steps=1,
                          video_dir=tmp_path, progress=False)
    names = [f"MemoryT_MultiGoals-v0_seed{EVAL_SEED_OFFSET + 2 + i}.mp4" for i in range(3)]
    assert [e.video for e in res.episodes] == [str(tmp_path / n) for n in names] + [None]
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_one_episode_results():
    """With one episode the rates are that episode's (nothing divides by more than one)."""
    res = evaluate_policy(_Replay(), TASK, episodes=1, seed=0, progress=False)
    d = res.to_dict()
    assert res.success_rate == 1.0 and d["success_once"] == 1.0 and d["success_at_end"] == 1.0
    assert d["n_success"] == 1 and res.mean_steps == res.episodes[0].steps
    e = EpisodeResult(seed=0, success=False, steps=3, failure="repeated_goal")
    d = EvalResult(TASK, 0.0, (0.0, 1.0), 3.0, [e, e]).to_dict()
    assert d["failures"] == {"repeated_goal": 2} and d["n_episodes"] == 2
    assert EvalResult(TASK, 0.0, (0.0, 1.0), 0.0, []).to_dict()["n_success"] == 0


def test_an_evaluation_of_no_episodes_is_empty_not_an_error():
    res = evaluate_policy(_HoldStill(), TASK, episodes=0, progress=False)
    assert res.episodes == [] and res.success_rate == 0.0 and res.mean_steps == 0.0
    assert res.config["eval_seeds"] == [] and res.ci95 == (0.0, 1.0)


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)  # no episodes: nothing known
    lo, hi = wilson_interval(1, 1)
    assert hi == 1.0 and lo == pytest.approx(0.2065, abs=1e-3)
    lo, hi = wilson_interval(0, 1)
    assert lo == 0.0 and hi == pytest.approx(0.7935, abs=1e-3)
    for n in range(1, 60):  # the bounds are clipped to [0, 1] (rounding exceeds 1 at n = 20)
        assert wilson_interval(n, n)[1] <= 1.0 and wilson_interval(0, n)[0] >= 0.0


def test_argument_checks_name_the_fix():
    with pytest.raises(ValueError, match="num_envs must be >= 1, got 0"):
        evaluate_policy(_HoldStill(), TASK, episodes=1, num_envs=0, workers=0)
    assert evaluate_policy(_HoldStill(), TASK, episodes=1, max_episode_steps=1,
                           progress=False).episodes[0].steps == 1
    demo = [EVAL_SEED_OFFSET + i for i in range(7)]
    with pytest.raises(ValueError, match=r"seeds \[1000000, 1000001, 1000002, 1000003, 1000004\] "):
        evaluate_policy(_HoldStill(), TASK, episodes=8, exclude_seeds=demo)
    res = evaluate_policy(_HoldStill(), TASK, episodes=2, seed=7, exclude_seeds=demo,
                          max_episode_steps=1, progress=False)  # disjoint: accepted
    assert len(res.episodes) == 2


class _OnlyReset:
    def reset(self):
        pass


class _OnlyAct:
    def act(self, obs):
        return obs


class _Unpicklable(_HoldStill):
    def __init__(self):
        self.act_fn = lambda obs: obs


def test_workers_is_the_former_name_of_num_envs():
    """``workers=2`` asks for two processes as ``num_envs=2`` does (here refused before any
    starts: a policy that cannot be pickled cannot travel to them)."""
    for kw in ({"workers": 2}, {"num_envs": 2}, {"num_envs": 2, "workers": 3}):
        with pytest.raises(ValueError, match="num_envs > 1 sends the policy to 2 processes"):
            evaluate_policy(_Unpicklable(), TASK, episodes=1, progress=False, **kw)


def test_a_policy_needs_reset_and_act():
    for p in (_OnlyReset(), _OnlyAct()):
        with pytest.raises(TypeError, match=f"^{type(p).__name__} is not a policy"):
            evaluate_policy(p, TASK, episodes=1, progress=False)


SHIPPED = Path(__file__).parents[1] / "models" / "memory_t"


def test_a_saved_policy_is_evaluated_by_its_folder_and_refused_on_another_task():
    import camp

    folder = SHIPPED / "MultiGoals-v0" / "dp"
    kw = dict(episodes=1, obs_mode="keypoints", max_episode_steps=2, progress=False)
    by_path = evaluate_policy(folder, TASK, **kw)
    loaded = evaluate_policy(camp.load(folder), TASK, **kw)
    assert by_path.config["policy"] == str(folder) and loaded.config["policy"] == "DiffusionPolicy"
    assert by_path.episodes[0].progress == loaded.episodes[0].progress  # the same actions
    other = SHIPPED / "FindTrack-v0" / "dp"
    with pytest.raises(ValueError, match="trained on MemoryT/FindTrack-v0"):
        evaluate_policy(other, TASK, **kw)
    with pytest.raises(ValueError, match="observation 'state' has shape"):  # let through to it
        evaluate_policy(other, TASK, allow_other_task=True, **{**kw, "obs_mode": "state"})


class _Recorded:
    """A scripted policy that records its task, as a fitted estimator's ``spec_`` does; it
    holds still (a zero action of ``action_dim``, or the centre of the Push-T workspace)."""

    def __init__(self, env_id, env_kwargs, action_dim=None):
        self.spec_ = {"env_id": env_id, "env_kwargs": env_kwargs}
        self.action_dim = action_dim

    def reset(self):
        pass

    def act(self, obs):
        if self.action_dim is None:
            return np.array([256.0, 256.0], np.float32)
        return np.zeros(self.action_dim, np.float32)


def test_only_a_stock_maniskill_task_takes_the_recorded_env_arguments():
    """A stock ManiSkill policy brings its demos' control mode (an explicit argument wins);
    a Memory-T policy's recorded arguments are not applied."""
    res = evaluate_policy(_Recorded(TASK, {"render_size": 64}), TASK, episodes=1,
                          max_episode_steps=1, progress=False)
    assert res.config["env_kwargs"] == {"max_episode_steps": 1}
    need("mani_skill", "the stock ManiSkill task PickCube-v1 is evaluated")
    recorded = {"control_mode": "pd_ee_delta_pos", "obs_mode": "rgb", "max_episode_steps": 9}
    res = evaluate_policy(_Recorded("PickCube-v1", recorded, action_dim=4), "PickCube-v1",
                          episodes=1, max_episode_steps=2, progress=False)
    assert res.config["env_kwargs"] == {"control_mode": "pd_ee_delta_pos", "max_episode_steps": 2}
    res = evaluate_policy(_Recorded("PickCube-v1", recorded, action_dim=7), "PickCube-v1",
                          episodes=1, max_episode_steps=2, progress=False,
                          env_kwargs={"control_mode": "pd_ee_delta_pose"})
    assert res.config["env_kwargs"]["control_mode"] == "pd_ee_delta_pose"
    assert res.episodes[0].steps == 2
    # another stock task, allowed: its recorded arguments are another task's, not applied
    res = evaluate_policy(_Recorded("PushCube-v1", recorded, action_dim=8), "PickCube-v1",
                          episodes=1, max_episode_steps=1, progress=False, allow_other_task=True)
    assert res.config["env_kwargs"] == {"max_episode_steps": 1}


def test_parallel_evaluation_gives_the_serial_results(monkeypatch, capsys, tmp_path):
    """Two processes, each with its own copy of a scripted policy: the same episodes, in seed
    order, the same videos, the bar counting both processes' episodes; the threads per process
    default to the cores shared out."""
    import torch

    from camp.evaluation import rollouts

    kw = dict(episodes=3, seed=0, max_episode_steps=200, n_videos=1)
    serial = evaluate_policy(_Replay(), TASK, video_dir=tmp_path / "s", progress=False, **kw)
    monkeypatch.setattr(rollouts.os, "cpu_count", lambda: 8)
    parallel = evaluate_policy(_Replay(), TASK, num_envs=2, video_dir=tmp_path / "p", **kw)
    assert parallel.config["num_envs"] == 2 and parallel.config["threads_per_env"] == 4
    assert type(parallel.config["threads_per_env"]) is int
    assert [e.__dict__ | {"video": None} for e in parallel.episodes] == [
        e.__dict__ | {"video": None} for e in serial.episodes]
    assert parallel.episodes[0].video == str(tmp_path / "p" / f"MemoryT_MultiGoals-v0_seed{EVAL_SEED_OFFSET}.mp4")
    assert [e.video for e in parallel.episodes[1:]] == [None, None]
    bar = _last_bar(capsys.readouterr().err)
    assert " 3/3 [" in bar and bar.endswith("success=3/3]")
    monkeypatch.setattr(rollouts.os, "cpu_count", lambda: 3)  # 3 cores for 2 processes: 1 each
    res = evaluate_policy(_HoldStill(), TASK, num_envs=2, episodes=2, max_episode_steps=1,
                          progress=False)
    assert res.config["threads_per_env"] == 1 and [e.steps for e in res.episodes] == [1, 1]

if __name__ == "__main__":
    record_episodes()
    print(f"wrote {RECORDED}")

"""Memory-T-Bench envs: Gymnasium compliance, determinism, state access, reset semantics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pusht_tasks
from pusht_tasks.core import PUSHT_GOAL_POSE, tee_coverage, tee_polygons

MODES = ("state", "keypoints", "pixels", "pixels_agent_pos")


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("task_id", pusht_tasks.TASK_IDS)
@pytest.mark.parametrize("mode", MODES)
def test_check_env(task_id, mode):
    env = pusht_tasks.make_env(task_id, obs_mode=mode, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["is_success"] is False and info["failure"] is None
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8


def test_registered_ids_and_gym_make():
    assert set(pusht_tasks.TASK_IDS) == {"MemoryT/PushT-v0", "MemoryT/MultiGoals-v0",
                                         "MemoryT/SwapDirect-v0", "MemoryT/SwapShuffle-v0",
                                         "MemoryT/FindTrack-v1"}
    env = gym.make("MemoryT/MultiGoals-v0", obs_type="pixels")
    obs, _ = env.reset(seed=1)
    assert obs.shape == (96, 96, 3) and obs.dtype == np.uint8
    with pytest.raises(ValueError, match="unknown task id"):
        pusht_tasks.make_env("MemoryT/Nope-v0")
    with pytest.raises(ValueError, match="obs_type"):
        pusht_tasks.make_env("MemoryT/PushT-v0", obs_mode="rgbd")



@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # gymnasium: "v0 is out of date"
def test_find_track_v0_is_v1_with_a_shorter_limit():
    """Find-Track-v1 only lengthens the episode (450 -> 600 steps); v0 stays registered, and
    reachable through camp.envs, so that its results and checkpoints can be evaluated again."""
    from camp import envs

    assert "MemoryT/FindTrack-v0" in pusht_tasks.SUPERSEDED_IDS
    assert "MemoryT/FindTrack-v0" not in pusht_tasks.TASK_IDS
    assert "MemoryT/FindTrack-v0" not in envs.all_task_ids()
    assert gym.spec("MemoryT/FindTrack-v0").max_episode_steps == 450
    assert gym.spec("MemoryT/FindTrack-v1").max_episode_steps == 600
    old, new = envs.make_env("MemoryT/FindTrack-v0"), envs.make_env("MemoryT/FindTrack-v1")
    rng = np.random.default_rng(0)
    a, _ = old.reset(seed=3)
    b, _ = new.reset(seed=3)
    for _ in range(30):
        assert np.array_equal(a, b)
        action = rng.uniform(0, 512, size=2)
        a, *_ = old.step(action)
        b, *_ = new.step(action)

def _rollout(task_id, mode, seed, n=40):
    env = pusht_tasks.make_env(task_id, obs_mode=mode)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    states, obss = [env.unwrapped.get_state()], [obs]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(0, 512, size=2))
        states.append(env.unwrapped.get_state())
        obss.append(obs)
        if term or trunc:
            break
    return np.array(states), obss


@pytest.mark.parametrize("task_id", pusht_tasks.TASK_IDS)
def test_same_seed_same_numbers(task_id):
    s1, o1 = _rollout(task_id, "pixels_agent_pos", 7)
    s2, o2 = _rollout(task_id, "pixels_agent_pos", 7)
    assert s1.dtype == np.float64 and np.array_equal(s1, s2)
    assert all(np.array_equal(a["pixels"], b["pixels"]) for a, b in zip(o1, o2))
    s3, _ = _rollout(task_id, "state", 8)
    assert not np.array_equal(s1[0], s3[0]), "different seeds should give different episodes"


@pytest.mark.parametrize("task_id", pusht_tasks.TASK_IDS)
def test_replay_of_recorded_actions_is_bit_identical(task_id):
    """What the CLI's replay does: reset(seed) then the recorded actions (from the expert)."""
    env = pusht_tasks.make_env(task_id)
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=3)
    expert.reset()
    actions, states = [], [env.unwrapped.get_state()]
    for _ in range(60):
        a = expert.act(obs, info)
        obs, _, term, trunc, info = env.step(a)
        actions.append(a)
        states.append(env.unwrapped.get_state())
        if term or trunc:
            break
    env2 = pusht_tasks.make_env(task_id)
    env2.reset(seed=3)
    replay = [env2.unwrapped.get_state()]
    for a in actions:
        env2.step(a)
        replay.append(env2.unwrapped.get_state())
    assert np.array_equal(np.array(states), np.array(replay))


@pytest.mark.parametrize("task_id", pusht_tasks.TASK_IDS)
def test_set_state_restores_observation_and_hidden_state(task_id):
    env = pusht_tasks.make_env(task_id).unwrapped
    env.reset(seed=11)
    for a in np.random.default_rng(0).uniform(100, 400, size=(15, 2)):
        env.step(a)
    s = env.get_state()
    obs = env.visible_state()
    priv = env.privileged_info()
    other = pusht_tasks.make_env(task_id).unwrapped
    other.reset(seed=12)
    other.set_state(s)
    np.testing.assert_allclose(other.visible_state(), obs, atol=1e-9)
    np.testing.assert_allclose(other.get_state(), s, atol=1e-9)
    for k, v in priv.items():
        np.testing.assert_allclose(np.asarray(other.privileged_info()[k], float),
                                   np.asarray(v, float), atol=1e-9)
    with pytest.raises(ValueError, match="get_state"):
        other.set_state(s[:-1])


def test_pusht_reset_to_state_matches_reference_semantics():
    # the example of the reference's docstring: the block overlaps the wall and is pushed out
    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    obs, _ = env.reset(options={"reset_to_state": [0.0, 10.0, 20.0, 30.0, 1.0]})
    np.testing.assert_allclose(obs, [0.0, 10.0, 57.866196, 50.686398, 1.0], atol=1e-5)
    # a free placement is exact up to the legacy position-then-angle rotation about the CoG
    obs, _ = env.reset(options={"reset_to_state": [100.0, 100.0, 300.0, 300.0, 0.0]})
    np.testing.assert_allclose(obs, [100.0, 100.0, 300.0, 300.0, 0.0], atol=1e-9)


def test_pusht_success_terminates_and_reward_is_coverage():
    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    gx, gy, ga = PUSHT_GOAL_POSE
    # put the block exactly on the goal pose through the full-state accessor
    env.reset(seed=0)
    env.unwrapped.set_state(np.concatenate([[50, 50, 0, 0], [gx, gy, ga, 0, 0, 0], [0]]))
    obs, reward, term, trunc, info = env.step([50.0, 50.0])
    assert info["coverage"] > 0.999 and info["is_success"] and term and reward == 1.0
    env.reset(seed=0)
    obs, reward, term, trunc, info = env.step([50.0, 50.0])
    assert np.isclose(reward, min(info["coverage"] / 0.95, 1.0)) and not info["is_success"]


def test_coverage_matches_shapely():
    shapely = pytest.importorskip("shapely")
    from shapely.geometry import MultiPolygon, Polygon

    rng = np.random.default_rng(0)
    goal = MultiPolygon([Polygon(p) for p in tee_polygons(*PUSHT_GOAL_POSE)])
    for _ in range(200):
        pose = (256 + rng.normal(0, 40), 256 + rng.normal(0, 40), rng.uniform(-np.pi, np.pi))
        block = MultiPolygon([Polygon(p) for p in tee_polygons(*pose)])
        ref = goal.intersection(block).area / goal.area
        assert math.isclose(tee_coverage(pose, PUSHT_GOAL_POSE), ref, abs_tol=1e-9)


@pytest.mark.parametrize("task_id", pusht_tasks.TASK_IDS)
def test_pixels_show_the_scene(task_id):
    env = pusht_tasks.make_env(task_id, obs_mode="pixels_agent_pos")
    obs, _ = env.reset(seed=5)
    img, pos = obs["pixels"], obs["agent_pos"]
    # the pusher is drawn where agent_pos says (royal blue core)
    r, c = int(pos[1] / 512 * 96), int(pos[0] / 512 * 96)
    patch = img[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].reshape(-1, 3).astype(int)
    assert np.any((patch[:, 2] > 200) & (patch[:, 0] < 120))
    obs2, *_ = env.step(pos + np.array([80.0, 0.0]))
    assert not np.array_equal(obs2["pixels"], img)


def test_state_obs_layouts():
    sizes = {"MemoryT/PushT-v0": 5, "MemoryT/MultiGoals-v0": 5, "MemoryT/SwapDirect-v0": 8,
             "MemoryT/SwapShuffle-v0": 8, "MemoryT/FindTrack-v1": 5}
    for tid, n in sizes.items():
        obs, _ = pusht_tasks.make_env(tid).reset(seed=0)
        assert obs.shape == (n,) and obs.dtype == np.float64


@pytest.mark.parametrize("task_id", ["MemoryT/PushT-v0", "MemoryT/SwapDirect-v0"])
def test_keypoints_are_the_corners_of_the_visible_poses(task_id):
    """The keypoints observation is the T corners of the state observation, with no angle wrap:
    a block turning through angle 0 moves its keypoints a little, not by 2 pi."""
    ks = pusht_tasks.make_env(task_id, obs_mode="keypoints")
    st = pusht_tasks.make_env(task_id, obs_mode="state")
    kp, _ = ks.reset(seed=3)
    state, _ = st.reset(seed=3)
    n_blocks = (len(state) - 2) // 3
    assert kp.shape == (2 + 16 * n_blocks,)
    np.testing.assert_array_equal(kp[:2], state[:2])
    for i in range(n_blocks):
        corners = [c for part in tee_polygons(*state[2 + 3 * i: 5 + 3 * i]) for c in part]
        np.testing.assert_allclose(kp[2 + 16 * i: 18 + 16 * i], np.ravel(corners), atol=1e-9)
    x, y, _ = state[2:5]
    a = np.ravel([c for p in tee_polygons(x, y, 1e-4) for c in p])
    b = np.ravel([c for p in tee_polygons(x, y, 2 * np.pi - 1e-4) for c in p])
    assert np.abs(a - b).max() < 0.1

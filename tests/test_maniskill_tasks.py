"""Memory-Manip-Bench on ManiSkill: env contract, determinism, hidden state, aliasing, experts, rendering."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

maniskill_tasks = pytest.importorskip("maniskill_tasks")
from maniskill_helpers import flat_state, rollout  # noqa: E402
from manip_progress import assert_finished  # noqa: E402

# part 1's tasks; part 2's are tested in test_maniskill_tasks_part2.py
TASKS = ["MemoryManip/FindSoda-v1", "MemoryManip/OpenDoor-v1", "MemoryManip/BlockSwap-v1"]
HIDDEN_OPTION = {
    "MemoryManip/FindSoda-v1": ("soda", [0, 1, 2]),
    "MemoryManip/OpenDoor-v1": ("unlocked", [0, 1, 2]),
    "MemoryManip/BlockSwap-v1": ("red_on_a", [0, 1]),
}


@pytest.fixture(scope="module")
def envs():
    made = {t: maniskill_tasks.make_env(t, obs_mode="state") for t in TASKS}
    yield made
    for e in made.values():
        e.close()


def test_ids_registered_and_namespaced():
    import gymnasium as gym

    assert list(maniskill_tasks.TASK_IDS[:3]) == TASKS
    for t in maniskill_tasks.TASK_IDS:
        assert gym.spec(t).namespace == "MemoryManip"
    with pytest.raises(KeyError, match="known"):
        maniskill_tasks.make_env("MemoryManip/Nope-v1")


@pytest.mark.parametrize("task", TASKS)
def test_check_env(envs, task):
    env = envs[task]
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"state", "proprio"} and obs["proprio"].shape == (7,)
    assert info["is_success"] is False and info["failure"] is None
    assert env.action_space.shape == (7,)


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_episode(envs, task):
    env = envs[task]
    a = rollout(env, seed=11, steps=40)
    b = rollout(env, seed=11, steps=40)
    c = rollout(env, seed=12, steps=40)
    assert len(a["act"]) == len(b["act"])
    for sa, sb in zip(a["state"], b["state"]):
        np.testing.assert_array_equal(flat_state(sa), flat_state(sb))
    np.testing.assert_array_equal(np.stack(a["act"]), np.stack(b["act"]))
    assert not np.array_equal(flat_state(a["state"][0]), flat_state(c["state"][0]))


@pytest.mark.parametrize("task", TASKS)
def test_state_obs_never_shows_hidden(envs, task):
    """Same seed, different hidden value: the state observation at reset is identical."""
    env = envs[task]
    key, values = HIDDEN_OPTION[task]
    firsts = []
    for v in values:
        obs, _ = env.reset(seed=3, options={key: v})
        assert env.unwrapped.privileged_info()[key] == v
        firsts.append(obs)
    for o in firsts[1:]:
        if task == "MemoryManip/BlockSwap-v1":
            # the cubes trade places, which is visible; the picture is the same up to the colours
            np.testing.assert_allclose(o["state"][:7], firsts[0]["state"][7:14])
            np.testing.assert_allclose(o["state"][14:], firsts[0]["state"][14:])
        else:
            np.testing.assert_array_equal(o["state"], firsts[0]["state"])
        np.testing.assert_array_equal(o["proprio"], firsts[0]["proprio"])


@pytest.mark.parametrize("task", TASKS)
def test_state_restore_keeps_hidden_variable(envs, task):
    env = envs[task]
    key, values = HIDDEN_OPTION[task]
    obs, _ = env.reset(seed=5, options={key: values[-1]})
    for _ in range(3):
        obs, *_ = env.step(obs["proprio"])
    saved = env.unwrapped.get_state()
    assert "task" in saved and all(np.asarray(v).ndim == 1 for v in saved["task"].values())
    after_a, *_ = env.step(obs["proprio"])
    env.reset(seed=6, options={key: values[0]})
    env.unwrapped.set_state(saved)
    assert env.unwrapped.privileged_info()[key] == values[-1]
    after_b, *_ = env.step(obs["proprio"])
    np.testing.assert_allclose(after_a["state"], after_b["state"], atol=1e-6)
    np.testing.assert_allclose(after_a["proprio"], after_b["proprio"], atol=1e-6)


def _run_until_label(env, expert, obs, info, stop, max_steps):
    """Step the expert until its current waypoint label satisfies ``stop``."""
    for _ in range(max_steps):
        if stop(expert.current_label):
            return obs, info
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        assert not (term or trunc), "episode ended before the aliasing point"
    raise AssertionError("aliasing point not reached")


@pytest.mark.parametrize("task,word", [("MemoryManip/FindSoda-v1", "drawer"), ("MemoryManip/OpenDoor-v1", "handle")])
def test_aliasing_search_tasks(envs, task, word):
    """After one failed attempt and the return home, the observation equals the first one,
    but the expert's next target is a different alternative."""
    env = envs[task]
    key, _ = HIDDEN_OPTION[task]
    env.reset(seed=21)
    expert = maniskill_tasks.make_expert(env)
    expert.reset()
    order = list(expert.order)
    obs0, info = env.reset(seed=21, options={key: int(order[-1])})  # the first try must fail
    expert.reset()
    assert list(expert.order) == order
    first_target = expert.plan[0].pos
    obs, info = obs0, info
    expert.act(obs, info)
    # walk to the "home" waypoint after the first attempt, then until it is reached
    obs, info = _run_until_label(env, expert, obs, info, lambda lab: lab == "home", 200)
    obs, info = _run_until_label(env, expert, obs, info, lambda lab: lab != "home", 200)
    np.testing.assert_allclose(obs["state"], obs0["state"], atol=5e-3)
    np.testing.assert_allclose(obs["proprio"][:3], obs0["proprio"][:3], atol=0.03)
    np.testing.assert_allclose(obs["proprio"][6], obs0["proprio"][6], atol=0.05)
    assert expert.current_label.endswith(f"{word} {order[1]}")
    next_target = expert._follower.current.pos
    assert np.linalg.norm(next_target - first_target) > 0.1


def test_aliasing_block_swap(envs):
    """The finished swap of one assignment looks like the start of the other; the expert then
    stays put in one case and starts carrying in the other."""
    env = maniskill_tasks.make_env("MemoryManip/BlockSwap-v1", ignore_terminations=True)
    try:
        obs, info = env.reset(seed=4, options={"red_on_a": 1})
        slots = np.asarray(env.unwrapped.base_env.episode.slots)
        expert = maniskill_tasks.make_expert(env)
        expert.reset()
        for _ in range(400):
            if expert.done:
                break
            obs, _, _, _, info = env.step(expert.act(obs, info))
        assert expert.done and info["is_success"]
        hold_action = expert.act(obs, info)
        start, _ = env.reset(seed=4, options={"red_on_a": 0, "slots": slots})
        fresh = maniskill_tasks.make_expert(env)
        fresh.reset()
        np.testing.assert_allclose(obs["state"][:3], start["state"][:3], atol=0.02)  # red position
        np.testing.assert_allclose(obs["state"][7:10], start["state"][7:10], atol=0.02)  # blue position
        np.testing.assert_allclose(obs["state"][14:], start["state"][14:])
        # the hand: the expert's home is nominal, an episode's start pose carries the reset's joint
        # noise (0.02 rad per joint: up to a few cm at the TCP), so they agree to within that noise
        np.testing.assert_allclose(obs["proprio"][:3], start["proprio"][:3], atol=0.04)
        assert np.linalg.norm(hold_action[:3] - obs["proprio"][:3]) < 0.02  # done: stays home
        assert np.linalg.norm(fresh.plan[0].pos - start["proprio"][:3]) > 0.1  # starts: heads for slot A
    finally:
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_expert_succeeds_on_a_few_seeds(envs, task):
    env = envs[task]
    for seed in range(3):
        out = rollout(env, seed=100 + seed, steps=env.max_episode_steps)
        assert out["info"][-1]["is_success"], f"{task} seed {100 + seed} failed"
        assert all(i["failure"] is None for i in out["info"])
        assert_finished(task, env.unwrapped.progress())


def test_find_soda_reopening_an_empty_drawer_fails(envs):
    env = envs["MemoryManip/FindSoda-v1"]
    obs, _ = env.reset(seed=0, options={"soda": 2})
    task = env.unwrapped.base_env
    import torch

    hold = obs["proprio"]
    infos = []
    for q in (0.09, 0.0, 0.09):
        task.cabinet.set_qpos(torch.tensor([[q, 0.0, 0.0]]))
        _, _, term, _, info = env.step(hold)
        infos.append((term, info))
    assert infos[0][1]["failure"] is None and infos[1][1]["failure"] is None
    assert infos[2][0] and infos[2][1]["failure"] == "reopened_empty_drawer"
    assert not infos[2][1]["is_success"]


def test_open_door_opens_by_its_handle(envs):
    """A locked door resists the pull on its handle (the guarded pull times out, the door does not
    move); the unlocked one follows the hooked fingers: the hand stays in its handle's hook gap
    while the door swings open. A door cannot be pushed open (it opens towards the robot)."""
    from memory_manip import open_door as OD
    from memory_manip.common import base_to_world

    env = envs["MemoryManip/OpenDoor-v1"]
    env.reset(seed=7)
    expert = maniskill_tasks.make_expert(env)
    expert.reset()
    order = [int(k) for k in expert.order]
    out = rollout(env, seed=7, steps=env.max_episode_steps, options={"unlocked": order[-1]})
    angles = np.stack([o["state"][:3] for o in out["obs"]])
    assert out["info"][-1]["is_success"] and angles[-1, order[-1]] >= OD.OPEN_ANGLE
    assert np.abs(angles[:, order[:-1]]).max() < 1e-3
    labels = out["label"]
    pulls = {k: sum(lab == f"pull handle {k}" for lab in labels) for k in order}
    assert all(pulls[k] >= OD.PULL_STEPS for k in order[:-1])  # a locked handle: the pull timed out
    ep = env.unwrapped.episode
    for obs, lab in zip(out["obs"][:-1], labels):
        if lab.startswith("swing door"):
            # the TCP stays in the hook gap of the turning door: at the door's own angle, the hook
            # point is within the gap's half-width (and the bar's half-length) of the TCP
            tcp = base_to_world(obs["proprio"][:3])
            hook = OD.hook_position(ep, order[-1], float(obs["state"][order[-1]]))
            assert np.linalg.norm(tcp[:2] - hook[:2]) < OD.HOOK_GAP / 2 + 0.005
    # pushing the unlocked door's front (v0's way of opening it) does not open it: it opens towards the robot
    from memory_manip.common import GRIPPER_CLOSED, Waypoint, WaypointFollower, world_to_base

    obs, info = env.reset(seed=7, options={"unlocked": 0})
    y = OD.hinge_position(ep, 0)[1] - 0.7 * OD.DOOR_WIDTH
    z = OD.DOOR_GAP + OD.DOOR_HEIGHT - 0.03
    pre, push = (world_to_base([ep.front_x + dx, y, z]) for dx in (-0.05, 0.06))
    follower = WaypointFollower([Waypoint(pre + [0, 0, 0.06], OD.HOME_EULER, GRIPPER_CLOSED),
                                 Waypoint(pre, OD.HOME_EULER, GRIPPER_CLOSED, speed=0.015),
                                 Waypoint(push, OD.HOME_EULER, GRIPPER_CLOSED, speed=0.008, max_steps=22)])
    touched = False
    for _ in range(80):
        obs, *_ = env.step(follower.act(obs["proprio"][:3], obs["proprio"][3:6]))
        touched |= base_to_world(obs["proprio"][:3])[0] > ep.front_x - 0.02
        assert abs(obs["state"][0]) < 1e-3
    assert touched  # the fingers did reach the door


@pytest.mark.parametrize("task", TASKS)
def test_rendering_smoke(task):
    env = maniskill_tasks.make_env(task, obs_mode="rgb", render_mode="rgb_array")
    try:
        obs, info = env.reset(seed=0)
        obs, *_ = env.step(obs["proprio"])
        assert set(obs) == {"third_rgb", "wrist_rgb", "proprio"}
        for k in ("third_rgb", "wrist_rgb"):
            img = obs[k]
            assert img.shape == (128, 128, 3) and img.dtype == np.uint8
            assert img.std() > 10, f"{k} looks blank"
        assert env.observation_space.contains(obs)
        frame = env.render()
        assert frame.shape == (384, 384, 3) and frame.std() > 10
    finally:
        env.close()


def test_recording_env_info_makes_the_same_env():
    import gymnasium as gym

    env = maniskill_tasks.make_env("MemoryManip/OpenDoor-v1")
    info = env.unwrapped.recording_env_info()
    assert info["env_id"] == "MemoryManip/OpenDoor-v1" and info["max_episode_steps"] == env.max_episode_steps
    assert info["env_kwargs"]["control_mode"] == "pd_ee_pose" and info["env_kwargs"]["sim_backend"] == "physx_cpu"
    assert env.unwrapped.control_mode == "pd_ee_pose" and env.spec.id == "MemoryManip/OpenDoor-v1"
    raw = gym.make(info["env_id"], **info["env_kwargs"]).unwrapped
    raw.reset(seed=9)
    env.reset(seed=9)
    np.testing.assert_array_equal(flat_state(env.unwrapped.get_state()),
                                  flat_state({k: v for k, v in _np_tree(raw.get_state_dict()).items()}))
    raw.close()
    env.close()


def _np_tree(x):
    if isinstance(x, dict):
        return {k: _np_tree(v) for k, v in x.items()}
    return x.cpu().numpy()[0]

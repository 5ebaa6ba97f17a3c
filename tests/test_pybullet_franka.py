"""The PyBullet twin of Memory-Manip-Bench: kinematics against both simulators, env contract,
determinism, hidden state (the same hiding test on both simulators), experts, replay, and the
cross-simulator phase sequence."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import maniskill_tasks
import pybullet_franka
from camp import envs as camp_envs
from maniskill_tasks.definitions import button_lightbulb as BL
from maniskill_tasks.definitions import probe_insert as PI
from maniskill_tasks.definitions import stack_lego as SL
from maniskill_tasks.definitions import uncover_blocks as UB
from maniskill_tasks.definitions.common import ROBOT_BASE_POS
from pybullet_franka.robot import kinematics


def short(task: str) -> str:
    return task.split("/")[1].split("-")[0]


TASKS = list(pybullet_franka.TASK_IDS)
#: the twin's id -> the ManiSkill id of the same task
MANISKILL_ID = {t: next(m for m in maniskill_tasks.TASK_IDS if short(m) == short(t)) for t in TASKS}
#: tasks whose expert meets the bar on the twin (Probe-Insert's does not yet: see the README)
EXPERT_TASKS = [t for t in TASKS if "ProbeInsert" not in t]
HIDDEN_KEY = {"UncoverBlocks": "block", "ProbeInsert": "deep", "ButtonLightbulb": "mapping", "StackLego": "good"}


def hidden_options(task: str) -> list[dict]:
    """Reset options giving every value of the hidden variable (the layout stays the seed's)."""
    name = short(task)
    if name == "UncoverBlocks":
        return [{"block": k} for k in range(UB.N_COVERS)]
    if name == "ProbeInsert":
        return [{"deep": k} for k in range(PI.N_HOLES)]
    if name == "StackLego":
        return [{"good": k} for k in range(SL.N_BLOCKS)]
    assert BL.N_BUTTONS == 3
    return [{"mapping": m} for m in ([0, 1, 2], [1, 2, 0], [2, 0, 1])]


@pytest.fixture(scope="module")
def twins():
    made = {t: pybullet_franka.make_env(t) for t in TASKS}
    yield made
    for e in made.values():
        e.close()


def expert_episode(env, seed: int, options: dict | None = None, max_steps: int | None = None) -> dict:
    """One expert episode: the states, the sequence of task-progress values, the outcome."""
    obs, info = env.reset(seed=seed, options=options)
    expert = camp_envs.make_expert(env)
    expert.reset()
    states, phases = [env.unwrapped.get_state()], [env.unwrapped.privileged_info()["status"]]
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        steps += 1
        states.append(env.unwrapped.get_state())
        status = env.unwrapped.privileged_info()["status"]
        if status != phases[-1]:
            phases.append(status)
        if term or trunc or (max_steps is not None and steps >= max_steps):
            break
    return {"states": states, "phases": phases, "success": info["is_success"], "failure": info["failure"],
            "steps": steps}


def flat(state) -> np.ndarray:
    if isinstance(state, dict):
        return np.concatenate([np.zeros(0)] + [flat(state[k]) for k in sorted(state)])
    return np.asarray(state, dtype=np.float64).reshape(-1)


# ------------------------------------------------------------------------------ kinematics
def test_fk_agrees_with_pybullet_link_state_and_maniskill_tcp():
    """The same joints give the same TCP (within 1 mm) in PyBullet, pytorch-kinematics and ManiSkill."""
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401

    kin = kinematics()
    rng = np.random.default_rng(0)
    qs = rng.uniform(kin.lower.numpy() + 0.05, kin.upper.numpy() - 0.05, size=(20, 7))
    env = pybullet_franka.make_env(TASKS[0])
    bullet_p, bullet_q = [], []
    for q in qs:
        env.robot.set_qpos_qvel(np.r_[q, 0.04, 0.04], np.zeros(9))
        p, quat = env.robot.tcp_link_pose_world()
        bullet_p.append(p - ROBOT_BASE_POS)
        bullet_q.append(quat)
    env.close()
    ms = gym.make("PickCube-v1", obs_mode="state", control_mode="pd_ee_pose", sim_backend="physx_cpu",
                  render_backend="sapien_cpu", robot_uids="panda_wristcam").unwrapped
    ms.reset(seed=0)
    base = ms.agent.robot.pose.p.numpy()[0]
    ms_p = []
    for q in qs:
        ms.agent.robot.set_qpos(torch.tensor([[*q, 0.04, 0.04]], dtype=torch.float32))
        ms_p.append(ms.agent.tcp.pose.p.numpy()[0] - base)
    ms.close()
    fk_p, fk_q = kin.fk(qs)
    assert np.abs(np.stack(bullet_p) - fk_p).max() < 1e-4  # float64 in both: well under a millimetre
    assert np.abs(np.stack(ms_p) - fk_p).max() < 1e-3  # ManiSkill's float32 simulator
    assert np.abs(np.stack(ms_p) - np.stack(bullet_p)).max() < 1e-3
    dots = np.abs(np.sum(np.stack(bullet_q) * fk_q, axis=-1))
    assert np.all(dots > np.cos(1e-3 / 2))  # orientations within 1 mrad


def test_absolute_tcp_action_reaches_its_target(twins):
    """A 7-D absolute target in the base frame is where the TCP goes (IK through camp.kinematics)."""
    env = twins[TASKS[0]]
    obs, _ = env.reset(seed=0)
    target = np.array([0.55, 0.08, 0.22, np.pi, 0.0, 0.3, 1.0], dtype=np.float32)
    for _ in range(30):
        obs, *_ = env.step(target)
    np.testing.assert_allclose(obs["proprio"][:3], target[:3], atol=3e-3)
    np.testing.assert_allclose(obs["proprio"][3:6], target[3:6], atol=2e-2)
    assert env.control_freq == 20 and env.control_mode == "pd_ee_pose"


# ------------------------------------------------------------------------------ env contract
def test_ids_registered_and_dispatched():
    import gymnasium as gym

    for t in TASKS:
        assert t.startswith("MemoryManipBullet/") and t in gym.registry
        assert t in camp_envs.all_task_ids()
    env = camp_envs.make_env(TASKS[0], obs_mode="state")
    assert isinstance(env, pybullet_franka.BulletTaskEnv) and env.spec.id == TASKS[0]
    env.close()
    with pytest.raises(ValueError, match="MemoryManipBullet"):
        camp_envs.make_env("MemoryManipBullet/NoSuchTask-v0")


@pytest.mark.parametrize("task", TASKS)
def test_check_env(twins, task):
    check_env(twins[task], skip_render_check=True)


def test_rgb_observations_and_render():
    env = pybullet_franka.make_env(TASKS[0], obs_mode="rgb", render_mode="rgb_array", camera_size=64)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for key in ("third_rgb", "wrist_rgb"):
        assert obs[key].shape == (64, 64, 3) and obs[key].dtype == np.uint8
        assert obs[key].std() > 5  # a real picture, not a blank frame
    frame = env.render()
    assert frame.shape == (384, 384, 3) and frame.std() > 5
    # the wrist camera moves with the hand
    obs2, *_ = env.step(np.r_[obs["proprio"][:3] + [0.0, 0.1, 0.0], obs["proprio"][3:]].astype(np.float32))
    for _ in range(5):
        obs2, *_ = env.step(np.r_[obs["proprio"][:3] + [0.0, 0.1, 0.0], obs["proprio"][3:]].astype(np.float32))
    assert np.abs(obs2["wrist_rgb"].astype(int) - obs["wrist_rgb"]).mean() > 1.0
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_bit_identical_states(twins, task):
    env = twins[task]
    a = expert_episode(env, seed=4, max_steps=40)
    other = pybullet_franka.make_env(task)  # a fresh env too: nothing carries over from construction
    b = expert_episode(other, seed=4, max_steps=40)
    other.close()
    assert len(a["states"]) == len(b["states"])
    for sa, sb in zip(a["states"], b["states"]):
        np.testing.assert_array_equal(flat(sa), flat(sb))
    c = expert_episode(env, seed=5, max_steps=5)
    assert not np.array_equal(flat(c["states"][0]), flat(a["states"][0]))


@pytest.mark.parametrize("task", TASKS)
def test_state_restore_keeps_hidden_variable(twins, task):
    env = twins[task]
    opts = hidden_options(task)
    obs, _ = env.reset(seed=5, options=opts[-1])
    hold = obs["proprio"] + np.array([0.01, 0.0, 0.02, 0, 0, 0, 0], dtype=np.float32)
    for _ in range(3):
        obs, *_ = env.step(hold)
    saved = env.get_state()
    assert all(np.asarray(v).ndim == 1 for v in saved["task"].values())
    after_a, *_ = env.step(hold)
    env.reset(seed=5, options=opts[-1])
    env.set_state(saved)
    assert env.privileged_info()[HIDDEN_KEY[short(task)]] == list(opts[-1].values())[0]
    # PyBullet renormalizes quaternions on a reset of a pose: equal to the last bits
    np.testing.assert_allclose(flat(env.get_state()), flat(saved), rtol=0, atol=1e-15)
    after_b, *_ = env.step(hold)
    # contact caches are not in the state: objects resting on the table agree to solver precision
    np.testing.assert_allclose(after_a["state"], after_b["state"], atol=5e-4)
    np.testing.assert_allclose(after_a["proprio"], after_b["proprio"], atol=1e-4)


# ------------------------------------------------------------------------------ hiding (both simulators)
def _make(sim: str, task: str, obs_mode: str):
    if sim == "maniskill":
        import maniskill_tasks

        return maniskill_tasks.make_env(MANISKILL_ID[task], obs_mode=obs_mode)
    return pybullet_franka.make_env(task, obs_mode=obs_mode)


#: a block resting on the table settles to a slightly different pose when its (hidden) collision
#: bottom differs: 7e-5 m in PyBullet, 7e-6 m in ManiSkill after 15 steps (measured), far below
#: what a camera or a pose tracker resolves; poses are compared to this tolerance
STATE_ATOL = 1e-4


#: rendering noise: a pose that differs by solver noise (the block under another cover changes
#: the contact islands, so a resting cover ends 1e-7 m elsewhere) may flip an edge pixel between
#: an object and what is behind it; at most this fraction of pixels may differ by more than
#: IMAGE_ATOL grey levels (measured: 3 of 16384 pixels, one edge, in one of 12 twin images)
IMAGE_ATOL = 2
IMAGE_MAX_FLIPPED = 1e-3


@pytest.mark.parametrize("sim,obs_mode", [("bullet", "state"), ("bullet", "rgb"), ("maniskill", "state"),
                                          pytest.param("maniskill", "rgb", marks=pytest.mark.slow)])
@pytest.mark.parametrize("task", TASKS)
def test_hidden_variable_is_hidden_in_every_observation(sim, obs_mode, task):
    """Same seed, every value of the hidden variable: the same state observations (to
    :data:`STATE_ATOL`) and the same images from both cameras (to :data:`IMAGE_ATOL` grey levels
    but for :data:`IMAGE_MAX_FLIPPED` of the pixels),
    at reset and after holding still for 15 steps. One test function, run on both simulators
    (ManiSkill's camera images, at ~8 steps/s on a CPU, under ``-m slow``)."""
    for seeds in [(0, 1) if obs_mode == "state" else (0,)]:
        env = _make(sim, task, obs_mode)
        for seed in seeds:
            seen = []
            for opt in hidden_options(task):
                obs, _ = env.reset(seed=seed, options=opt)
                assert env.unwrapped.privileged_info()[HIDDEN_KEY[short(task)]] == list(opt.values())[0]
                frames = [obs]
                for _ in range(15):
                    obs, *_ = env.step(obs["proprio"])
                frames.append(obs)
                seen.append(frames)
            for other in seen[1:]:
                for a, b in zip(seen[0], other):
                    for key in a:
                        msg = f"{sim} {task} {obs_mode} {key} seed {seed}"
                        if a[key].dtype == np.uint8:
                            diff = np.abs(a[key].astype(int) - b[key].astype(int)).max(-1)
                            assert (diff > IMAGE_ATOL).mean() <= IMAGE_MAX_FLIPPED, msg
                        else:
                            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=STATE_ATOL, err_msg=msg)
        env.close()


# ------------------------------------------------------------------------------ experts and replay
@pytest.mark.parametrize("task", EXPERT_TASKS)
def test_expert_succeeds_on_a_few_seeds(twins, task):
    results = [expert_episode(twins[task], seed) for seed in range(100, 103)]
    assert all(r["success"] for r in results), [(r["failure"], r["phases"]) for r in results]


@pytest.mark.parametrize("task", EXPERT_TASKS)
def test_cross_simulator_phase_sequence(twins, task):
    """A scripted expert episode from the same seed and hidden value in ManiSkill and in PyBullet:
    the same episode (layout, hidden variable), the same sequence of task phases (which covers,
    buttons, blocks were tried and put back, in which order) and the same outcome."""
    import maniskill_tasks

    ms = maniskill_tasks.make_env(MANISKILL_ID[task], obs_mode="state")
    seed = 7
    opt = option_making_last(ms, task, seed)
    assert opt == option_making_last(twins[task], task, seed)  # the same search order in both
    a = expert_episode(ms, seed, options=opt)
    ms_episode = ms.unwrapped.base_env.episode
    ms.close()
    b = expert_episode(twins[task], seed, options=opt)
    assert twins[task].episode == ms_episode
    assert a["phases"] == b["phases"] and len(a["phases"]) >= 2
    assert a["success"] and b["success"]


def option_making_last(env, task: str, seed: int) -> dict:
    """Reset options under which the expert's last alternative is the right one (a long search)."""
    env.reset(seed=seed)
    expert = camp_envs.make_expert(env)
    expert.reset()
    k = int(expert.order[-1])
    name = short(task)
    if name != "ButtonLightbulb":
        return {HIDDEN_KEY[name]: k}
    red = getattr(env.unwrapped, "base_env", env.unwrapped).episode.red
    others = iter(j for j in range(BL.N_BUTTONS) if j != red)
    return {"mapping": [red if i == k else next(others) for i in range(BL.N_BUTTONS)]}


def test_collect_and_exact_replay(tmp_path):
    """camp's collector and replayer work on the twin's ids, and a replay is bit-exact."""
    from camp.data import load_dataset
    from camp.evaluation.demos import collect_demonstrations, replay_episode

    task = "MemoryManipBullet/ButtonLightbulb-v0"
    out = tmp_path / "demos.h5"
    summary = collect_demonstrations(task, 1, seed=3, out=out, progress=False)
    assert summary.successes == 1
    ds = load_dataset(out, load_env_states=True)
    assert ds.env_id == task and ds[0].actions.shape[1] == 7
    r = replay_episode(out, 0)
    assert r.exact and r.success and r.steps == ds[0].length


def test_pybullet_runs_headless():
    """DIRECT mode and TinyRenderer: no display, no GPU; every env owns its own client."""
    env = pybullet_franka.make_env(TASKS[0])
    assert pb.getConnectionInfo(env.client)["connectionMethod"] == pb.DIRECT
    env.close()

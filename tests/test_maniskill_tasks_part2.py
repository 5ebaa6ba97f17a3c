"""Memory-Manip-Bench part 2 (Uncover-Blocks, Button-Lightbulb, Probe-Insert, Stack-Lego): env contract,
determinism, hidden state, aliasing, task physics, experts, rendering and ManiSkill replay."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

maniskill_tasks = pytest.importorskip("maniskill_tasks")
from memory_manip import button_lightbulb as BL  # noqa: E402
from memory_manip import probe_insert as PI  # noqa: E402
from memory_manip import stack_lego as SL  # noqa: E402
from memory_manip import uncover_blocks as UB  # noqa: E402
from maniskill_tasks.replay import main as replay_main  # noqa: E402
from maniskill_helpers import flat_state, record_demo, rollout  # noqa: E402
from manip_progress import assert_finished  # noqa: E402

UNCOVER, BUTTON, PROBE = "MemoryManip/UncoverBlocks-v1", "MemoryManip/ButtonLightbulb-v1", "MemoryManip/ProbeInsert-v1"
STACK = "MemoryManip/StackLego-v1"
TASKS = [UNCOVER, BUTTON, PROBE, STACK]


DEFINITION = {UNCOVER: UB, BUTTON: BL, PROBE: PI, STACK: SL}


def hidden_options(task: str, env) -> list[dict]:
    """Reset options that give every value of the task's hidden variable (same layout for a seed)."""
    opts = DEFINITION[task].hidden_options()
    return opts[:3] if task == BUTTON else opts  # three of the six wirings are enough here


def option_making_target(task: str, env, seed: int, k: int) -> dict:
    """Reset options under which the alternative ``k`` is the right one (for a given seed's layout)."""
    env.reset(seed=seed)
    return DEFINITION[task].target_options(env.unwrapped.episode, k)


HIDDEN_KEY = {task: definition.HIDDEN_KEY for task, definition in DEFINITION.items()}


@pytest.fixture(scope="module")
def envs():
    made = {t: maniskill_tasks.make_env(t, obs_mode="state") for t in TASKS}
    yield made
    for e in made.values():
        e.close()


def run_until(env, expert, obs, info, stop, max_steps=300):
    """Step the expert until ``stop(label)`` holds for the waypoint it is about to follow."""
    for _ in range(max_steps):
        if stop(expert.current_label):
            return obs, info
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        assert not (term or trunc), f"episode ended before the aliasing point ({expert.current_label})"
    raise AssertionError("aliasing point not reached")


# ------------------------------------------------------------------------------------ contract
def test_ids_registered():
    import gymnasium as gym

    for t in TASKS:
        assert t in maniskill_tasks.TASK_IDS and gym.spec(t).namespace == "MemoryManip"


@pytest.mark.parametrize("task", TASKS)
def test_check_env(envs, task):
    env = envs[task]
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"state", "proprio"} and obs["proprio"].shape == (7,)
    assert info["is_success"] is False and info["failure"] is None


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_episode(envs, task):
    env = envs[task]
    a, b, c = rollout(env, 11, 40), rollout(env, 11, 40), rollout(env, 12, 40)
    assert len(a["act"]) == len(b["act"]) == 40
    for sa, sb in zip(a["state"], b["state"]):
        np.testing.assert_array_equal(flat_state(sa), flat_state(sb))
    np.testing.assert_array_equal(np.stack(a["act"]), np.stack(b["act"]))
    assert not np.array_equal(flat_state(a["state"][0]), flat_state(c["state"][0]))


@pytest.mark.parametrize("task", TASKS)
def test_state_obs_never_shows_hidden(envs, task):
    """Same seed, every value of the hidden variable: the observation at reset is identical."""
    env = envs[task]
    firsts = []
    for opt in hidden_options(task, env):
        obs, _ = env.reset(seed=3, options=opt)
        assert env.unwrapped.privileged_info()[HIDDEN_KEY[task]] == list(opt.values())[0]
        firsts.append(obs)
    for o in firsts[1:]:
        np.testing.assert_array_equal(o["state"], firsts[0]["state"])
        np.testing.assert_array_equal(o["proprio"], firsts[0]["proprio"])


@pytest.mark.parametrize("task", [UNCOVER, BUTTON, PROBE])
def test_state_restore_keeps_hidden_variable(envs, task):
    env = envs[task]
    opts = hidden_options(task, env)
    obs, _ = env.reset(seed=5, options=opts[-1])
    # free motion only: PhysX contact caches are not part of any saved state, so a restore in
    # the middle of a grasp agrees only to ~1 mm (the reason the scene is rebuilt at every reset)
    hold = obs["proprio"] + np.array([0.01, 0.0, 0.02, 0, 0, 0, 0], dtype=np.float32)
    for _ in range(3):
        obs, *_ = env.step(hold)
    saved = env.unwrapped.get_state()
    assert "task" in saved and all(np.asarray(v).ndim == 1 for v in saved["task"].values())
    after_a, *_ = env.step(hold)
    env.reset(seed=6, options=opts[0])
    env.unwrapped.set_state(saved)
    assert env.unwrapped.privileged_info()[HIDDEN_KEY[task]] == list(opts[-1].values())[0]
    after_b, *_ = env.step(hold)
    # objects resting on the table (a cover, the peg) settle slightly differently after a restore
    # (PhysX's resting-contact caches are not in the state): agreement to 0.5 mm, not bit-exact
    np.testing.assert_allclose(after_a["state"], after_b["state"], atol=5e-4)
    np.testing.assert_allclose(after_a["proprio"], after_b["proprio"], atol=1e-5)


# ------------------------------------------------------------------------------------ aliasing
def _first_attempt_fails(env, task, seed):
    env.reset(seed=seed)
    expert = maniskill_tasks.make_expert(env)
    expert.reset()
    order = [int(k) for k in expert.order]
    obs, info = env.reset(seed=seed, options=option_making_target(task, env, seed, order[-1]))
    expert.reset()
    assert [int(k) for k in expert.order] == order
    return expert, order, obs, info


@pytest.mark.parametrize("task,word", [(UNCOVER, "cover"), (BUTTON, "button"), (STACK, "block")])
def test_aliasing_back_home_after_a_miss(envs, task, word):
    """After one failed attempt and the return home the observation equals the first one, but
    the expert's next target is another alternative."""
    env = envs[task]
    expert, order, obs0, info = _first_attempt_fails(env, task, seed=21)
    first_target = expert.plan[0].pos
    obs, info = run_until(env, expert, obs0, info, lambda lab: lab == "home")
    obs, info = run_until(env, expert, obs, info, lambda lab: lab != "home")
    if task == STACK:
        # the tipped block is squared up and put back to within millimetres and a few degrees of yaw
        for i in (0, 7):
            np.testing.assert_allclose(obs["state"][i:i + 3], obs0["state"][i:i + 3], atol=0.01)
            np.testing.assert_allclose(np.abs(obs["state"][i + 3:i + 7]), np.abs(obs0["state"][i + 3:i + 7]), atol=0.07)
        np.testing.assert_array_equal(obs["state"][14:], obs0["state"][14:])
    else:
        np.testing.assert_allclose(obs["state"], obs0["state"], atol=0.01)
    np.testing.assert_allclose(obs["proprio"][:3], obs0["proprio"][:3], atol=0.03)
    np.testing.assert_allclose(obs["proprio"][6], obs0["proprio"][6], atol=0.05)
    assert expert.current_label == f"above {word} {order[1]}"
    assert np.linalg.norm(expert._follower.current.pos - first_target) > 0.08


def test_aliasing_probe_insert_ready_pose(envs):
    """At the ready pose (peg in hand) before the first probe and after a failed one the
    observation is the same; the next hole differs."""
    env = envs[PROBE]
    expert, order, obs, info = _first_attempt_fails(env, PROBE, seed=21)
    obs, info = run_until(env, expert, obs, info, lambda lab: lab.startswith("above hole"))
    obs_a, next_a = obs, expert._follower.current.pos.copy()
    obs, info = run_until(env, expert, obs, info, lambda lab: lab.startswith("pull out"))
    obs, info = run_until(env, expert, obs, info, lambda lab: lab.startswith("above hole"))
    np.testing.assert_allclose(obs["state"], obs_a["state"], atol=0.01)  # peg pose (in hand) and fixture
    np.testing.assert_allclose(obs["proprio"], obs_a["proprio"], atol=0.02)
    assert expert.current_label == f"above hole {order[1]}"
    assert np.linalg.norm(expert._follower.current.pos - next_a) > 0.08


def test_aliasing_button_probe_result_is_gone(envs):
    """Right after a probe is released the observation is the same whether it lit the red-base
    bulb or a grey one; the expert then presses the same button again in one case only."""
    env = envs[BUTTON]
    seed = 8
    env.reset(seed=seed)
    expert = maniskill_tasks.make_expert(env)
    expert.reset()
    k = int(expert.order[0])
    views, nexts, lit_during = [], [], []
    for target in (k, int(expert.order[-1])):
        obs, info = env.reset(seed=seed, options=option_making_target(BUTTON, env, seed, target))
        expert.reset()
        red = env.unwrapped.base_env.episode.red
        lit = []
        while not expert.current_label.startswith("release"):
            obs, _, _, _, info = env.step(expert.act(obs, info))
            lit.append(obs["state"][3:6].copy())
        obs, info = run_until(env, expert, obs, info, lambda lab: not lab.startswith("release"))
        views.append(obs)
        nexts.append(expert.current_label)
        lit_during.append(np.max(lit, axis=0)[red])
    assert lit_during == [1.0, 0.0]  # the probe showed the red bulb glowing in one case only
    np.testing.assert_allclose(views[0]["state"], views[1]["state"], atol=1e-3)
    np.testing.assert_allclose(views[0]["proprio"], views[1]["proprio"], atol=0.01)
    assert nexts == [f"activate button {k}", "home"]


# ------------------------------------------------------------------------------------ task rules
def test_uncover_relifting_an_empty_cover_fails(envs):
    import torch
    from mani_skill.utils.structs.pose import Pose

    env = envs[UNCOVER]
    obs, _ = env.reset(seed=0, options={"block": 2})
    task = env.unwrapped.base_env
    xy = UB.cover_xy(task.episode, 0)
    out = []
    for z in (0.08, 0.0, 0.08):
        task.covers[0].set_pose(Pose.create_from_pq(torch.tensor([[*xy, z]], dtype=torch.float32)))
        _, _, term, _, info = env.step(obs["proprio"])
        out.append((term, info))
    assert out[0][1]["failure"] is None and out[1][1]["failure"] is None
    assert out[2][0] and out[2][1]["failure"] == "relifted_empty_cover" and not out[2][1]["is_success"]


def test_uncover_block_hidden_until_lifted(envs):
    env = envs[UNCOVER]
    out = rollout(env, 4, env.max_episode_steps)
    vis = np.array([o["state"][-1] for o in out["obs"]])
    assert out["info"][-1]["is_success"] and vis[-1] == 1.0 and vis[:-1].max() == 0.0


def test_button_probe_is_not_an_activation(envs):
    """The expert's probe of the right button lights the red bulb but does not succeed; the
    long press afterwards does. Pressing a wrongly wired, already probed button again fails."""
    env = envs[BUTTON]
    expert, order, obs, info = _first_attempt_fails(env, BUTTON, seed=2)
    out = {"held": [], "succ": [], "label": []}
    for _ in range(env.max_episode_steps):
        a = expert.act(obs, info)
        obs, _, term, trunc, info = env.step(a)
        out["held"].append(env.unwrapped.privileged_info()["held"][order[-1]])
        out["succ"].append(info["is_success"])
        out["label"].append(expert.current_label)
        if term or trunc:
            break
    assert info["is_success"] and info["failure"] is None
    activation = ("activate", "hold button")
    probe_steps = [h for h, lab in zip(out["held"], out["label"]) if not lab.startswith(activation)]
    assert 0 < max(probe_steps) < BL.ACTIVATE_STEPS  # the probe pressed it, briefly
    assert not any(s for s, lab in zip(out["succ"], out["label"]) if not lab.startswith(activation))
    # re-pressing the first, wrongly wired button is the failure: lift the hand off the
    # activated button, then hold the wrong one down (through its spring's drive target)
    up = obs["proprio"] + np.array([0, 0, 0.04, 0, 0, 0, 0], dtype=np.float32)
    for _ in range(8):
        obs, _, term, _, info = env.step(up)
    assert info["failure"] is None and not info["is_success"]
    env.unwrapped.base_env.panel.active_joints[order[0]].set_drive_target(-0.01)
    _, _, term, _, info = env.step(up)
    assert term and info["failure"] == "repressed_wrong_button"


def test_probe_insert_shallow_holes_stop_the_peg(envs):
    """Probing shallow holes the peg stops at the floor (no penetration), then goes in the deep one."""
    env = envs[PROBE]
    expert, order, obs, info = _first_attempt_fails(env, PROBE, seed=3)
    task = env.unwrapped.base_env
    bottoms = {k: [] for k in range(PI.N_HOLES)}
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        p = obs["state"][:3]
        k = PI.hole_under_peg(task.episode, p)
        if k >= 0:
            bottoms[k].append(PI.peg_bottom(p))
        if term or trunc:
            break
    assert info["is_success"] and info["failure"] is None
    for k in order[:-1]:  # the shallow ones: entered, stopped within 2 mm of the floor
        assert min(bottoms[k]) < PI.ENTERED_BOTTOM
        assert PI.SHALLOW_FLOOR - 0.002 < min(bottoms[k]) < PI.SHALLOW_FLOOR + 0.004
    assert min(bottoms[order[-1]]) < PI.INSERTED_BOTTOM
    assert env.unwrapped.privileged_info()["status"] == [2 if k != order[-1] else 1 for k in range(3)]


def test_stack_lego_solid_block_tips_and_hollow_one_seats(envs):
    """The block tried first (solid bottom) tips visibly when the grip loosens on the base and is
    put back; the hollow one seats flush. Setting the returned solid block on the base again fails."""
    from mani_skill.utils.structs.pose import Pose
    import torch

    env = envs[STACK]
    expert, order, obs, info = _first_attempt_fails(env, STACK, seed=5)
    bad = order[0]
    tilt = []
    while True:
        lab = expert.current_label
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if lab == f"loosen grip on block {bad}":
            tilt.append(np.degrees(np.arccos(np.clip(SL.up_cos(obs["state"][7 * bad + 3:7 * bad + 7]), -1, 1))))
        if term or trunc:
            break
    assert info["is_success"] and info["failure"] is None
    assert max(tilt) > 8.0  # the failed stack is visible
    task = env.unwrapped.base_env
    assert env.unwrapped.privileged_info()["status"][bad] == SL.RETURNED
    good_pose = obs["state"][7 * (1 - bad):7 * (1 - bad) + 7]
    assert abs(good_pose[2] - SL.BASE_TOP) < SL.SEATED_TOL
    # the other block moved away, the solid one set on the base again: the failure
    task.blocks[1 - bad].set_pose(Pose.create_from_pq(torch.tensor([[*SL.block_spot(task.episode, 1 - bad), 0.0]])))
    task.blocks[bad].set_pose(Pose.create_from_pq(torch.tensor([[*SL.base_xy(task.episode), SL.BASE_TOP + 0.01]])))
    _, _, term, _, info = env.step(obs["proprio"])
    assert term and info["failure"] == "retried_bad_block"


def test_stack_lego_state_restore(envs):
    """The hidden variable shapes the blocks' collision geometry, which is built at reset: a state
    restores into an episode of the same seed, and a state of the other geometry is refused."""
    env = envs[STACK]
    obs, _ = env.reset(seed=5, options={"good": 1})
    hold = obs["proprio"] + np.array([0.01, 0.0, 0.02, 0, 0, 0, 0], dtype=np.float32)
    for _ in range(3):
        env.step(hold)
    saved = env.unwrapped.get_state()
    after_a, *_ = env.step(hold)
    env.reset(seed=5, options={"good": 1})
    env.unwrapped.set_state(saved)
    after_b, *_ = env.step(hold)
    np.testing.assert_allclose(after_a["state"], after_b["state"], atol=5e-4)
    env.reset(seed=5, options={"good": 0})
    with pytest.raises(RuntimeError, match="reset with the recorded episode's seed"):
        env.unwrapped.set_state(saved)


@pytest.mark.parametrize("task", TASKS)
def test_expert_succeeds_on_a_few_seeds(envs, task):
    env = envs[task]
    for seed in (100, 101):
        out = rollout(env, seed, env.max_episode_steps)
        assert out["info"][-1]["is_success"], f"{task} seed {seed} failed"
        assert all(i["failure"] is None for i in out["info"])
        assert_finished(task, env.unwrapped.progress())


# ------------------------------------------------------------------------------------ rendering
@pytest.mark.parametrize("task", TASKS)
def test_rendering_smoke(task):
    env = maniskill_tasks.make_env(task, obs_mode="rgb", render_mode="rgb_array")
    try:
        obs, info = env.reset(seed=0)
        obs, *_ = env.step(obs["proprio"])
        assert set(obs) == {"third_rgb", "wrist_rgb", "proprio"}
        for k in ("third_rgb", "wrist_rgb"):
            assert obs[k].shape == (128, 128, 3) and obs[k].dtype == np.uint8 and obs[k].std() > 10
        assert env.observation_space.contains(obs)
        frame = env.render()
        assert frame.shape == (384, 384, 3) and frame.std() > 10
        if task == BUTTON:
            # a glowing bulb changes the third-person picture
            task_env = env.unwrapped.base_env
            task_env.panel.active_joints[0].set_drive_target(-0.01)  # hold button 0 down
            lit_obs, *_ = env.step(obs["proprio"])
            assert task_env.lit().any()
            diff = np.abs(lit_obs["third_rgb"].astype(int) - obs["third_rgb"].astype(int)).sum(-1)
            assert (diff > 60).sum() >= 4
    finally:
        env.close()


# ------------------------------------------------------------------------------------ replay
@pytest.mark.parametrize("task", TASKS)
def test_maniskill_replay_tool_reproduces_the_demo(envs, task, tmp_path):
    """ManiSkill's replay_trajectory, run through maniskill_tasks.replay, replays a demo by its
    actions to success with the same hidden variable."""
    env = envs[task]
    expert = maniskill_tasks.make_expert(env)
    for seed in range(40):  # a short demo: the right alternative is the expert's first choice
        env.reset(seed=seed)
        expert.reset()
        info = env.unwrapped.privileged_info()
        right = {UNCOVER: "block", BUTTON: "target_button", PROBE: "deep", STACK: "good"}[task]
        if int(expert.order[0]) == info[right]:
            break
    path = tmp_path / "demo.h5"
    record_demo(env, seed, path)
    replay_main(["--traj-path", str(path), "--save-traj"])
    out = tmp_path / "demo.state.pd_ee_pose.physx_cpu.h5"
    with h5py.File(out, "r") as f, h5py.File(path, "r") as g:
        assert list(f.keys()) == ["traj_0"], "the replay did not end in success"
        assert bool(f["traj_0/success"][-1])
        np.testing.assert_array_equal(f["traj_0/env_states/task/episode"][()], g["traj_0/env_states/task/episode"][()])

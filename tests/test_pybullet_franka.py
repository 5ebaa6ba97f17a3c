"""The PyBullet twin of Memory-Manip-Bench: kinematics against both simulators, env contract,
determinism, hidden state (the hiding and evidence checks of ``memory_manip.checks``, which
``tests/test_maniskill_hiding.py`` runs on ManiSkill), experts, the cross-simulator phase
sequence, camp-cli end to end, and running without SAPIEN."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import textwrap

import numpy as np
import pybullet as pb
import pytest
import torch
from click.testing import CliRunner
from gymnasium.utils.env_checker import check_env

import pybullet_franka
from camp import envs as camp_envs
from manip_progress import assert_finished
from memory_manip import block_swap as BS
from memory_manip import checks
from memory_manip import open_door as OD
from memory_manip.common import ROBOT_BASE_POS, world_to_base
from pybullet_franka.robot import kinematics

TASKS = list(pybullet_franka.TASK_IDS)


def short(task: str) -> str:
    return task.split("/")[1].split("-")[0]


def definition(task: str):
    """The task's definition module (``FindSoda`` -> ``memory_manip.find_soda``)."""
    snake = "".join("_" + c.lower() if c.isupper() else c for c in short(task)).lstrip("_")
    return importlib.import_module(f"memory_manip.{snake}")


#: the twin's id -> the ManiSkill id of the same task (the same name and version)
MANISKILL_ID = {t: t.replace("MemoryManipBullet/", "MemoryManip/") for t in TASKS}


@pytest.fixture(scope="module")
def twins():
    made = {}

    def get(task):
        if task not in made:
            made[task] = pybullet_franka.make_env(task)
        return made[task]

    yield get
    for e in made.values():
        e.close()


def phase(env, before: tuple | None = None) -> tuple:
    """The task phase now, as both simulators measure it: the task progress where the task keeps
    one (drawers opened and shut, covers lifted, buttons and holes probed, blocks tried); for
    Open-Door, per door, whether the hand has been hooked into its handle (1) and whether it has
    swung open by 0.1 rad (2), kept from the phase ``before``; for Block-Swap the slot each cube
    rests on (-1 while it is carried)."""
    u = env.unwrapped
    task = getattr(u, "base_env", u)
    info = task.privileged_info()
    if "status" in info:
        return tuple(info["status"])
    ep = task.episode
    if isinstance(ep, OD.OpenDoorEpisode):
        tcp = task.proprio()[:3]
        status = list(before or (0,) * OD.N_DOORS)
        for k, angle in enumerate(task.door_angles()):
            if np.linalg.norm(tcp - world_to_base(OD.hook_position(ep, k))) < 0.01:
                status[k] = max(status[k], 1)
            if angle > 0.1:
                status[k] = 2
        return tuple(status)
    slots = []
    for pose in task.cube_poses():
        near = [i for i in range(3) if np.linalg.norm(pose[:2] - ep.slot_xy(i)) < BS.PLACE_TOL
                and pose[2] < BS.CUBE_HALF + 0.01]
        slots.append(near[0] if near else -1)
    return tuple(slots)


def expert_episode(env, seed: int, options: dict | None = None, max_steps: int | None = None) -> dict:
    """One expert episode: the states, the sequence of phases (:func:`phase`), the outcome."""
    obs, info = env.reset(seed=seed, options=options)
    expert = camp_envs.make_expert(env)
    expert.reset()
    states, phases = [env.unwrapped.get_state()], [phase(env)]
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        steps += 1
        states.append(env.unwrapped.get_state())
        now = phase(env, phases[-1])
        if now != phases[-1]:
            phases.append(now)
        if term or trunc or (max_steps is not None and steps >= max_steps):
            break
    return {"states": states, "phases": phases, "success": info["is_success"], "failure": info["failure"],
            "steps": steps, "progress": env.unwrapped.progress()}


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
    env = twins("MemoryManipBullet/UncoverBlocks-v1")
    obs, _ = env.reset(seed=0)
    target = np.array([0.55, 0.08, 0.22, np.pi, 0.0, 0.3, 1.0], dtype=np.float32)
    for _ in range(30):
        obs, *_ = env.step(target)
    np.testing.assert_allclose(obs["proprio"][:3], target[:3], atol=3e-3)
    np.testing.assert_allclose(obs["proprio"][3:6], target[3:6], atol=2e-2)
    assert env.control_freq == 20 and env.control_mode == "pd_ee_pose"


def test_arm_weight_is_cancelled_and_pushes_are_bounded(twins):
    """ManiSkill's Panda has no weight (its links' gravity is off); the twin cancels it. A hand
    held still stays where it is, and a hand pushed into the table presses with its drives'
    torques alone: the table's normal force is the force those torques hold against
    (J^T F = tau), with no weight of the arm on top (the arm's weight once pushed a peg 60-100 N
    harder onto a hole's floor), and the torques stay within the PD law's cap."""
    from pybullet_franka import robot as R

    env = twins("MemoryManipBullet/StackLego-v1")
    obs, _ = env.reset(seed=0)
    start = obs["proprio"].copy()
    for _ in range(20):
        obs, *_ = env.step(start)
    np.testing.assert_allclose(obs["proprio"][:3], start[:3], atol=5e-4)
    # press on the bare table, away from the objects, 3 cm below its surface
    spot = np.r_[world_to_base([-0.25, 0.25, 0.05]), start[3:6], -1.0].astype(np.float32)
    for _ in range(40):
        obs, *_ = env.step(spot)
    press = spot.copy()
    press[2] = world_to_base([0, 0, -0.03])[2]
    # the fingers stick and slip on the table (about 50 N sideways), so a single step can be a slip
    # transient whose timing differs between machines: judge the balance over a second of pressing
    c = env.client
    normals, mismatch, over_cap = [], [], []
    for k in range(50):
        obs, *_ = env.step(press)
        if k < 30:
            continue
        normal = sum(p[9] for p in pb.getContactPoints(env.robot.uid, env.table, physicsClientId=c))
        st = pb.getJointStates(env.robot.uid, env.robot.arm, physicsClientId=c)
        q, v, tau = (np.array([s[i] for s in st]) for i in (0, 1, 3))  # tau: the position motors' torques
        _, _, jac = env.robot.kin._np.forward(q[None], jacobian=True)
        wrench = np.linalg.lstsq(jac[0].T, tau, rcond=None)[0]  # the TCP wrench the motors hold against
        normals.append(normal)
        mismatch.append(abs(normal + wrench[2]) / max(normal, 1e-9))
        cap = R.ARM_STIFFNESS * np.abs(env.robot._q_target - q) + R.ARM_DAMPING * np.abs(v) + R.ARM_FORCE_MARGIN
        over_cap.append(np.max(np.abs(tau) / cap))
    assert np.median(normals) > 20 and np.median(mismatch) < 0.1, (normals, mismatch)
    # the cap is set from the joint error before each substep; a slip moves the joints within it
    # (a slip step reached 2.01x with one OpenMP thread, under 2x with two; uncapped drives hold
    # the same press at about 35x the cap)
    assert np.median(over_cap) <= 1.5 and np.max(over_cap) <= 3.0, over_cap


# ------------------------------------------------------------------------------ env contract
def test_ids_registered_and_dispatched():
    import gymnasium as gym

    assert [short(t) for t in TASKS] == ["FindSoda", "OpenDoor", "BlockSwap", "UncoverBlocks", "ButtonLightbulb",
                                         "ProbeInsert", "StackLego"]
    for t in TASKS:
        assert t.startswith("MemoryManipBullet/") and t in gym.registry
        assert t in camp_envs.all_task_ids()
    env = camp_envs.make_env(TASKS[0], obs_mode="state")
    assert isinstance(env, pybullet_franka.BulletTaskEnv) and env.spec.id == TASKS[0]
    env.close()
    with pytest.raises(ValueError, match="MemoryManipBullet"):
        camp_envs.make_env("MemoryManipBullet/NoSuchTask-v1")


def test_maniskill_tasks_definitions_name_the_same_modules():
    """The definitions moved to the top-level ``memory_manip``; the old import path gives the very same modules."""
    import maniskill_tasks.definitions.find_soda as old_find_soda
    from maniskill_tasks.definitions import checks as old_checks
    from maniskill_tasks.definitions.common import WaypointFollower
    from maniskill_tasks.experts import WaypointExpert

    import memory_manip.common
    import memory_manip.experts
    import memory_manip.find_soda

    assert old_find_soda is memory_manip.find_soda and old_checks is checks
    assert WaypointFollower is memory_manip.common.WaypointFollower
    assert WaypointExpert is memory_manip.experts.WaypointExpert


def test_the_twin_runs_without_sapien(tmp_path):
    """In a Python where SAPIEN and ManiSkill cannot be imported, the twin makes, resets and steps
    a task (its definitions, expert and kinematics import no simulator but PyBullet)."""
    script = textwrap.dedent("""
        import importlib.abc, sys

        class NoSapien(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("sapien", "mani_skill", "maniskill_tasks"):
                    raise ImportError(f"{name} is blocked in this test")
                return None

        sys.meta_path.insert(0, NoSapien())
        import pybullet_franka
        env = pybullet_franka.make_env("MemoryManipBullet/FindSoda-v1")
        obs, info = env.reset(seed=0)
        expert = pybullet_franka.make_expert(env)
        expert.reset()
        for _ in range(5):
            obs, *_ = env.step(expert.act(obs, info))
        assert not any(m.split(".")[0] in ("sapien", "mani_skill") for m in sys.modules)
        print("ok", obs["state"].shape)
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "ok (9,)" in res.stdout


@pytest.mark.parametrize("task", TASKS)
def test_check_env(twins, task):
    check_env(twins(task), skip_render_check=True)


def test_rgb_observations_and_render():
    env = pybullet_franka.make_env(TASKS[0], obs_mode="rgb", render_mode="rgb_array", camera_size=64)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for key in ("third_rgb", "wrist_rgb"):
        assert obs[key].shape == (64, 64, 3) and obs[key].dtype == np.uint8
        assert obs[key].std() > 5  # a real picture, not a blank frame
    shown = env.render_cameras()
    for key in ("third_rgb", "wrist_rgb"):  # what the hiding checks look at is the observation
        np.testing.assert_array_equal(shown[key], obs[key])
    frame = env.render()
    assert frame.shape == (384, 384, 3) and frame.std() > 5
    # the wrist camera moves with the hand
    target = np.r_[obs["proprio"][:3] + [0.0, 0.1, 0.0], obs["proprio"][3:]].astype(np.float32)
    for _ in range(6):
        obs2, *_ = env.step(target)
    assert np.abs(obs2["wrist_rgb"].astype(int) - obs["wrist_rgb"]).mean() > 1.0
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_bit_identical_states(twins, task):
    env = twins(task)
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
    env, D = twins(task), definition(task)
    env.reset(seed=5)
    opt = D.hidden_options(env.episode)[-1]
    obs, _ = env.reset(seed=5, options=opt)
    hold = obs["proprio"] + np.array([0.01, 0.0, 0.02, 0, 0, 0, 0], dtype=np.float32)
    for _ in range(3):
        obs, *_ = env.step(hold)
    saved = env.get_state()
    assert all(np.asarray(v).ndim == 1 for v in saved["task"].values())
    after_a, *_ = env.step(hold)
    env.reset(seed=5, options=opt)
    env.set_state(saved)
    assert env.privileged_info()[D.HIDDEN_KEY] == opt[D.HIDDEN_KEY]
    # PyBullet renormalizes quaternions on a reset of a pose: equal to the last bits
    np.testing.assert_allclose(flat(env.get_state()), flat(saved), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(env.observe()["state"], obs["state"])
    after_b, *_ = env.step(hold)
    # contact caches are not in the state: objects resting on the table agree to solver precision
    np.testing.assert_allclose(after_a["state"], after_b["state"], atol=5e-4)
    np.testing.assert_allclose(after_a["proprio"], after_b["proprio"], atol=1e-4)


# ------------------------------------------------------------------------------ hiding and evidence
#: After the 15-step hold, state entries may differ by this much. PyBullet's solver (30 fixed
#: iterations) leaves ~1e-6 m of residue where the hidden object changes the contact set
#: (measured: 1.1e-6 m on one Uncover-Blocks cover, 8 nm on a Find-Soda drawer; everything else
#: exact), against 2e-8 m in PhysX (``test_maniskill_hiding.STATE_ATOL`` is 1e-6 there): a
#: thousandth of the 3 mm a pixel covers on the table.
STATE_ATOL = 1e-5
#: as in the ManiSkill test: at most this many edge-shift pixels after the hold, none at the hiding point
EDGE_PIXELS = 4
EVIDENCE_PIXELS = 30


#: seeds of the hiding check: one by default (~1-2 s per task), three more under ``-m slow``
HIDING_SEEDS = [pytest.param((0,), id="seed0"), pytest.param((1, 2, 3), id="seeds1-3", marks=pytest.mark.slow)]


@pytest.mark.parametrize("seeds", HIDING_SEEDS)
@pytest.mark.parametrize("task", TASKS)
def test_hidden_variable_is_hidden(task, seeds):
    """Every value of the hidden variable on one seed (Block-Swap: the same mid-task scene in
    episodes whose place A lies elsewhere): the state, the proprioception and both cameras are
    identical at the hiding point and after a hold (``memory_manip.checks``, the ManiSkill test's check)."""
    env = pybullet_franka.make_env(task, ignore_terminations=True)
    D = definition(task)
    try:
        for seed in seeds:
            res = checks.hiding_views(env, D, seed, make_expert=pybullet_franka.make_expert)
            assert len(res) == len(D.hidden_options(env.episode)) >= 2
            (first, held) = res[0][1]
            for opt, (first_b, held_b) in res[1:]:
                diff = checks.view_differences(first, first_b)
                assert not diff, f"{task} seed {seed}: {opt} differs from {res[0][0]} at the hiding point: {diff}"
                diff = checks.view_differences(held, held_b, obs_atol=STATE_ATOL, edge_pixels=EDGE_PIXELS)
                assert not diff, f"{task} seed {seed}: {opt} differs from {res[0][0]} after the hold: {diff}"
    finally:
        env.close()


def test_the_twins_hiding_check_sees_a_visible_difference():
    """Not vacuous: Block-Swap's colours swapped at reset (visible) are reported, in the state and both cameras."""
    env = pybullet_franka.make_env("MemoryManipBullet/BlockSwap-v1")
    env.reset(seed=0, options={"red_on_a": 0})
    a = checks.look(env)
    env.reset(seed=0, options={"red_on_a": 1})
    b = checks.look(env)
    env.close()
    diff = checks.view_differences(a, b, obs_atol=STATE_ATOL, edge_pixels=EDGE_PIXELS)
    assert {"obs/state", "camera/third_rgb", "camera/wrist_rgb"} <= set(diff)
    assert "obs/proprio" not in diff


@pytest.mark.parametrize("task", [t for t in TASKS if definition(t).EVIDENCE_WAYPOINT is not None])
def test_evidence_is_in_view(task):
    """The first attempt's outcome (right or wrong) shows in one of the twin's cameras, as in ManiSkill's."""
    env = pybullet_franka.make_env(task, ignore_terminations=True)
    try:
        views = checks.evidence_views(env, definition(task), 0, pybullet_franka.make_expert)
    finally:
        env.close()
    shown = {k: checks.changed_pixels(views["right"][f"camera/{k}"], views["wrong"][f"camera/{k}"])
             for k in ("third_rgb", "wrist_rgb")}
    assert max(shown.values()) >= EVIDENCE_PIXELS, f"{task}: changed pixels {shown}"


# ------------------------------------------------------------------------------ experts
#: the experts' seeds here (beyond the 0-99 the README's rates are measured on): one by
#: default, ten under ``-m slow``
EXPERT_SEEDS = [pytest.param((100,), id="seed100"),
                pytest.param(tuple(range(101, 111)), id="seeds101-110", marks=pytest.mark.slow)]


@pytest.mark.parametrize("seeds", EXPERT_SEEDS)
@pytest.mark.parametrize("task", TASKS)
def test_expert_succeeds(twins, task, seeds):
    """The definition's expert solves the twin's task (measured rates: README.md, Experts)."""
    results = [expert_episode(twins(task), seed) for seed in seeds]
    assert all(r["success"] for r in results), [(r["failure"], r["phases"]) for r in results]
    assert_finished(task, twins(task).unwrapped.progress())  # the last seed's end


def option_making_last(env, task: str, seed: int) -> dict:
    """Reset options under which the expert's last alternative is the right one (a long search)."""
    env.reset(seed=seed)
    expert = camp_envs.make_expert(env)
    expert.reset()
    u = env.unwrapped
    ep = getattr(u, "base_env", u).episode
    D = definition(task)
    if D is BS:  # nothing to search: the assignment that starts with blue on A
        return {"red_on_a": 0}
    return D.target_options(ep, int(expert.order[-1]))


#: the cross-simulator check (~5-10 s per task, most of it ManiSkill's) runs on three tasks by
#: default, one of each kind of phase (task progress, hooked handles, cube slots), and on the
#: other four under ``-m slow``
CROSS_SIM_DEFAULT = ("MemoryManipBullet/FindSoda-v1", "MemoryManipBullet/OpenDoor-v1", "MemoryManipBullet/BlockSwap-v1")


@pytest.mark.parametrize("task", [t if t in CROSS_SIM_DEFAULT else pytest.param(t, marks=pytest.mark.slow)
                                  for t in TASKS])
def test_cross_simulator_phase_sequence(twins, task):
    """A scripted expert episode from the same seed and hidden value in ManiSkill and in PyBullet:
    the same episode (layout, hidden variable), the same sequence of task phases (which drawers,
    doors, covers, buttons, holes and blocks were tried and put back, in which order; where the
    cubes went) and the same outcome."""
    import maniskill_tasks

    ms = maniskill_tasks.make_env(MANISKILL_ID[task], obs_mode="state")
    seed = 7
    opt = option_making_last(ms, task, seed)
    assert opt == option_making_last(twins(task), task, seed)  # the same search order in both
    a = expert_episode(ms, seed, options=opt)
    ms_episode = ms.unwrapped.base_env.episode
    ms.close()
    b = expert_episode(twins(task), seed, options=opt)
    assert twins(task).episode == ms_episode
    assert a["phases"] == b["phases"] and len(a["phases"]) >= 2
    assert a["success"] and b["success"]
    # the same progress measures at the end: every alternative tried (the right one was last)
    assert a["progress"] == b["progress"]
    assert_finished(task, b["progress"], longest=True)


# ------------------------------------------------------------------------------ camp-cli end to end
def test_camp_cli_collect_replay_train_eval(tmp_path):
    """camp-cli on a twin id: collect expert demos, replay one bit for bit, train a smoke policy, evaluate it."""
    from camp.data import load_dataset, read_meta
    from cli.main import cli

    task = "MemoryManipBullet/OpenDoor-v1"
    runner = CliRunner()
    demos = tmp_path / "demos.h5"
    res = runner.invoke(cli, ["collect", "--task", task, "--episodes", "2", "--seed", "3", "--out", str(demos),
                              "--quiet"])
    assert res.exit_code == 0, res.output
    meta = read_meta(demos)
    assert meta["env_info"]["env_id"] == task and meta["expert"]["successes"] == 2
    ds = load_dataset(demos, load_env_states=True)
    assert ds.env_id == task and ds[0].actions.shape[1] == 7 and ds[0].obs["state"].shape[1] == 5
    res = runner.invoke(cli, ["replay", "--demos", str(demos), "--episode", "1"])
    assert res.exit_code == 0, res.output
    assert "replay exact" in res.output and "success True" in res.output
    model = tmp_path / "model"
    res = runner.invoke(cli, ["train", "--task", task, "--demos", str(demos), "--method", "camp", "--preset", "smoke",
                              "--out", str(model), "--quiet"])
    assert res.exit_code == 0, res.output
    (run,) = model.iterdir()
    out = tmp_path / "results.json"
    res = runner.invoke(cli, ["eval", "--task", task, "--policy", str(run), "--episodes", "2", "--seed", "0",
                              "--max-steps", "15", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    r = json.loads(out.read_text())
    assert r["config"]["obs_mode"] == "state" and 0.0 <= r["success_rate"] <= 1.0
    assert [e["steps"] for e in r["episodes"]] == [15, 15]


def test_pybullet_runs_headless():
    """DIRECT mode and TinyRenderer: no display, no GPU; every env owns its own client."""
    env = pybullet_franka.make_env(TASKS[0])
    assert pb.getConnectionInfo(env.client)["connectionMethod"] == pb.DIRECT
    env.close()

"""Stock ManiSkill tasks in the pipeline, ManiSkill's own files, and a policy in ManiSkill's own
evaluation loop (the drop-in agent), on a stock task and on a Memory-Manip task."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("mani_skill")

import camp  # noqa: E402
from camp import envs  # noqa: E402
from camp.data import DatasetError, Episode, load_dataset, read_meta  # noqa: E402
from camp.evaluation import EVAL_SEED_OFFSET  # noqa: E402
from camp.evaluation.demos import collect_demonstrations, replay_episode  # noqa: E402
from camp.maniskill import ManiSkillAgent, make_cpu_vector_env  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "maniskill.md"
STOCK = "PickCube-v1"


@pytest.fixture(scope="module")
def pick(tmp_path_factory):
    """Motion-planned PickCube demonstrations in pd_ee_pose and a smoke DP trained on them."""
    d = tmp_path_factory.mktemp("pick")
    summary = collect_demonstrations(STOCK, 3, 0, d / "pick.h5", progress=False,
                                     env_kwargs={"control_mode": "pd_ee_pose"})
    est = camp.DiffusionPolicy(preset="smoke", seed=0, verbose=False).fit(d / "pick.h5")
    est.save(d / "models" / f"{STOCK}_dp")
    return d, summary, est


def _raw_env(spec: dict, **kw) -> gym.Env:
    import mani_skill.envs  # noqa: F401

    return gym.make(spec["env_id"], num_envs=1, **{**spec["env_kwargs"], **kw})


def test_stock_task_is_a_project_env():
    env = envs.make_env(STOCK, control_mode="pd_ee_pose")
    assert envs.is_stock_maniskill(STOCK) and not envs.is_stock_maniskill("MemoryT/PushT-v0")
    from gymnasium.utils.env_checker import check_env

    check_env(env, skip_render_check=True)
    a, _ = env.reset(seed=5)
    s_a = env.unwrapped.get_state()
    env.step(env.action_space.sample())
    b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)  # an episode depends on its seed only
    assert a.shape == env.observation_space.shape and a.dtype == np.float32
    assert env.spec.max_episode_steps == 100 and env.control_mode == "pd_ee_pose"
    assert env.unwrapped.privileged_info() == {}
    for k in s_a["actors"]:
        np.testing.assert_array_equal(s_a["actors"][k], env.unwrapped.get_state()["actors"][k])
    env.close()


def test_motion_planned_demos_replay_exactly(pick, tmp_path):
    d, summary, _ = pick
    assert summary.successes == 3 and summary.attempts <= 4
    meta = read_meta(d / "pick.h5")
    assert meta["env_info"]["env_id"] == STOCK
    assert meta["episodes"][0]["control_mode"] == "pd_ee_pose"
    assert meta["env_info"]["env_kwargs"]["reconfiguration_freq"] == 1
    r = replay_episode(d / "pick.h5", 2)
    assert r.exact and r.success and r.recorded_success
    # the planner's own control mode works too
    s = collect_demonstrations(STOCK, 1, 7, tmp_path / "joint.h5", progress=False)
    assert s.successes == 1 and load_dataset(tmp_path / "joint.h5")[0].actions.shape[1] == 8
    with pytest.raises(ValueError, match="open loop"):
        collect_demonstrations(STOCK, 1, 7, tmp_path / "n.h5", progress=False, action_noise=0.02)


def _record_maniskill_file(path: Path, obs_mode: str, steps: int = 4) -> None:
    """A trajectory written by ManiSkill's own RecordEpisode (nested groups in image modes)."""
    import mani_skill.envs  # noqa: F401
    from mani_skill.utils.wrappers.record import RecordEpisode

    env = gym.make(STOCK, obs_mode=obs_mode, control_mode="pd_joint_pos", sim_backend="physx_cpu",
                   render_backend="sapien_cpu", sensor_configs=dict(width=16, height=16))
    env = RecordEpisode(env, output_dir=str(path.parent), trajectory_name=path.stem,
                        save_video=False, record_reward=False, save_on_reset=False)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step(rng.uniform(-0.1, 0.1, 8).astype(np.float32))
    env.flush_trajectory()
    env.close()


@pytest.fixture(scope="module")
def rgb_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("msrgb") / "ms_rgb.h5"
    _record_maniskill_file(path, "rgb")
    return path


def test_maniskill_rgb_file_loads_by_the_rule_and_matches_the_live_env(rgb_file):
    path = rgb_file
    ep = load_dataset(path)[0]
    assert set(ep.obs) == {"state", "base_rgb"}  # agent + extra leaves; the camera by name
    assert ep.obs["base_rgb"].shape == (5, 16, 16, 3) and ep.obs["base_rgb"].dtype == np.uint8
    assert ep.obs["state"].shape == (5, 9 + 9 + 3 + 1 + 7)  # qpos, qvel, goal, grasped, tcp
    env = envs.make_env(STOCK, obs_mode="rgb", control_mode="pd_joint_pos", camera_size=16)
    live, _ = env.reset(seed=3)
    np.testing.assert_array_equal(live["state"], ep.obs["state"][0])
    np.testing.assert_array_equal(live["base_rgb"], ep.obs["base_rgb"][0])
    env.close()
    # a nested group handed to Episode names the real problem
    with pytest.raises(DatasetError, match="nested group"):
        Episode(obs={"agent": {"qpos": np.zeros((5, 9)), "qvel": np.zeros((5, 9))}},
                actions=np.zeros((4, 8)))


def test_a_file_without_observations_says_how_to_add_them(tmp_path):
    path = tmp_path / "ms_none.h5"
    _record_maniskill_file(path, "none", steps=2)
    with pytest.raises(DatasetError, match="replay_trajectory .* -o state --save-traj"):
        load_dataset(path)


def _rollout_actions(est, env, seed: int, steps: int) -> np.ndarray:
    pol = est.as_policy()
    pol.reset(seed=seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = pol.act(obs)
        out.append(a)
        obs, *_ = env.step(a)
    return np.stack(out)


def _agent_actions(agent, env, seed: int, steps: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    agent.reset(seeds=[seed])
    out = []
    for _ in range(steps):
        a = agent.get_action(obs)
        assert isinstance(a, torch.Tensor) and a.dtype == torch.float32 and a.shape[0] == 1
        out.append(a[0].numpy())
        obs, *_ = env.step(a)
    return np.stack(out)


def test_agent_on_the_raw_env_acts_as_the_evaluator_does(pick):
    """The raw batched-torch ManiSkill env with the agent gives, step for step, the actions the
    project's evaluator gives on its numpy env (same seed, same noise key)."""
    _, _, est = pick
    seed = EVAL_SEED_OFFSET + 3
    ours = _rollout_actions(est, envs.make_env(STOCK, control_mode="pd_ee_pose"), seed, 25)
    raw = _raw_env({"env_id": STOCK, "env_kwargs": est.spec_["env_kwargs"]})
    theirs = _agent_actions(ManiSkillAgent(est, raw), raw, seed, 25)
    np.testing.assert_array_equal(ours, theirs)


def test_agent_maps_rgb_sensor_data_to_the_policy_cameras(rgb_file):
    """A policy trained on ManiSkill's own rgb file reads the raw env's nested torch
    observation (sensor_data/base_camera/rgb -> base_rgb, agent + extra -> state) into the very
    parts the file holds for the same seed."""
    est = camp.DiffusionPolicy(preset="smoke", seed=0, verbose=False, finetune_steps=5,
                               warmup_steps=5).fit(rgb_file)
    assert est.spec_["image_keys"] == ["base_rgb"]
    raw = _raw_env({"env_id": STOCK, "env_kwargs": est.spec_["env_kwargs"]},
                   reconfiguration_freq=1)
    obs, _ = raw.reset(seed=3)  # the file's episode
    assert obs["sensor_data"]["base_camera"]["rgb"].dtype == torch.uint8
    agent = ManiSkillAgent(est, raw)
    parts = agent.policy_observation(obs)
    recorded = load_dataset(rgb_file)[0].obs
    for k in ("state", "base_rgb"):
        np.testing.assert_array_equal(parts[k][0], recorded[k][0])
    action = agent.get_action(obs)
    assert action.shape == (1, 8) and action.dtype == torch.float32
    raw.close()


def _docs_example() -> str:
    text = DOCS.read_text()
    m = re.search(r"<!-- example: maniskill-eval -->\s*```python\n(.*?)```", text, re.S)
    assert m, "docs/maniskill.md lost its example"
    return m.group(1)


def test_docs_example_runs_as_written(pick, tmp_path, monkeypatch, capsys):
    d, _, _ = pick
    code = _docs_example()
    assert len([line for line in code.splitlines() if line.strip()]) <= 17
    monkeypatch.chdir(d)
    exec(compile(code, str(DOCS), "exec"), {"__name__": "__main__"})
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    metrics = eval(printed)  # the example's own print of the mean metrics
    assert set(metrics) == {"success_once", "success_at_end"}
    assert all(0.0 <= v <= 1.0 for v in metrics.values())


# --- a Memory-Manip task --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def manip(tmp_path_factory):
    maniskill_tasks = pytest.importorskip("maniskill_tasks")
    task = next(t for t in maniskill_tasks.TASK_IDS if "OpenDoor" in t)
    d = tmp_path_factory.mktemp("manip")
    collect_demonstrations(task, 2, 0, d / "door.h5", progress=False)
    est = camp.CAMP(preset="smoke", seed=0, verbose=False).fit(d / "door.h5")
    rec = read_meta(d / "door.h5")["env_info"]
    return task, est, rec


def test_memory_manip_policy_on_the_raw_flat_state_env(manip):
    """A Memory-Manip policy reads its parts (proprio, state) out of the raw env's flat state
    vector (the agent takes their layout from the env) and acts as on the project's env."""
    task, est, rec = manip
    assert est.spec_["obs_keys"] == ["proprio", "state"]
    seed = EVAL_SEED_OFFSET + 1
    ours = _rollout_actions(est, envs.make_env(task), seed, 20)
    raw = _raw_env(rec)
    obs, _ = raw.reset(seed=seed)
    assert isinstance(obs, torch.Tensor) and obs.ndim == 2  # ManiSkill's flat state
    theirs = _agent_actions(ManiSkillAgent(est, raw), raw, seed, 20)
    np.testing.assert_array_equal(ours, theirs)
    raw.close()


def test_memory_manip_in_a_cpu_vector_env_keeps_one_memory_per_env(manip):
    """Two single envs in a gymnasium vector env: each row's memory restarts when its episode
    does (the vector env resets on the step after, and the agent lets that step pass)."""
    task, est, rec = manip
    limit = 12
    venv = make_cpu_vector_env(task, 2, max_episode_steps=limit, **rec["env_kwargs"])
    try:
        agent = ManiSkillAgent(est, venv)
        assert agent.next_step_autoreset
        obs, _ = venv.reset(seed=EVAL_SEED_OFFSET)
        episodes, ts = 0, []
        while episodes < 4:
            action = agent.get_action(obs)
            assert action.shape == (2, 7)
            obs, _, terminated, truncated, info = venv.step(action.cpu().numpy())
            done = terminated | truncated
            if done.any():
                assert done.all() and set(info["episode"]) >= {"success_once", "success_at_end"}
                ts.append(agent.state["t"].copy())
                episodes += int(done.sum())
            agent.reset(done)
        # each episode's memory ran exactly its own steps: it restarted after the reset step
        assert all((t == limit).all() for t in ts)
        assert agent._episodes == 4  # one noise key per started episode
    finally:
        venv.close()


def test_memory_manip_tasks_refuse_batched_envs_naming_the_fix():
    maniskill_tasks = pytest.importorskip("maniskill_tasks")
    with pytest.raises(ValueError, match="make_cpu_vector_env"):
        gym.make(maniskill_tasks.TASK_IDS[0], num_envs=2, sim_backend="physx_cpu")


def test_agent_names_a_missing_part_and_a_missing_layout(pick, manip):
    _, _, est = pick
    with pytest.raises(ValueError, match="no parts"):
        ManiSkillAgent(est).get_action({"rgb": np.zeros((1, 8, 8, 3), np.uint8)})
    _, manip_est, _ = manip
    with pytest.raises(ValueError, match="pass the env"):
        ManiSkillAgent(manip_est).get_action(np.zeros((1, 40), np.float32))


def test_gymnasium_ids_follow_the_documented_contract(tmp_path):
    env = envs.make_env("Pendulum-v1")
    obs, info = env.reset(seed=0)
    assert obs.shape == (3,) and info["is_success"] is False
    with pytest.raises(ValueError, match="no scripted expert"):
        envs.make_expert(env, "Pendulum-v1")
    with pytest.raises(ValueError, match="not a Box"):
        envs.make_env("CartPole-v1")  # a Discrete action
    with pytest.raises(ValueError, match="only observation mode"):
        envs.make_env("Pendulum-v1", obs_mode="rgb")


def test_a_policy_of_maniskill_files_is_evaluated_in_their_setup(rgb_file):
    """Trained on ManiSkill's own 16x16 rgb, pd_joint_pos file, the policy is evaluated with
    that control mode and camera size without being told."""
    from camp.evaluation import evaluate_policy

    est = camp.DiffusionPolicy(preset="smoke", seed=0, verbose=False, finetune_steps=2,
                               warmup_steps=2).fit(rgb_file)
    res = evaluate_policy(est, STOCK, episodes=1, obs_mode="rgb", progress=False,
                          max_episode_steps=3)
    assert res.config["env_kwargs"]["control_mode"] == "pd_joint_pos"
    assert res.config["env_kwargs"]["sensor_configs"]["width"] == 16
    assert res.episodes[0].steps == 3


def test_cli_collects_trains_evaluates_and_replays_push_cube(tmp_path):
    """The four commands a new user runs, on the second stock task of the issue (PushCube-v1,
    motion-planned, in pd_ee_pose): eval takes the control mode from the checkpoint and reports
    success_once and success_at_end, replay reproduces the recorded states."""
    import json

    from click.testing import CliRunner

    from cli.main import cli

    task, demos, model = "PushCube-v1", tmp_path / "push.h5", tmp_path / "model"
    run = CliRunner().invoke
    res = run(cli, ["collect", "--task", task, "--episodes", "2", "--out", str(demos),
                    "--control-mode", "pd_ee_pose", "--quiet"])
    assert res.exit_code == 0, res.output
    assert read_meta(demos)["episodes"][0]["control_mode"] == "pd_ee_pose"
    res = run(cli, ["train", "--task", task, "--demos", str(demos), "--method", "dp", "--preset",
                    "smoke", "--set", "warmup_steps=5", "--set", "finetune_steps=5",
                    "--run-dir", str(model), "--quiet"])
    assert res.exit_code == 0, res.output
    res = run(cli, ["eval", "--task", task, "--policy", str(model), "--episodes", "2",
                    "--max-steps", "4", "--ignore-terminations", "--demos", str(demos),
                    "--out", str(tmp_path / "eval.json"), "--quiet"])
    assert res.exit_code == 0, res.output
    assert "success_once" in res.output and "success_at_end" in res.output
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["config"]["env_kwargs"]["control_mode"] == "pd_ee_pose"
    assert result["config"]["env_kwargs"]["ignore_terminations"] is True
    assert [e["steps"] for e in result["episodes"]] == [4, 4]
    res = run(cli, ["replay", "--demos", str(demos), "--episode", "1"])
    assert res.exit_code == 0 and "replay exact, success True" in res.output, res.output

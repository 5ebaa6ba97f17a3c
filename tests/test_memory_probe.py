"""What the memory holds: the probes and the handover (camp.evaluation.memory_probe, camp-cli
probe / handover), on the real simulator and a tiny policy, and the Multi-Goals depth script.

The findings of these tools are quoted in the results, so what they read must be the truth: the
hidden flags they probe for are the env's own, a probe finds what a feature holds and nothing
it does not, the handover happens at the task's decision point with the expert's history in the
policy's memory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from camp import CAMP, DiffusionPolicy, envs
from camp.data import load_dataset
from camp.evaluation import memory_probe as mp
from camp.evaluation.demos import collect_demonstrations
from cli.main import cli
from project_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]
TASK = "MemoryT/MultiGoals-v0"


@pytest.fixture(scope="module")
def demos_and_model(tmp_path_factory):
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("diag")
    demos = tmp / "mg.h5"
    collect_demonstrations(TASK, 4, 0, demos, obs_mode="keypoints", progress=False)
    model = CAMP(preset="smoke", seed=0, verbose=False).fit(str(demos)).save(tmp / "camp")
    return demos, model


# --- what is hidden -----------------------------------------------------------------------------
def test_memory_targets_are_the_envs_own_flags(demos_and_model):
    demos, _ = demos_and_model
    ds = load_dataset(demos, load_env_states=True)
    ep = ds[0]
    targets = mp.memory_targets(TASK, [ep.env_states])
    done = targets["done"]
    assert done.shape == (len(ep.env_states), 3)
    # replaying the demo, the flags are what the env says it has done, step by step
    env = envs.make_env(TASK, obs_mode="keypoints")
    env.reset(seed=ep.seed)
    seen = [env.unwrapped.privileged_info()["done"].astype(float)]
    for a in ep.actions:
        env.step(a)
        seen.append(env.unwrapped.privileged_info()["done"].astype(float))
    env.close()
    np.testing.assert_array_equal(done, np.array(seen))
    assert done[-1].sum() == 3 and done[0].sum() == 0
    # the columns of env_states by hand give the same (Multi-Goals: 10 physical, then done)
    by_hand = mp.memory_targets(TASK, [ep.env_states], hidden="10:13")
    np.testing.assert_array_equal(next(iter(by_hand.values())), done)


def test_find_track_and_swap_name_their_memory():
    env = envs.make_env("MemoryT/FindTrack-v1")
    env.reset(seed=3)
    u = env.unwrapped
    u._tried[:] = [False, True, False]
    got = u.memory_targets(u.get_state()[None])
    assert list(got) == ["tried"] and got["tried"].tolist() == [[0.0, 1.0, 0.0]]
    env.close()
    env = envs.make_env("MemoryT/SwapDirect-v0")
    env.reset(seed=3)
    got = env.unwrapped.memory_targets(env.unwrapped.get_state()[None])
    np.testing.assert_allclose(got["start_cogs"].reshape(2, 2), env.unwrapped._start_cogs)
    env.close()


def test_a_task_without_memory_and_bad_columns_say_what_to_do():
    states = [np.zeros((3, 12))]
    with pytest.raises(ValueError, match="needs no memory"):
        mp.memory_targets("MemoryT/PushT-v0", states)
    with pytest.raises(ValueError, match="START:STOP"):
        mp.memory_targets(TASK, states, hidden="10-13")
    with pytest.raises(ValueError, match="no env_states"):
        mp.memory_targets(TASK, [None])


# --- probes -------------------------------------------------------------------------------------
def test_decision_windows_and_code_lookup():
    # one episode whose first flag turns on at t=2 and second at t=4; another with none
    y = np.array([[0, 0]] * 2 + [[1, 0]] * 2 + [[1, 1]] * 2 + [[0, 0]] * 3, float)
    ep_id = np.array([0] * 6 + [1] * 3)
    assert mp.decision_windows(y, ep_id).tolist() == [False, False] + [True] * 4 + [False] * 3
    # code 0 always means flags (1, 0); code 1 is never seen in training: base rate (0.75, 0)
    codes = np.array([0, 0, 2, 2, 0, 1])
    y = np.array([[1, 0], [1, 0], [0, 0], [0, 0], [1, 0], [1, 1]], float)
    train = np.array([True, True, True, True, False, False])
    assert (mp.code_lookup(codes, y, train) > 0.5).tolist() == [[True, False], [False, False]]


def test_a_probe_finds_what_a_feature_holds_and_not_what_it_lacks():
    rng = np.random.default_rng(0)
    flags = rng.integers(0, 2, size=(400, 2)).astype(float)
    train = np.arange(400) % 2 == 0
    mixed = np.concatenate([flags @ rng.normal(size=(2, 6)), rng.normal(size=(400, 4))], 1)
    per, all_right, _, _ = mp._score(mp.linear_probe(mixed, flags, train), flags[~train],
                                     "flags", None)
    assert min(per) == 1.0 and all_right == 1.0
    noise = rng.normal(size=(400, 10))
    per, _, _, _ = mp._score(mp.linear_probe(noise, flags, train), flags[~train], "flags", None)
    assert max(per) < 0.65  # chance is 0.5
    values = rng.normal(size=(400, 1))
    r2, _, _, _ = mp._score(mp.linear_probe(np.c_[values, noise], values, train),
                            values[~train], "values", None)
    assert r2[0] > 0.999


def test_accuracy_over_the_episode_is_scored_in_equal_parts_of_each_episode():
    # two episodes of 20 and 10 steps: each splits into 10 parts of 2 and of 1 steps
    episode = np.array([0] * 20 + [1] * 10)
    part = mp.episode_part(episode)
    assert part[:20].tolist() == [k // 2 for k in range(20)]
    assert part[20:].tolist() == list(range(10))
    truth = np.zeros((30, 2))
    pred = truth.copy()
    pred[part >= 5, 0] = 1.0  # every flag right in the first half of each episode, none after
    _, all_right, _, over = mp._score(pred, truth, "flags", None, part)
    assert over == [1.0] * 5 + [0.0] * 5 and all_right == 0.5
    assert mp._score(pred, truth, "values", None, part)[3] is None


def test_probe_memory_reports_the_trained_memory(demos_and_model):
    demos, model = demos_and_model
    ds = load_dataset(demos, load_env_states=True)
    est = CAMP.load(model)
    targets = mp.memory_targets(TASK, [ep.env_states for ep in ds],
                                lengths=[len(ep.actions) for ep in ds])
    report = mp.probe_memory(est, list(ds), targets, model_name="m")
    n = sum(len(ep.actions) for ep in ds)
    # env_states hold T + 1 rows, the memory T: the probe pairs a step with the state before it
    assert report.steps == n and report.episodes == 4
    feats = {r.features for r in report.rows}
    assert feats == {"lstm h_t", "code m_t", "observation", "code m_t + observation",
                     "code index (lookup)"}
    for r in report.rows:
        assert r.kind == "flags" and len(r.per_dim) == 3
        assert all(0.0 <= v <= 1.0 for v in r.per_dim)
        assert len(r.over_episode) == mp.EPISODE_PARTS
        assert all(0.0 <= v <= 1.0 for v in r.over_episode)
    assert np.isfinite(report.rec_loss) and report.rec_loss > 0
    assert report.num_codes == est.config_["codebook_size"]
    assert 1.0 <= report.perplexity <= report.codes_used <= report.num_codes
    assert len(report.code_counts) == report.num_codes and sum(report.code_counts) == n
    assert sum(c > 0 for c in report.code_counts) == report.codes_used
    # L_rec as the training measured it on the same demos (its last value, and at the end of
    # the warm-up, read from the run's history)
    summary = est.history_["summary"]
    assert report.rec_loss == pytest.approx(summary["rec_loss_after_training"], rel=1e-3)
    assert report.rec_loss_before_finetune == summary["rec_loss_before_finetune"]
    # the recalled past in pixels: at least the basis floor, at most a wild guess over the field
    r = report.recall
    assert 0.0 < r["basis"] <= r["model"] < 512.0 and 0.0 < r["early"] < 512.0
    json.dumps(report.to_dict())


def test_recall_errors_are_in_action_units_and_floor_at_the_basis():
    from camp.nn.memory import TrajectoryBasis, past_windows

    rng = np.random.default_rng(0)
    actions = torch.as_tensor(np.cumsum(rng.normal(0, 0.05, (60, 2)), 0), dtype=torch.float32)
    scale = torch.tensor([0.5, 0.25])
    exact = lambda basis: basis.coefficients(past_windows(actions, 60))  # noqa: E731
    dct = TrajectoryBasis("dct", 60, 8, 1.0)
    errs = mp.recall_errors(dct, exact(dct), actions, scale)
    torch.testing.assert_close(errs["model"], errs["basis"])  # exact coefficients: the floor
    assert len(errs["model"]) == 60 * 59 // 2  # the real (not padded) slots of every window
    assert float(errs["basis"].mean()) > 0  # 8 of 60 coefficients lose detail
    raw = TrajectoryBasis("raw", 60, 0, 1.0)
    assert float(mp.recall_errors(raw, exact(raw), actions, scale)["basis"].max()) < 1e-10
    # a readout off by 0.1 in normalized units on dim 0 is off by 0.1 / 0.5 there
    off = exact(raw) + torch.tensor([0.1, 0.0])
    torch.testing.assert_close(mp.recall_errors(raw, off, actions, scale)["model"],
                               torch.full((60 * 59 // 2,), 0.04))


def test_a_memoryless_model_has_nothing_to_probe(demos_and_model, tmp_path):
    demos, _ = demos_and_model
    dp = DiffusionPolicy(preset="smoke", seed=0, verbose=False).fit(str(demos))
    with pytest.raises(ValueError, match="no memory to probe"):
        mp.trace_memory(dp, list(load_dataset(demos)))


# --- handover -----------------------------------------------------------------------------------
def test_handover_point_and_teacher_forced_state(demos_and_model):
    demos, model = demos_and_model
    est = CAMP.load(model)
    env = envs.make_env(TASK, obs_mode="keypoints")
    ep = load_dataset(demos)[0]
    t_done = mp.handover_step(env, ep, 2)
    assert t_done is not None and t_done < len(ep.actions)
    env.reset(seed=ep.seed)
    for a in ep.actions[:t_done]:
        env.step(a)
    assert int(env.unwrapped.privileged_info()["done"].sum()) == 2  # the second region just done
    env.reset(seed=ep.seed)
    for a in ep.actions[:t_done - 1]:
        env.step(a)
    assert int(env.unwrapped.privileged_info()["done"].sum()) == 1
    assert mp.handover_step(env, ep, 3) is None  # the third is done at the last step: no choice
    env.close()
    # the state holds the expert's prefix in memory and plans afresh
    state = mp.teacher_forced_state(est, ep, t_done, seed=ep.seed)
    assert state["t"][0] == t_done and state["queue_len"][0] == 0
    assert state["noise_key"][0] == ep.seed
    assert np.abs(state["h"]).sum() > 0


def test_handover_outcomes_count_every_demo(demos_and_model):
    demos, model = demos_and_model
    eps = list(load_dataset(demos))
    out = mp.handover(CAMP.load(model), TASK, eps, budget=15)
    assert sum(out.values()) == len(eps)
    assert set(out) <= {"success", "time-out", "repeated_goal", "no handover point", "truncated"}
    with pytest.raises(ValueError, match="--after"):
        mp.handover(CAMP.load(model), "MemoryT/SwapDirect-v0", eps)
    with pytest.raises(ValueError, match="no moment to hand over"):
        mp.handover(CAMP.load(model), "MemoryT/SwapDirect-v0", eps, after=1)


# --- the command line ---------------------------------------------------------------------------
def test_cli_probe_and_handover(demos_and_model, tmp_path):
    demos, model = demos_and_model
    out = tmp_path / "probe.json"
    res = CliRunner().invoke(cli, ["probe", "--policy", str(model), "--demos", str(demos),
                                   "--rollouts", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "done (flags" in res.output and "codebook: perplexity" in res.output
    report = json.loads(out.read_text())
    assert "lstm h_t" in res.output and report["episodes"] == 4
    # the h_t probe scored on the policy's own episode, step by step
    assert "closed-loop episodes" in res.output and report["rollout"]["episodes"] == 1
    assert len(report["rollout"]["targets"]["done"]["per_dim"]) == 3
    res = CliRunner().invoke(cli, ["handover", "--policy", str(model), "--episodes", "2",
                                   "--budget", "10"])
    assert res.exit_code == 0, res.output
    assert "the second region just done" in res.output and "2 handovers" in res.output
    res = CliRunner().invoke(cli, ["probe", "--policy", str(model), "--demos", str(demos),
                                   "--task", "MemoryT/PushT-v0"])
    assert res.exit_code != 0 and "needs no memory" in res.output


def test_cli_draws_a_probe_and_compares_reports(demos_and_model, tmp_path):
    from PIL import Image

    demos, model = demos_and_model
    out, plot = tmp_path / "probe.json", tmp_path / "probe.png"
    res = CliRunner().invoke(cli, ["probe", "--policy", str(model), "--demos", str(demos),
                                   "--out", str(out), "--plot", str(plot)])
    assert res.exit_code == 0, res.output
    assert Image.open(plot).size[0] > 600
    other = tmp_path / "other.json"
    report = json.loads(out.read_text())
    # a memory without VQ: no codebook, no warm-up record; it must still draw
    report.update(code_counts=None, perplexity=None, codes_used=None, num_codes=None,
                  rec_loss_before_finetune=None)
    other.write_text(json.dumps(report))
    fig = tmp_path / "compare.png"
    res = CliRunner().invoke(cli, ["probe-compare", f"camp={out}", f"camp={out}",
                                   f"novq={other}", "--out", str(fig)])
    assert res.exit_code == 0, res.output
    width, height = Image.open(fig).size
    assert height > width > 600  # three panels, one above another
    from camp.evaluation.probe_figures import load_reports
    grouped = load_reports([("camp", out), ("camp", out), ("novq", other)])
    assert [len(v) for v in grouped.values()] == [2, 1]
    res = CliRunner().invoke(cli, ["probe-compare", str(out), "--out", str(fig)])
    assert res.exit_code != 0 and "LABEL=REPORT.json" in res.output
    (tmp_path / "eval.json").write_text(json.dumps({"success_rate": 0.5}))
    res = CliRunner().invoke(cli, ["probe-compare", f"x={tmp_path / 'eval.json'}", "--out",
                                   str(fig)])
    assert res.exit_code != 0 and "not a probe report" in res.output


# --- the Multi-Goals depth script ---------------------------------------------------------------
def test_demo_depths_are_inside_the_regions(demos_and_model):
    """The settling expert leaves every region it finished well inside the 30 px line."""
    demos, _ = demos_and_model
    depth = load_script("multigoals_depth")
    d = depth.demo_depths(str(demos), 4)
    assert len(d) == 8  # two regions left behind per episode
    assert np.all(d < depth.DONE_RADIUS) and np.median(d) < 15


def test_depth_script_runs_end_to_end(demos_and_model):
    demos, model = demos_and_model
    args = ["--demos", str(demos), "--demo-episodes", "2", "--model", str(model), "--episodes",
            "1", "--max-steps", "30"]
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "multigoals_depth.py"), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "policy (1 episodes)" in out.stdout, out.stdout

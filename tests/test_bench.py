"""The bench pipeline: one tiny real run, then a resumed run that redoes nothing."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from camp.evaluation import difference_interval
from camp.evaluation.bench import BenchConfig, markdown_table, plot_summary, run_bench


def test_bench_runs_and_resumes_without_redoing_steps(tmp_path, capsys):
    cfg = BenchConfig(suite="memory-t", preset="smoke", out=tmp_path, tasks=["MemoryT/MultiGoals-v0"],
                      methods=["dp"], n_demos=2, eval_episodes=1, train_seeds=[0],
                      obs_mode="keypoints", overrides={"lr": 0.002})
    summary = run_bench(cfg, progress=False)
    row = summary["tasks"]["MemoryT/MultiGoals-v0"]["dp"]
    assert row["n_demos"] == 2 and row["train_seeds"] == [0]
    evaluation = json.loads((tmp_path / "evals" / "MemoryT_MultiGoals-v0__dp__2__s0.json").read_text())
    assert row["success_rate"] == evaluation["n_success"] / evaluation["n_episodes"]
    assert evaluation["n_success"] == sum(e["success"] for e in evaluation["episodes"])
    assert row["paper"] == 56.0
    assert summary["command"].startswith("camp-cli bench --suite memory-t --preset smoke")
    assert "--obs-mode keypoints --set lr=0.002" in summary["command"]
    assert (tmp_path / "demos" / "MemoryT_MultiGoals-v0__keypoints__2.h5").exists()
    model_cfg = json.loads((tmp_path / "models" / "MemoryT_MultiGoals-v0__dp__2__s0"
                            / "config.json").read_text())
    assert model_cfg["config"]["lr"] == 0.002
    written = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()
               and p.name not in ("summary.json", "summary.md", "summary.png",
                                  "training_curves.png")}
    capsys.readouterr()
    run_bench(cfg, progress=False)
    log = capsys.readouterr().out
    assert "demonstrations exist" in log and "trained model exists" in log and "evaluation exists" in log
    assert all(p.stat().st_mtime_ns == t for p, t in written.items())
    assert (tmp_path / "summary.png").stat().st_size > 0
    assert (tmp_path / "training_curves.png").stat().st_size > 0
    assert json.loads((tmp_path / "summary.json").read_text()) == summary

    # the table of what is done so far: seeds and tasks not run are left out, nothing is run
    partial = dataclasses.replace(cfg, tasks=["MemoryT/MultiGoals-v0", "MemoryT/PushT-v0"],
                                  train_seeds=[0, 1], table_only=True)
    summary = run_bench(partial, progress=False)
    assert summary["tasks"]["MemoryT/MultiGoals-v0"]["dp"]["train_seeds"] == [0]
    assert summary["tasks"]["MemoryT/PushT-v0"] == {}
    assert not (tmp_path / "models" / "MemoryT_MultiGoals-v0__dp__2__s1").exists()
    assert not list((tmp_path / "demos").glob("MemoryT_PushT*"))
    assert "--table-only" not in summary["command"]  # the command reproduces the whole table
    assert "| MemoryT/MultiGoals-v0 | " in (tmp_path / "summary.md").read_text()
    with pytest.raises(ValueError, match="without --table-only"):
        run_bench(dataclasses.replace(partial, methods=["camp"]), progress=False)

    # resuming the folder with another setting would mix models: refused, nothing touched
    with pytest.raises(ValueError, match=r"another setting \(lr=0.002 there, 0.001 here\).*new --out"):
        run_bench(dataclasses.replace(cfg, overrides={"lr": 0.001}), progress=False)
    assert all(p.stat().st_mtime_ns == t for p, t in written.items())

    # a model saved before `prediction_type` existed was trained with the noise target: it
    # counts as that setting, not as whatever the preset says today
    model_json = tmp_path / "models" / "MemoryT_MultiGoals-v0__dp__2__s0" / "config.json"
    old = json.loads(model_json.read_text())
    del old["config"]["prediction_type"]
    model_json.write_text(json.dumps(old))
    with pytest.raises(ValueError, match=r"prediction_type='epsilon' there, 'sample' here"):
        run_bench(dataclasses.replace(cfg, overrides={"lr": 0.002, "prediction_type": "sample"}),
                  progress=False)
    run_bench(cfg, progress=False)
    assert "trained model exists" in capsys.readouterr().out


def test_markdown_table_puts_paper_numbers_beside_ours():
    summary = {"tasks": {"MemoryT/PushT-v0": {
        "camp": {"success_rate": 0.9, "ci95": [0.79, 0.96], "paper": 98.0},
        "dp": {"success_rate": 0.5, "ci95": [0.36, 0.64], "paper": 94.0}}}}
    table = markdown_table(summary, ["camp", "dp"])
    assert "| MemoryT/PushT-v0 | 90 [79, 96] | 98 | 50 [36, 64] | 94 | - |" in table
    summary["tasks"]["MemoryT/PushT-v0"]["camp"]["train_seeds"] = [0, 1]
    summary["tasks"]["MemoryT/PushT-v0"]["dp"]["train_seeds"] = [0, 1]
    assert markdown_table(summary, ["camp", "dp"]).rstrip().endswith("| 94 | 0, 1 | - | - |")
    summary["tasks"]["MemoryT/PushT-v0"]["dp"]["train_seeds"] = [0]
    assert markdown_table(summary, ["camp", "dp"]).rstrip().endswith(
        "| 94 | camp: 0, 1; dp: 0 | - | - |")
    # how far the episodes got, beside the success rate
    summary["tasks"]["MemoryT/PushT-v0"]["camp"]["progress"] = {
        "coverage_max": 0.934, "success_coverage_0.9": 0.7, "near_wall_final": 0.1}
    assert ("| max coverage 0.93, coverage > 0.9 70%, ends at a wall 10% | - |"
            in markdown_table(summary, ["camp", "dp"]))
    # a task with no result of a method yet still shows the paper's number for it
    summary["tasks"]["MemoryManip/FindSoda-v1"] = {
        "dp": {"success_rate": 0.62, "ci95": [0.48, 0.74], "paper": 48.0, "train_seeds": [0]}}
    assert ("| MemoryManip/FindSoda-v1 | - | 62 | 62 [48, 74] | 48 | 0 |"
            in markdown_table(summary, ["camp", "dp"]))


def test_summary_plot_draws_a_perfect_row(tmp_path):
    # a 100% model whose stored interval misses 1 by rounding (as files written before the
    # Wilson bounds were exact have it) and a 0% one: the plot used to fail on the negative error
    summary = {"tasks": {"MemoryManip/FindSoda-v1": {
        "camp": {"success_rate": 1.0, "ci95": [0.9286, 0.9999999999999999], "paper": 62.0},
        "dp": {"success_rate": 0.0, "ci95": [1e-17, 0.0713], "paper": 48.0}}}}
    path = plot_summary(summary, ["camp", "dp"], tmp_path / "summary.png")
    assert path.stat().st_size > 1000


def test_evaluation_records_how_far_each_episode_got():
    """A scripted policy that pushes the T onto the goal (the expert) is a success with coverage
    above 0.95; one that does nothing ends at its start coverage, and both say so."""
    import pusht_tasks
    from camp.evaluation import evaluate_policy

    class Expert:
        def reset(self, seed=None):
            self.env = pusht_tasks.make_env("MemoryT/PushT-v0")
            self.expert = pusht_tasks.make_expert(self.env)
            self.obs, info = self.env.reset(seed=seed)
            self.expert.reset(seed=seed)
            self.info = info

        def act(self, obs):
            # the evaluation's env and this one start from the same seed and get the same actions
            a = self.expert.act(self.obs, self.info)
            self.obs, _, _, _, self.info = self.env.step(a)
            return a

    class Idle:
        def reset(self):
            pass

        def act(self, obs):
            return np.asarray(obs[:2], dtype=np.float32)  # the pusher where it is

    good = evaluate_policy(Expert(), "MemoryT/PushT-v0", episodes=2, progress=False).to_dict()
    assert good["n_success"] == 2 and good["success_rate"] == 1.0
    assert good["progress"]["coverage_max"] > 0.95
    assert good["progress"]["success_coverage_0.9"] == 1.0
    for ep in good["episodes"]:
        assert ep["progress"]["coverage_final"] > 0.95 and len(ep["progress"]["final_block_poses"]) == 1
    idle = evaluate_policy(Idle(), "MemoryT/PushT-v0", episodes=2, progress=False,
                           max_episode_steps=20).to_dict()
    assert idle["n_success"] == 0 and idle["success_rate"] == 0.0
    for ep in idle["episodes"]:
        assert not ep["success"] and ep["steps"] == 20
        assert ep["progress"]["coverage_max"] == ep["progress"]["coverage_final"] < 0.95


def test_noise_injected_setting_gets_its_own_files(tmp_path):
    cfg = BenchConfig(suite="memory-t", preset="smoke", out=tmp_path, tasks=["MemoryT/MultiGoals-v0"],
                      methods=["dp"], n_demos=2, eval_episodes=1, train_seeds=[0],
                      obs_mode="keypoints", action_noise=0.02)
    summary = run_bench(cfg, progress=False)
    name = "MemoryT_MultiGoals-v0__dp__2__noise0.02__s0"
    assert (tmp_path / "demos" / "MemoryT_MultiGoals-v0__keypoints__2__noise0.02.h5").exists()
    assert (tmp_path / "models" / name / "config.json").exists()
    evaluation = json.loads((tmp_path / "evals" / f"{name}.json").read_text())
    assert evaluation["config"]["action_noise"] == 0.02
    assert summary["tasks"]["MemoryT/MultiGoals-v0"]["dp"]["train_seeds"] == [0]
    assert "--action-noise 0.02" in summary["command"] and summary["action_noise"] == 0.02


def test_memory_manip_suite_runs_on_state_observations(tmp_path):
    """The memory-manip suite: ManiSkill demos, training and evaluation end to end, on the state
    observation by default (the presets' keypoints are Memory-T-Bench's), beside Table 2's numbers."""
    pytest.importorskip("maniskill_tasks")
    from camp.evaluation.bench import SUITES

    import maniskill_tasks

    assert SUITES["memory-manip"] == list(maniskill_tasks.TASK_IDS)
    task = "MemoryManip/OpenDoor-v1"
    cfg = BenchConfig(suite="memory-manip", preset="smoke", out=tmp_path, tasks=[task], methods=["dp"],
                      n_demos=2, eval_episodes=1, train_seeds=[0], n_videos=0)
    summary = run_bench(cfg, progress=False)
    row = summary["tasks"][task]["dp"]
    assert row["paper"] == 54.0 and row["eval_episodes_per_seed"] == 1 and 0 <= row["success_rate"] <= 1
    assert summary["obs_mode"] == "state"
    assert summary["command"].startswith("camp-cli bench --suite memory-manip --preset smoke")
    assert summary["command"].endswith("--videos 0") and not (tmp_path / "videos").exists()
    assert (tmp_path / "demos" / "MemoryManip_OpenDoor-v1__state__2.h5").exists()
    evaluation = json.loads((tmp_path / "evals" / "MemoryManip_OpenDoor-v1__dp__2__s0.json").read_text())
    assert evaluation["n_episodes"] == 1
    assert "| MemoryManip/OpenDoor-v1 | " in (tmp_path / "summary.md").read_text()


def test_jobs_runs_local_workers_and_writes_the_table(tmp_path):
    """`--jobs 2` starts two workers (--shard 0/2, 1/2) on one run folder: each runs its own
    (method, seed) jobs, their demonstrations land whole, and the table gathers what both
    wrote."""
    from click.testing import CliRunner

    from cli.main import cli

    res = CliRunner().invoke(cli, ["bench", "--preset", "smoke", "--out", str(tmp_path), "--task",
                                   "MemoryT/MultiGoals-v0", "--method", "dp", "--demos", "2",
                                   "--episodes", "1", "--train-seed", "0", "--train-seed", "1",
                                   "--obs-mode", "keypoints", "--videos", "0", "--set",
                                   "finetune_steps=10", "--set", "warmup_steps=10", "--jobs", "2",
                                   "--quiet"])
    assert res.exit_code == 0, res.output
    assert "| MemoryT/MultiGoals-v0 | " in res.output  # the table, from both workers' results
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["tasks"]["MemoryT/MultiGoals-v0"]["dp"]["train_seeds"] == [0, 1]
    logs = [(tmp_path / f"worker{i}.log").read_text() for i in (0, 1)]
    assert "__s0: training" in logs[0] and "__s1: training" in logs[1]
    assert "--workers 1" not in summary["command"]
    assert sorted(p.name for p in (tmp_path / "demos").iterdir()) == [
        "MemoryT_MultiGoals-v0__keypoints__2.h5", "MemoryT_MultiGoals-v0__keypoints__2.json"]
    with pytest.raises(ValueError, match="worker index"):
        run_bench(BenchConfig(suite="memory-t", preset="smoke", out=tmp_path, shard=(2, 2)),
                  progress=False)


# --- the paper's analyses as suites ----------------------------------------------------------------
def test_analysis_suites_plan_the_papers_grids(tmp_path):
    from camp.evaluation.bench import ABLATION_METHODS, plan

    grid = plan(BenchConfig(suite="ablations", preset="cpu", out=tmp_path))
    assert {g[1] for g in grid} == {"MemoryT/MultiGoals-v0"} and {g[0] for g in grid} == {320}
    assert [g[2] for g in grid[::2]] == ABLATION_METHODS and {g[3] for g in grid} == {0, 1}
    assert set(ABLATION_METHODS) == {"camp", "dp", "camp-raw", "camp-dft", "camp-novq",
                                     "camp-joint", "camp-freeze", "camp-finetune"}
    grid = plan(BenchConfig(suite="data-scaling", preset="cpu", out=tmp_path))
    assert sorted({g[0] for g in grid}) == [80, 160, 240, 320] and len(grid) == 4 * 2 * 2
    # the command's options win over the suite's
    grid = plan(BenchConfig(suite="data-scaling", preset="cpu", out=tmp_path, methods=["dp"],
                            demo_counts=[5, 9], train_seeds=[3]))
    assert grid == [(5, "MemoryT/MultiGoals-v0", "dp", 3), (9, "MemoryT/MultiGoals-v0", "dp", 3)]
    # the memory-t bench keeps camp and dp on every task
    assert {g[2] for g in plan(BenchConfig(suite="memory-t", preset="cpu", out=tmp_path))} == \
        {"camp", "dp"}


def _fake_eval(path, n_success, n_episodes, failures):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"success_rate": n_success / n_episodes, "n_success": n_success,
                                "n_episodes": n_episodes, "failures": failures,
                                "progress": {"goals_done_final": 2.5}}))


def test_ablation_table_rows_per_switch_with_failure_kinds(tmp_path):
    from camp.evaluation.bench import summarize

    for seed, (k, fails) in enumerate([(40, {"repeated_goal": 3}), (30, {})]):
        _fake_eval(tmp_path / "evals" / f"MemoryT_MultiGoals-v0__camp-novq__320__s{seed}.json",
                   k, 50, fails)
    # the reconstruction loss the trainings recorded, before and after finetuning
    for seed, (before, after) in enumerate([(0.3, 1.5), (0.5, 1.3)]):
        folder = tmp_path / "models" / f"MemoryT_MultiGoals-v0__camp-novq__320__s{seed}"
        folder.mkdir(parents=True)
        (folder / "history.json").write_text(json.dumps(
            {"summary": {"rec_loss_before_finetune": before, "rec_loss_after_training": after}}))
    cfg = BenchConfig(suite="ablations", preset="cpu", out=tmp_path)
    summarize(tmp_path, ["MemoryT/MultiGoals-v0"], ["camp", "camp-novq"], [0, 1], 320, cfg)
    table = (tmp_path / "summary.md").read_text()
    # pooled 70 of 100; 3 memory failures and 27 episodes that ran out of steps
    assert ("| camp-novq | 70 [60, 78] | 60 | s0 80, s1 60 | time-out 27, repeated_goal 3 of 100 "
            "| goals 2.5/3 | 0.40 -> 1.40 |") in table
    assert "| camp | - | 94 | - | - | - | - |" in table


def test_ablation_table_reads_the_losses_an_evaluation_carries(tmp_path):
    """Evaluations copied into another folder without their models keep the L_rec column; a
    joint-schedule model has no warm-up to report."""
    from camp.evaluation.bench import summarize

    for method, rec in [("camp-freeze", {"before": 4.9, "after": 4.9}), ("camp-joint", {"after": 60.3})]:
        path = tmp_path / "evals" / f"MemoryT_MultiGoals-v0__{method}__320__s0.json"
        _fake_eval(path, 10, 50, {})
        r = json.loads(path.read_text())
        r["config"] = {"rec_loss": rec}
        path.write_text(json.dumps(r))
    cfg = BenchConfig(suite="ablations", preset="cpu", out=tmp_path)
    summarize(tmp_path, ["MemoryT/MultiGoals-v0"], ["camp-freeze", "camp-joint"], [0], 320, cfg)
    table = (tmp_path / "summary.md").read_text()
    assert "| goals 2.5/3 | 4.90 -> 4.90 |" in table
    assert "| goals 2.5/3 | none (no warm-up) -> 60.30 |" in table


def test_data_scaling_run_writes_the_curve_and_resumes(tmp_path, capsys):
    cfg = BenchConfig(suite="data-scaling", preset="smoke", out=tmp_path, methods=["dp"],
                      demo_counts=[2, 3], train_seeds=[0], eval_episodes=1, n_videos=0,
                      workers=1)
    summary = run_bench(cfg, progress=False)
    pts = summary["scaling"]["MemoryT/MultiGoals-v0"]["dp"]
    assert [p["n_demos"] for p in pts] == [2, 3]
    for p in pts:
        ev = json.loads((tmp_path / "evals" / f"MemoryT_MultiGoals-v0__dp__{p['n_demos']}__s0.json")
                        .read_text())
        assert p["success_rate"] == ev["n_success"] / ev["n_episodes"]
    assert summary["paper"]["camp"] == {"80": 42.0, "320": 94.0}
    assert "--demos 2 --demos 3" in summary["command"]
    assert (tmp_path / "data_scaling.png").stat().st_size > 0
    table = (tmp_path / "summary.md").read_text()
    assert "| 2 | " in table and "| 3 | " in table and "(1 seeds)" in table
    capsys.readouterr()
    run_bench(cfg, progress=False)
    log = capsys.readouterr().out
    assert log.count("evaluation exists") == 2 and "training" not in log


def _collect_counted(demos, calls, started=None):
    """Collect 2 real Push-T demonstrations into ``demos`` by way of ``_collect_once``,
    appending this process's pid to ``calls`` for each collection it runs itself."""
    import os

    from camp.evaluation import bench
    from camp.evaluation.demos import collect_demonstrations

    def collect(path):
        with open(calls, "a") as f:
            f.write(f"{os.getpid()}\n")
        if started is not None:
            started.set()
        collect_demonstrations("MemoryT/PushT-v0", 2, 0, path, obs_mode="keypoints",
                               progress=False)

    bench._collect_once(demos, collect, "test", poll_s=0.05)


def test_workers_of_one_machine_collect_shared_demos_once(tmp_path):
    """Two workers needing the same demonstrations: one collects, the other waits for its file
    (they used to collect the same file twice). A marker left by a dead worker or written by
    another machine does not make a worker wait."""
    import multiprocessing as mp
    import os
    import socket

    from camp.data import load_dataset

    ctx = mp.get_context("fork")
    demos, calls = tmp_path / "demos" / "d.h5", tmp_path / "calls.txt"
    started = ctx.Event()
    first = ctx.Process(target=_collect_counted, args=(demos, calls, started))
    first.start()
    assert started.wait(60)
    second = ctx.Process(target=_collect_counted, args=(demos, calls))
    second.start()
    for p in (first, second):
        p.join(120)
        assert p.exitcode == 0
    assert calls.read_text().split() == [str(first.pid)]
    assert len(load_dataset(demos)) == 2
    assert not demos.with_name(".d.collecting").exists()
    # a dead worker's marker, then another machine's: this process collects
    dead = ctx.Process(target=os.getpid)
    dead.start()
    dead.join()
    for owner in (f"{socket.gethostname()}:{dead.pid}", "elsewhere:1"):
        for p in demos.parent.iterdir():
            p.unlink()
        demos.with_name(".d.collecting").write_text(owner)
        _collect_counted(demos, calls)
        assert calls.read_text().split()[-1] == str(os.getpid())
        assert len(load_dataset(demos)) == 2


def test_table_says_per_task_leads_with_difference_intervals_and_the_averages(tmp_path):
    from camp.evaluation.bench import summarize

    counts = {"MemoryManip/FindSoda-v1": (45, 25), "MemoryManip/OpenDoor-v1": (20, 30),
              "MemoryManip/StackLego-v1": (36, 34)}
    for task, (k_camp, k_dp) in counts.items():
        tag = task.replace("/", "_")
        _fake_eval(tmp_path / "evals" / f"{tag}__camp__320__s0.json", k_camp, 50, {})
        _fake_eval(tmp_path / "evals" / f"{tag}__dp__320__s0.json", k_dp, 50, {})
    # a task only one of the two has run is left out of the comparison
    _fake_eval(tmp_path / "evals" / "MemoryManip_BlockSwap-v1__camp__320__s0.json", 5, 50, {})
    cfg = BenchConfig(suite="memory-manip", preset="cpu", out=tmp_path)
    summary = summarize(tmp_path, list(counts) + ["MemoryManip/BlockSwap-v1"], ["camp", "dp"],
                        [0], 320, cfg)
    cmp = summary["comparison"]
    assert set(cmp["tasks"]) == set(counts) and cmp["n_tasks"] == 3
    soda = cmp["tasks"]["MemoryManip/FindSoda-v1"]
    assert soda["difference"] == pytest.approx(0.4) and soda["decided"] == "ahead"
    assert soda["ci95"] == pytest.approx(list(difference_interval(45, 50, 25, 50)))
    assert cmp["tasks"]["MemoryManip/OpenDoor-v1"]["decided"] == "behind"
    assert cmp["tasks"]["MemoryManip/StackLego-v1"]["decided"] == "open"
    assert (cmp["a_ahead"], cmp["a_ahead_decided"], cmp["b_ahead_decided"]) == (2, 1, 1)
    assert cmp["mean_a"] == pytest.approx((90 + 40 + 72) / 300)
    assert cmp["mean_b"] == pytest.approx((50 + 60 + 68) / 300)
    # the paper over the same three tasks: 62/48, 50/54, 72/54
    assert cmp["paper_mean_a"] == pytest.approx((62 + 50 + 72) / 300)
    assert cmp["paper_a_ahead"] == 2
    table = (tmp_path / "summary.md").read_text()
    assert "| MemoryManip/FindSoda-v1 | +40 [+22, +55] | camp ahead | +14 |" in table
    assert "| MemoryManip/OpenDoor-v1 | -20 [-38, -0] | dp ahead | -4 |" in table
    assert ("camp is ahead of dp on 2 of 3 tasks (1 with an interval above 0, 1 below); "
            "averages camp 67.3, dp 59.3 (+8.0); the paper on the same tasks: ahead on 2 of 3, "
            "61.3 against 52.0 (+9.3).") in table
    assert json.loads((tmp_path / "summary.json").read_text())["comparison"]["n_tasks"] == 3


def test_a_camp_evaluation_records_its_models_reconstruction_losses(tmp_path):
    cfg = BenchConfig(suite="ablations", preset="smoke", out=tmp_path, tasks=["MemoryT/MultiGoals-v0"],
                      methods=["camp"], n_demos=2, eval_episodes=1, train_seeds=[0],
                      obs_mode="keypoints", workers=1, n_videos=0)
    summary = run_bench(cfg, progress=False)
    evaluation = json.loads((tmp_path / "evals" / "MemoryT_MultiGoals-v0__camp__2__s0.json").read_text())
    history = json.loads((tmp_path / "models" / "MemoryT_MultiGoals-v0__camp__2__s0"
                          / "history.json").read_text())["summary"]
    assert evaluation["config"]["rec_loss"] == {"before": history["rec_loss_before_finetune"],
                                                "after": history["rec_loss_after_training"]}
    assert summary["tasks"]["MemoryT/MultiGoals-v0"]["camp"]["rec_loss"] == evaluation["config"]["rec_loss"]


def test_ablation_claims_compare_each_switch_with_camp_on_shared_seeds(tmp_path):
    """A switch is judged against full CAMP on the training seeds both ran (CAMP's third seed
    is left out), and the verdict weighs the interval against 0 and against the paper's gap."""
    from camp.evaluation.bench import summarize

    counts = {"camp": [23, 21, 5], "camp-freeze": [9, 5], "camp-raw": [25, 18],
              "camp-dft": [20, 11], "camp-novq": [45, 40]}
    for method, per_seed in counts.items():
        for seed, k in enumerate(per_seed):
            _fake_eval(tmp_path / "evals" / f"MemoryT_MultiGoals-v0__{method}__320__s{seed}.json",
                       k, 50, {})
    cfg = BenchConfig(suite="ablations", preset="cpu", out=tmp_path)
    summary = summarize(tmp_path, ["MemoryT/MultiGoals-v0"], list(counts), [0, 1, 2], 320, cfg)
    claims = summary["claims"]["tasks"]["MemoryT/MultiGoals-v0"]
    freeze = claims["camp-freeze"]
    assert freeze["seeds"] == [0, 1] and freeze["reference_success"] == [44, 100]
    assert freeze["ci95"] == pytest.approx(list(difference_interval(14, 100, 44, 100)))
    assert freeze["paper_difference"] == pytest.approx(-0.14)
    # below CAMP beyond the interval, as the paper has it
    assert freeze["verdict"] == "reproduced"
    # holds 0 and excludes the paper's -28
    assert claims["camp-raw"]["verdict"] == "not reproduced"
    # -13 [-26, 0]: holds 0 at its edge and excludes the paper's -30
    assert claims["camp-dft"]["verdict"] == "not reproduced"
    # above CAMP beyond the interval, where the paper has it 34 below
    assert claims["camp-novq"]["verdict"] == "reversed"
    table = (tmp_path / "summary.md").read_text()
    assert "| camp-freeze | -30 [-41, -18] (14/100 against 44/100) | 0, 1 | -14 | reproduced |" in table
    assert json.loads((tmp_path / "summary.json").read_text())["claims"]["reference"] == "camp"


def test_ablation_claim_is_inconclusive_when_the_interval_holds_zero_and_the_papers_gap(tmp_path):
    from camp.evaluation.bench import summarize

    # 10 episodes each: 2 against 5 is -30 points with an interval that holds 0 and -48
    for method, k in [("camp", 5), ("camp-finetune", 2)]:
        _fake_eval(tmp_path / "evals" / f"MemoryT_MultiGoals-v0__{method}__320__s0.json", k, 10, {})
    cfg = BenchConfig(suite="ablations", preset="cpu", out=tmp_path)
    summary = summarize(tmp_path, ["MemoryT/MultiGoals-v0"], ["camp", "camp-finetune"], [0], 320, cfg)
    finetune = summary["claims"]["tasks"]["MemoryT/MultiGoals-v0"]["camp-finetune"]
    lo, hi = finetune["ci95"]
    assert lo < -0.48 < 0 < hi
    assert finetune["verdict"] == "inconclusive"


def test_data_scaling_claims_weigh_the_change_from_fewest_to_most_demos(tmp_path):
    """CAMP rising beyond its interval reads ``rises``; DP's change is judged on the seeds both
    of its points ran (its seed 1 at 320 demos has no 80-demo partner) and here holds 0."""
    from camp.evaluation.bench import summarize_scaling

    evals = {("camp", 80, 0): 2, ("camp", 160, 0): 12, ("camp", 320, 0): 23,
             ("dp", 80, 0): 8, ("dp", 320, 0): 15, ("dp", 320, 1): 50}
    for (method, n, seed), k in evals.items():
        _fake_eval(tmp_path / "evals" / f"MemoryT_MultiGoals-v0__{method}__{n}__s{seed}.json",
                   k, 50, {})
    summary = summarize_scaling(tmp_path, ["MemoryT/MultiGoals-v0"], ["camp", "dp"], [0, 1],
                                [80, 160, 320])
    claims = summary["claims"]["MemoryT/MultiGoals-v0"]
    camp = claims["camp"]
    assert (camp["from_demos"], camp["to_demos"], camp["seeds"]) == (80, 320, [0])
    assert camp["ci95"] == pytest.approx(list(difference_interval(23, 50, 2, 50)))
    assert camp["decided"] == "rises"
    dp = claims["dp"]
    assert dp["seeds"] == [0] and dp["success"] == [[8, 50], [15, 50]]
    assert dp["decided"] == "holds 0"
    table = (tmp_path / "summary.md").read_text()
    assert "| MemoryT/MultiGoals-v0 | camp | 80 -> 320 | +42 [" in table and "| rises |" in table
    assert "(2/50 -> 23/50) | 0 | rises |" in table


def test_data_scaling_contrast_weighs_camps_rise_against_dps_on_seeds_all_points_ran(tmp_path):
    """CAMP's change minus DP's is taken over the seeds all four end points share (seed 1 lacks
    DP at 80 demos, so only seed 0 counts), with the interval built from the two rises'."""
    from camp.evaluation.bench import summarize_scaling
    from camp.evaluation.rollouts import contrast_interval

    evals = {("camp", 80, 0): 2, ("camp", 320, 0): 40, ("camp", 80, 1): 5, ("camp", 320, 1): 45,
             ("dp", 80, 0): 10, ("dp", 320, 0): 15, ("dp", 320, 1): 15}
    for (method, n, seed), k in evals.items():
        _fake_eval(tmp_path / "evals" / f"MemoryT_MultiGoals-v0__{method}__{n}__s{seed}.json",
                   k, 50, {})
    summary = summarize_scaling(tmp_path, ["MemoryT/MultiGoals-v0"], ["camp", "dp"], [0, 1],
                                [80, 320])
    c = summary["contrast"]["MemoryT/MultiGoals-v0"]
    assert c["seeds"] == [0]
    assert c["rises"]["camp"]["success"] == [[2, 50], [40, 50]]
    assert c["difference"] == pytest.approx(38 / 50 - 5 / 50)
    expected = contrast_interval(38 / 50, difference_interval(40, 50, 2, 50),
                                 5 / 50, difference_interval(15, 50, 10, 50))
    assert c["ci95"] == pytest.approx(list(expected))
    assert 0 < c["ci95"][0] < c["difference"] < c["ci95"][1]
    assert c["decided"] == "camp rises more"
    assert "camp's change minus dp's = +76 - (+10) = **+66 [" in (tmp_path / "summary.md").read_text()


def test_contrast_interval_holds_zero_for_equal_rises_and_widens_with_their_errors():
    from camp.evaluation.rollouts import contrast_interval

    lo, hi = contrast_interval(0.3, (0.1, 0.5), 0.3, (0.1, 0.5))
    assert lo == pytest.approx(-0.2 * 2 ** 0.5) and hi == pytest.approx(0.2 * 2 ** 0.5)
    narrow = contrast_interval(0.3, (0.25, 0.35), 0.0, (-0.05, 0.05))
    assert narrow[0] > 0.2 and narrow[1] < 0.4

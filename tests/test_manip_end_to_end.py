"""A Memory-Manip-Bench task through the user's commands: collect -> train (smoke) -> eval."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from needs import need

need("maniskill_tasks", "collecting Memory-Manip-Bench demonstrations needs ManiSkill and SAPIEN")

from camp.base import load  # noqa: E402
from camp.data import load_dataset  # noqa: E402
from cli.main import cli  # noqa: E402

TASK = "MemoryManip/OpenDoor-v1"


def test_open_door_collect_train_eval(tmp_path):
    runner = CliRunner()
    demos = tmp_path / "od.h5"
    res = runner.invoke(cli, ["collect", "--task", TASK, "--episodes", "2", "--seed", "0",
                              "--out", str(demos), "--quiet"])
    assert res.exit_code == 0, res.output
    ds = load_dataset(demos)
    assert len(ds.episodes) == 2 and all(ep.success for ep in ds.episodes)
    assert set(ds[0].obs) == {"state", "proprio"} and ds[0].actions.shape[1] == 7
    res = runner.invoke(cli, ["train", "--task", TASK, "--demos", str(demos), "--method", "camp",
                              "--preset", "smoke", "--out", str(tmp_path / "runs"), "--quiet"])
    assert res.exit_code == 0, res.output
    (run,) = (tmp_path / "runs").iterdir()
    est = load(run)
    assert est.spec_["env_id"] == TASK and est.spec_["obs_keys"] == ["proprio", "state"]
    out = tmp_path / "results.json"
    res = runner.invoke(cli, ["eval", "--task", TASK, "--policy", str(run), "--episodes", "1",
                              "--max-steps", "12", "--demos", str(demos), "--out", str(out),
                              "--quiet"])
    assert res.exit_code == 0, res.output
    r = json.loads(out.read_text())
    assert r["config"]["obs_mode"] == "state" and r["n_episodes"] == 1
    (ep,) = r["episodes"]
    assert ep["seed"] == 1_000_000 and ep["failure"] is None and 1 <= ep["steps"] <= 12
    # how far it got, recorded per episode and averaged in the summary (the bench's table cell)
    assert set(ep["progress"]) == {f"{k}_{s}" for k in ("door_opening", "locked_tried", "locked_rehooks")
                                   for s in ("max", "final")}
    assert 0.0 <= ep["progress"]["door_opening_final"] <= ep["progress"]["door_opening_max"] <= 1.0
    assert 0.0 <= ep["progress"]["locked_tried_final"] <= 2.0
    assert r["progress"] == {k: pytest.approx(v) for k, v in ep["progress"].items()}
    # the same rollout by hand: the evaluation ran this policy on this seed's episode; its
    # actions are end-effector targets in the demonstrations' range (raw in, raw out)
    from camp.envs import make_env

    env = make_env(TASK, obs_mode="state")
    obs, _ = env.reset(seed=1_000_000)
    pol = est.as_policy()
    pol.reset(seed=1_000_000)
    acts = np.concatenate([e.actions for e in ds.episodes])
    lo, hi = acts.min(0), acts.max(0)
    success, steps = False, 0
    while steps < 12:
        a = pol.act(obs)
        assert a.shape == (7,) and np.all(a >= lo - 1e-5) and np.all(a <= hi + 1e-5)
        obs, _, term, trunc, info = env.step(a)
        steps += 1
        success = success or info["is_success"]
        if term or trunc:
            break
    env.close()
    assert (ep["success"], ep["steps"]) == (success, steps)


def test_the_memory_targets_of_a_search_task_are_its_recorded_status(tmp_path):
    """``camp-cli probe`` on a Memory-Manip task needs no columns: the env names what its memory
    has to hold (here each drawer's status), read from the recording's own ``env_states``."""
    import h5py

    from camp.evaluation import memory_probe as mp
    from camp.evaluation.demos import collect_demonstrations

    task = "MemoryManip/FindSoda-v1"
    demos = tmp_path / "fs.h5"
    collect_demonstrations(task, 2, 0, demos, obs_mode="state", progress=False)
    ds = load_dataset(demos, load_env_states=True)
    targets = mp.memory_targets(task, [ep.env_states for ep in ds.episodes])
    with h5py.File(demos, "r") as f:
        recorded = np.concatenate([f[f"traj_{i}/env_states/task/status"][()] for i in range(2)])
    assert list(targets) == ["status"]
    np.testing.assert_array_equal(targets["status"], recorded)
    assert recorded.max() >= 1  # the expert pulled at least the soda's drawer out
    with pytest.raises(ValueError, match="another task"):
        from camp import envs

        env = envs.make_env(task)
        try:
            env.unwrapped.memory_targets(np.zeros((3, 5)))
        finally:
            env.close()


def test_block_swap_names_the_places_its_memory_has_to_hold():
    """Block-Swap's hidden variable is where A and B were: ``memory_targets`` reads them from a
    flat state row (the recording's layout) as the episode's world xy, so ``camp-cli probe`` runs
    on it without ``--hidden``."""
    from camp import envs
    from camp.evaluation.memory_probe import state_row

    env = envs.make_env("MemoryManip/BlockSwap-v1")
    try:
        env.reset(seed=5)
        u = env.unwrapped
        got = u.memory_targets(state_row(u.get_state())[None])
        slots = np.asarray(u.privileged_info()["slots"])
    finally:
        env.close()
    assert list(got) == ["places_ab"]
    np.testing.assert_allclose(got["places_ab"].reshape(2, 2), slots[:2])
    assert abs(slots[0, 1] - slots[1, 1]) > 0.2  # A and B: the two regions, 28 cm apart


def test_handover_on_a_search_task_begins_after_the_first_drawer_found_empty(tmp_path):
    """``camp-cli handover`` on Memory-Manip: a live state flattens as its recording does, the
    handover point is the second status change (a drawer pulled, then shut again), and the
    shipped Find-Soda CAMP takes over from there."""
    from pathlib import Path

    from camp import envs
    from camp.evaluation import memory_probe as mp
    from camp.evaluation.demos import collect_demonstrations

    task = "MemoryManip/FindSoda-v1"
    demos = tmp_path / "fs.h5"
    collect_demonstrations(task, 3, mp.HANDOVER_SEED, demos, obs_mode="state", progress=False)
    eps = list(load_dataset(demos, load_env_states=True))
    env = envs.make_env(task, obs_mode="state", max_episode_steps=10_000)
    ep = eps[0]
    env.reset(seed=ep.seed)
    np.testing.assert_allclose(mp.state_row(env.unwrapped.get_state()),
                               mp._flat_states(ep.env_states)[0], atol=1e-6)
    points = [mp.handover_step(env, e, 2) for e in eps]
    for e, t in zip(eps, points):
        if t is None:  # the soda was in the first drawer the expert pulled: nothing to decide
            continue
        env.reset(seed=e.seed)
        for a in e.actions[:t]:
            env.step(a)
        assert sorted(env.unwrapped.base_env.status.tolist()) == [0, 0, 2]
    env.close()
    assert any(t is not None for t in points)
    model = Path(__file__).resolve().parents[1] / "models" / "memory_manip" / "FindSoda-v1" / "camp"
    out = mp.handover(load(model), task, eps, budget=5, obs_mode="state")
    assert sum(out.values()) == 3
    assert out["no handover point"] == sum(t is None for t in points)
    # a policy without a diffusion head's noise key (ACT) takes the expert's history too
    act = load(model.parent / "act")
    state = mp.teacher_forced_state(act, ep, 4, seed=ep.seed)
    action, _ = act.predict({k: v[4] for k, v in ep.obs.items()}, state)
    assert np.asarray(action).shape == (7,)


def test_button_lightbulb_names_the_buttons_known_to_be_wrong(tmp_path):
    """Button-Lightbulb's memory targets add what its status cannot say: which probes lit a
    grey-base bulb (never press those again) and whether the red bulb's button was found."""
    from camp.evaluation import memory_probe as mp
    from camp.evaluation.demos import collect_demonstrations
    from memory_manip.button_lightbulb import PROBED, ButtonLightbulbEpisode

    task = "MemoryManip/ButtonLightbulb-v1"
    demos = tmp_path / "bl.h5"
    collect_demonstrations(task, 2, 0, demos, obs_mode="state", progress=False)
    for ep in load_dataset(demos, load_env_states=True).episodes:
        t = mp.memory_targets(task, [ep.env_states])
        assert set(t) == {"status", "known_wrong", "red_found"}
        target = ButtonLightbulbEpisode.from_vector(ep.env_states["task"]["episode"][0]).target_button
        end = t["status"][-1]
        assert t["red_found"][0, 0] == 0 and t["red_found"][-1, 0] == 1  # found by the end
        assert t["known_wrong"][:, target].max() == 0  # the red bulb's button is never wrong
        assert t["known_wrong"][-1].sum() == np.count_nonzero(end == PROBED) - 1
        assert np.all(np.diff(t["known_wrong"], axis=0) >= 0)  # once known, known for good

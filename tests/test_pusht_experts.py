"""Scripted experts: success on a few seeds per task, and demonstrator-like behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pusht_tasks

# (task, seeds, minimum successes); the 100-seed rates are in scripts/measure_experts.py
CASES = [
    ("MemoryT/MultiGoals-v0", range(4), 4),
    ("MemoryT/SwapDirect-v0", range(4), 4),
    ("MemoryT/SwapShuffle-v0", range(4), 4),
    ("MemoryT/FindTrack-v1", range(4), 4),
    ("MemoryT/PushT-v0", range(8), 5),
]


def _episode(task_id, seed, record=None, expert_seed=None):
    env = pusht_tasks.make_env(task_id)
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset(seed=expert_seed)
    while True:
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if record is not None:
            record(env.unwrapped, expert)
        if term or trunc:
            return env, expert, info


@pytest.mark.parametrize("task_id,seeds,need", CASES)
def test_expert_succeeds(task_id, seeds, need):
    wins = sum(bool(_episode(task_id, s)[2]["is_success"]) for s in seeds)
    assert wins >= need


def test_multi_goals_visits_in_random_order():
    orders = set()
    for s in range(4):
        env, expert, info = _episode("MemoryT/MultiGoals-v0", s)
        assert info["is_success"]
        o = env.unwrapped.privileged_info()["order"]
        orders.add(tuple(int(i) for i in np.argsort(o)))
    assert len(orders) >= 2


def test_multi_goals_puts_the_t_in_the_middle_of_each_region():
    """Each region but the last (the episode ends there) is left only once the T is well inside,
    not on the 30 px line: policies imitating line-stoppers stop short half of the time."""
    from pusht_tasks.experts.tasks import SETTLE_RADIUS
    from pusht_tasks.multi_goals import REGION_CENTERS

    for s in range(3):
        depth = {}

        def record(u, expert):
            cx, cy = u.sim.block_cog(0)
            for i, (x, y) in enumerate(REGION_CENTERS):
                depth[i] = min(depth.get(i, math.inf), math.hypot(cx - x, cy - y))

        env, expert, info = _episode("MemoryT/MultiGoals-v0", s, record)
        assert info["is_success"]
        last = int(np.argmax(env.unwrapped.privileged_info()["order"]))
        assert all(depth[i] <= SETTLE_RADIUS for i in range(3) if i != last), depth


def test_swap_uses_the_buffer():
    seen = []
    env, expert, info = _episode(
        "MemoryT/SwapShuffle-v0", 1,
        lambda u, ex: seen.append(math.dist(u.sim.block_cog(0), u.privileged_info()["buffer_center"])))
    assert info["is_success"] and min(seen) < 25.0


def test_find_track_fails_visibly_and_never_retries():
    # find seeds where the first track the expert tries is blocked
    checked = 0
    for s in range(12):
        tried_at = {}

        def rec(u, ex):
            for i, t in enumerate(u.privileged_info()["tried"]):
                if t and i not in tried_at:
                    tried_at[i] = u._elapsed

        env, expert, info = _episode("MemoryT/FindTrack-v1", s, rec)
        assert info["failure"] is None
        p = env.unwrapped.privileged_info()
        if expert.order[0] != p["open_track"] and info["is_success"]:
            # tried the blocked one first, then moved on, and went through the open one
            assert expert.order[0] in tried_at and p["open_track"] in tried_at
            assert tried_at[expert.order[0]] < tried_at[p["open_track"]]
            checked += 1
    assert checked >= 2


def test_expert_is_deterministic():
    a = _episode("MemoryT/MultiGoals-v0", 2)[0].unwrapped.get_state()
    b = _episode("MemoryT/MultiGoals-v0", 2)[0].unwrapped.get_state()
    assert np.array_equal(a, b)


def test_an_expert_reused_across_episodes_acts_as_a_fresh_one():
    """Collection reuses one env and one expert for every demonstration: an episode's actions
    must depend on its seed only. (Find-Track's expert once planned its second episode around
    the stops it had found in the one before: in one run over seeds 0-10, seed 5 took 197
    steps instead of 209 and seed 10 failed, which a fresh expert solves in 121.)"""
    from camp.evaluation.demos import run_episode

    task = "MemoryT/FindTrack-v1"
    env = pusht_tasks.make_env(task, obs_mode="keypoints")
    expert = pusht_tasks.make_expert(env)
    run_episode(env, expert, 4)  # finds tracks 0 and 1 blocked
    reused = run_episode(env, expert, 5)["actions"]
    fresh_env = pusht_tasks.make_env(task, obs_mode="keypoints")
    fresh = run_episode(fresh_env, pusht_tasks.make_expert(fresh_env), 5)["actions"]
    assert len(reused) == len(fresh) and np.array_equal(reused, fresh)


def test_same_situation_gets_the_same_push():
    """Two episodes of the same expert, with different episode seeds, push the same way from
    the same state: the pushes are a function of what the demonstrator sees (learnable), only
    the task-level choices (visit orders) depend on the episode seed."""
    actions = []
    for episode_seed in (1, 2):
        env = pusht_tasks.make_env("MemoryT/PushT-v0")
        obs, info = env.reset(seed=0)
        expert = pusht_tasks.make_expert(env)
        expert.reset(seed=episode_seed)
        acts = []
        for _ in range(12):
            a = expert.act(obs, info)
            acts.append(a)
            obs, _, term, trunc, info = env.step(a)
        actions.append(np.array(acts))
    np.testing.assert_array_equal(actions[0], actions[1])


def _scene(task_id="MemoryT/PushT-v0", seed=0):
    env = pusht_tasks.make_env(task_id)
    env.reset(seed=seed)
    return env.unwrapped


def test_controller_pushes_the_t_towards_a_target_and_stops_there():
    """On a T left of a target, the controller walks round, pushes it there, and the cost falls
    by at least 90% within 60 steps; its targets never lead the pusher by more than the bound."""
    from pusht_tasks.experts.controller import MAX_LEAD, PushController
    from pusht_tasks.experts.costs import cog_distance_cost

    u = _scene()
    u.sim.place((100.0, 420.0), [(200.0, 250.0, 0.3)])
    target = (330.0, 260.0)
    cost = cog_distance_cost(0, target)
    start = math.dist(u.sim.block_cog(0), target)
    ctl = PushController(1, u.sim.statics)
    for _ in range(60):
        a = ctl.act(u.sim.physical_state(), 0, cost)
        assert math.dist(a, u.sim.agent.position) <= MAX_LEAD + 1e-3
        u.sim.step(a)
    assert math.dist(u.sim.block_cog(0), target) < 0.1 * start


def test_controller_walks_round_the_block_without_touching_it():
    """Sent to the far side, the pusher goes round: the T does not move until the push."""
    from pusht_tasks.experts.controller import PushController
    from pusht_tasks.experts.costs import cog_distance_cost

    u = _scene()
    # pusher right of the T, target further right: the push must come from the left
    u.sim.place((330.0, 260.0), [(250.0, 230.0, 0.0)])
    cost = cog_distance_cost(0, (450.0, 270.0))
    ctl = PushController(1, u.sim.statics)
    pose0 = u.sim.block_pose(0)
    for _ in range(40):
        u.sim.step(ctl.act(u.sim.physical_state(), 0, cost))
        if ctl.last is not None and ctl.last.pushing:
            break
        assert np.allclose(u.sim.block_pose(0), pose0, atol=1e-6)
    assert ctl.last is not None and ctl.last.pushing
    bx, _ = u.sim.agent.position
    assert bx < u.sim.block_cog(0)[0]  # it got behind the T


def test_controller_keeps_its_contact_unless_another_is_clearly_better():
    """Hysteresis: once pushing, the contact is kept from step to step (a demonstrator that does
    not flip sides on a whim); a new sub-goal (reset) lets it choose afresh."""
    from pusht_tasks.experts.controller import PushController
    from pusht_tasks.experts.costs import cog_distance_cost

    u = _scene()
    u.sim.place((100.0, 250.0), [(250.0, 230.0, 0.0)])
    cost = cog_distance_cost(0, (450.0, 260.0))
    ctl = PushController(1, u.sim.statics)
    edges = []
    for _ in range(22):  # the T is then well on its way, 60 px short of the target
        u.sim.step(ctl.act(u.sim.physical_state(), 0, cost))
        if ctl.last is not None and ctl.last.pushing:
            edges.append(ctl.last.contact.edge)
    assert len(edges) >= 10 and len(set(edges)) == 1, edges
    assert math.dist(u.sim.block_cog(0), (450.0, 260.0)) < 100.0


def test_expert_recovers_a_t_from_a_wall():
    """A T that starts pressed against a wall is worked off it and onto the Push-T goal."""
    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    expert = pusht_tasks.make_expert(env)
    # the bar flat against the left wall; the foot of the stem on the bottom wall with the bar
    # 4 px from the right wall (the pocket under the bar's right arm is closed off)
    for start in ([300.0, 300.0, 68.0, 250.0, 0.0], [300.0, 200.0, 440.0, 383.0, 0.0]):
        obs, info = env.reset(seed=0, options={"reset_to_state": start})
        expert.reset(seed=0)
        for _ in range(300):
            obs, _, term, trunc, info = env.step(expert.act(obs, info))
            if term or trunc:
                break
        assert info["is_success"], start


def test_expert_corrects_execution_noise():
    """Executed with 10 px of slowly varying offset, the expert still succeeds (it replans from
    what it sees instead of executing a plan)."""
    from camp.evaluation.expert_quality import run_expert

    # 99-100% over 100 seeds (benchmarks/expert_quality.py); Push-T seed 3 is one of its misses
    wins = [run_expert(task, seed, noise_px=10.0).success
            for task, seed in (("MemoryT/PushT-v0", 0), ("MemoryT/PushT-v0", 1),
                               ("MemoryT/PushT-v0", 2), ("MemoryT/MultiGoals-v0", 1))]
    assert all(wins), wins


def test_chunk_disagreement_is_zero_for_identical_episodes_and_large_for_opposite_ones():
    from camp.evaluation.expert_quality import chunk_disagreement

    rng = np.random.default_rng(0)
    obs = [rng.uniform(0, 500, (50, 4)) for _ in range(2)]
    obs[1] = obs[0] + 0.01
    acts = [rng.uniform(0, 500, (50, 2))]
    acts.append(acts[0].copy())
    assert chunk_disagreement(obs, acts, samples=50)["chunk_disagreement"] < 1e-9
    acts[1] = 500.0 - acts[0]
    assert chunk_disagreement(obs, acts, samples=50)["chunk_disagreement"] > 50.0


@pytest.mark.parametrize("seed", [1021, 1043])
def test_find_track_expert_does_not_freeze_behind_its_contact(seed):
    """On these seeds the controller's best move was once "walk to the contact's stand-off
    point" while it stood there: it held still for the rest of the episode (a time-out, two of
    the five misses of the 100-seed quality run). Standing behind the contact, it pushes."""
    held, longest = 0, 0

    def record(u, expert):
        nonlocal held, longest
        last = expert.controller.last
        still = last is None or math.dist(last.target, u.sim.agent.position) < 0.5
        held = held + 1 if still else 0
        longest = max(longest, held)

    # seeded as benchmarks/expert_quality.py seeds it (the track order is the expert's choice)
    info = _episode("MemoryT/FindTrack-v1", seed, record, expert_seed=seed)[2]
    assert info["is_success"] and longest < 20, longest

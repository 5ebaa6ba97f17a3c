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
    ("MemoryT/FindTrack-v0", range(4), 4),
    ("MemoryT/PushT-v0", range(8), 5),
]


def _episode(task_id, seed, record=None):
    env = pusht_tasks.make_env(task_id)
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset()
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

        env, expert, info = _episode("MemoryT/FindTrack-v0", s, rec)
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


def test_planner_draws_fresh_candidates_only_when_asked():
    from pusht_tasks.core import PUSHT_GOAL_POSE, tee_cog
    from pusht_tasks.experts.planner import PushPlanner, cog_distance_cost

    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    env.reset(seed=0)
    u = env.unwrapped
    state = u.sim.physical_state()
    target = tee_cog(*PUSHT_GOAL_POSE)
    planner = PushPlanner(1, u.sim.statics)
    cost = cog_distance_cost(0, target)
    fixed = [planner.plan(state, 0, 0.3, cost)[0] for _ in range(2)]
    assert fixed[0] == fixed[1]
    rng = np.random.default_rng(7)
    fresh = [planner.plan(state, 0, 0.3, cost, rng=rng, n_samples=8)[0] for _ in range(3)]
    assert any(f != fresh[0] for f in fresh[1:])


def test_closed_loop_push_goes_on_only_while_it_pays():
    from pusht_tasks.experts.planner import Push, PushPlanner, cog_distance_cost

    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    env.reset(seed=0)
    u = env.unwrapped
    cx, cy = u.sim.block_cog(0)
    state = u.sim.physical_state()
    state[0:2] = (cx - 90.0, cy)  # the pusher left of the T's centre of gravity, at rest
    state[2:4] = 0.0
    planner = PushPlanner(1, u.sim.statics)
    push = Push(start=(cx - 90.0, cy), direction=(1.0, 0.0), speed=20.0, steps=0)
    # a target to the right: pushing right pays; a target to the left: it does not
    assert planner.push_continues(state, push, 0, cog_distance_cost(0, (cx + 150.0, cy))) \
        == push.target(1)
    assert planner.push_continues(state, push, 0, cog_distance_cost(0, (cx - 150.0, cy))) is None


def test_pushes_are_planned_then_continued_closed_loop():
    """The expert's pushes run at least their planned length and end on the lookahead."""
    env = pusht_tasks.make_env("MemoryT/MultiGoals-v0")
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=0)
    expert.reset()
    extended = 0
    for _ in range(250):  # the episode limit
        before = expert._push
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if before is not None and expert._push is before and not expert._queue \
                and expert._pushed > before.steps:
            extended += 1
        if term or trunc:
            break
    assert info["is_success"] and extended > 0

"""Aliasing of the memory variants: two histories, one observation, two different next actions.

Each test builds history A and history B from real expert episodes, then puts the physical state
of A into two envs, one with A's hidden variable and one with B's (``set_state``). Every
observation mode then shows the same thing, while the expert, carrying each history's memory,
pushes differently.
"""

from __future__ import annotations

import copy
import math

import numpy as np

import pusht_tasks


def _episode(task_id, seed, expert_seed, cond, max_steps=500):
    env = pusht_tasks.make_env(task_id)
    expert = pusht_tasks.make_expert(env)
    obs, info = env.reset(seed=seed)
    expert.reset(seed=expert_seed)
    expert.act(obs, info)  # first action: the expert draws its episode plan
    for _ in range(max_steps):
        if cond(env.unwrapped, expert):
            return env, expert
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if term or trunc:
            break
    return None, None


def _aliased_pair(env_a, hidden_from, task_id):
    """Two envs with env_a's physical state; the second gets ``hidden_from``'s hidden part."""
    s_a = env_a.unwrapped.get_state()
    n = env_a.unwrapped.sim.physical_state_size
    s_b = s_a.copy()
    s_b[n:-1] = hidden_from
    e1, e2 = pusht_tasks.make_env(task_id), pusht_tasks.make_env(task_id)
    for e, s in ((e1, s_a), (e2, s_b)):
        e.reset(seed=0)
        e.unwrapped.set_state(s)
    return e1, e2


def _assert_same_observations(e1, e2):
    u1, u2 = e1.unwrapped, e2.unwrapped
    assert np.array_equal(u1.visible_state(), u2.visible_state())
    assert np.array_equal(u1._pixels(), u2._pixels())
    assert not np.array_equal(u1.get_state(), u2.get_state())  # the hidden part differs


def _continue(env, expert, n):
    expert.rebind(env)
    obs, info = env.unwrapped.visible_state(), {}
    actions = []
    for _ in range(n):
        actions.append(expert.act(obs, info))
        env.step(actions[-1])
    return np.array(actions)


def _expert_with_first(task_id, seed, first, attr="order"):
    for k in range(200):
        env = pusht_tasks.make_env(task_id)
        ex = pusht_tasks.make_expert(env)
        obs, info = env.reset(seed=seed)
        ex.reset(seed=k)
        ex.act(obs, info)
        if list(getattr(ex, attr)[:len(first)]) == list(first):
            return k
    raise AssertionError("no expert seed with that order")


def test_multi_goals_aliasing():
    tid = "MemoryT/MultiGoals-v0"
    ka = _expert_with_first(tid, 0, [0, 1])
    kb = _expert_with_first(tid, 0, [1, 0])
    left = lambda i: (lambda u, ex: bool(u.privileged_info()["left"][i]))  # noqa: E731
    env_a, ex_a = _episode(tid, 0, ka, left(0))
    env_b, ex_b = _episode(tid, 0, kb, left(1))
    assert env_a is not None and env_b is not None
    n = env_a.unwrapped.sim.physical_state_size
    e1, e2 = _aliased_pair(env_a, env_b.unwrapped.get_state()[n:-1], tid)
    _assert_same_observations(e1, e2)
    a1, a2 = _continue(e1, ex_a, 25), _continue(e2, copy.deepcopy(ex_b), 25)
    assert not np.allclose(a1, a2)
    centers = e1.unwrapped.privileged_info()["region_centers"]
    c1, c2 = e1.unwrapped.sim.block_cog(0), e2.unwrapped.sim.block_cog(0)
    s = env_a.unwrapped.sim.block_cog(0)
    dist = lambda c, i: math.hypot(c[0] - centers[i][0], c[1] - centers[i][1])  # noqa: E731
    assert dist(c1, 1) < dist(s, 1) - 20  # history A: heads for region 1
    assert dist(c2, 0) < dist(s, 0) - 20  # history B: heads back for region 0


def test_swap_direct_aliasing():
    tid = "MemoryT/SwapDirect-v0"
    parked = lambda u, ex: ex.phase == 1  # noqa: E731  (red is in the buffer)
    env_a, ex_a = _episode(tid, 0, 0, parked)
    assert env_a is not None
    u = env_a.unwrapped
    other = pusht_tasks.make_env(tid).unwrapped
    other.reset(seed=1)
    hidden = u.get_state()[u.sim.physical_state_size:-1].copy()
    hidden[0:2] = other.privileged_info()["start_cogs"][0]  # red started elsewhere
    assert np.linalg.norm(hidden[0:2] - u.privileged_info()["start_cogs"][0]) > 15
    e1, e2 = _aliased_pair(env_a, hidden, tid)
    _assert_same_observations(e1, e2)
    a1, a2 = _continue(e1, ex_a, 70), _continue(e2, copy.deepcopy(ex_a), 70)
    assert not np.allclose(a1, a2)
    # each history's purple block heads for its own target
    t1, t2 = e1.unwrapped.targets()[1], e2.unwrapped.targets()[1]
    c1, c2 = e1.unwrapped.sim.block_cog(1), e2.unwrapped.sim.block_cog(1)
    assert np.linalg.norm(np.subtract(c1, t1)) < np.linalg.norm(np.subtract(c1, t2))
    assert np.linalg.norm(np.subtract(c2, t2)) < np.linalg.norm(np.subtract(c2, t1))


def test_swap_shuffle_aliasing():
    tid = "MemoryT/SwapShuffle-v0"
    seed = next(s for s in range(50) if _assignment(tid, s)[0] == 0)  # red starts left
    moved = lambda u, ex: ex.phase == 2  # noqa: E731  (purple already on red's start)
    env_a, ex_a = _episode(tid, seed, 0, moved)
    assert env_a is not None
    u = env_a.unwrapped
    p = u.privileged_info()
    # history B: red started right (where purple started in A), purple left, not moved yet
    hidden = np.concatenate([p["start_cogs"][1], u.sim.block_cog(1), [1, 0]])
    e1, e2 = _aliased_pair(env_a, hidden, tid)
    _assert_same_observations(e1, e2)
    ex_b = copy.deepcopy(ex_a)
    ex_b.phase = 1  # history B's expert has parked red and not yet moved purple
    red0, purple0 = u.sim.block_cog(0), u.sim.block_cog(1)
    a1, a2 = _continue(e1, ex_a, 40), _continue(e2, ex_b, 40)
    assert not np.allclose(a1, a2)
    moved_by = lambda e, i, s: np.linalg.norm(np.subtract(e.unwrapped.sim.block_cog(i), s))  # noqa
    # the block that goes moves far; the other may be nudged a little by the pushes
    assert moved_by(e1, 0, red0) > 40 and moved_by(e1, 1, purple0) < 20     # A: red goes
    assert moved_by(e2, 1, purple0) > 40 and moved_by(e2, 0, red0) < 20     # B: purple goes


def _assignment(tid, seed):
    env = pusht_tasks.make_env(tid).unwrapped
    env.reset(seed=seed)
    return env.privileged_info()["assignment"]


def test_find_track_aliasing():
    tid = "MemoryT/FindTrack-v1"
    # history B: the middle track was tried first, was blocked, and the T was pushed back out
    env_b = ex_b = None
    for seed in range(40):
        e = pusht_tasks.make_env(tid).unwrapped
        e.reset(seed=seed)
        if e.privileged_info()["open_track"] == 1:
            continue
        k = _expert_with_first(tid, seed, [1])
        env_b, ex_b = _episode(tid, seed, k, lambda u, ex: bool(u.privileged_info()["left"][1]))
        if env_b is not None:
            break
    assert env_b is not None
    # history A: nothing tried yet, the T staged below the middle track
    for seed in range(40):
        k = _expert_with_first(tid, seed, [1])
        env_a, ex_a = _episode(tid, seed, k, lambda u, ex: ex.phase == "enter"
                               and not u.privileged_info()["tried"].any())
        if env_a is not None:
            break
    n = env_a.unwrapped.sim.physical_state_size
    hidden_b = env_b.unwrapped.get_state()[n:-1]
    assert hidden_b[1 + 1] == 1 and env_a.unwrapped.get_state()[n + 2] == 0  # tried[1]
    e1, e2 = _aliased_pair(env_a, hidden_b, tid)
    _assert_same_observations(e1, e2)
    ex_b2 = copy.deepcopy(ex_b)
    start = env_a.unwrapped.sim.block_cog(0)
    a1, a2 = _continue(e1, ex_a, 20), _continue(e2, ex_b2, 20)
    assert not np.allclose(a1, a2)
    c1, c2 = e1.unwrapped.sim.block_cog(0), e2.unwrapped.sim.block_cog(0)
    assert start[1] - c1[1] > 15                 # A: up into the middle track
    assert abs(c2[0] - start[0]) > 15 and e2.unwrapped.track_at_mouth() != 1  # B: elsewhere

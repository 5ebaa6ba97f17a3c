"""Memory-T-Bench success and failure predicates, triggered by scripted trajectories of the T.

Each test moves the T(s) through a sequence of poses (``set_state`` of the physical part, the
task progress carried along as the env left it) and takes one env step at each pose with the
pusher parked in a corner, so the env's own ``step`` judges every pose: a success is counted
where the task says, each failure is committed by a trajectory that commits it, and each near
miss (a region short, a block just outside its tolerance, a coverage just under the threshold)
is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pusht_tasks
from pusht_tasks import find_track as FT
from pusht_tasks import multi_goals as MG
from pusht_tasks import swap_direct as SD
from pusht_tasks.core import PUSHT_GOAL_POSE, SUCCESS_COVERAGE, tee_coverage
from pusht_tasks.layout import origin_from_cog

PARK = (20.0, 492.0)  # the pusher waits in a corner, touching nothing


def _at(env, cogs, angles=None):
    """One env step with the T(s) put at ``cogs`` (centres of gravity), everything at rest."""
    u = env.unwrapped
    state = u.get_state().copy()
    n = u.sim.physical_state_size
    state[0:4] = [*PARK, 0.0, 0.0]
    for i, c in enumerate(cogs):
        a = 0.0 if angles is None else angles[i]
        state[4 + 6 * i: 10 + 6 * i] = [*origin_from_cog(c[0], c[1], a), 0.0, 0.0, 0.0]
    u.set_state(state)
    obs, reward, terminated, truncated, info = env.step(np.array(PARK))
    for i, c in enumerate(cogs):  # the step judged the pose it was given
        assert np.allclose(u.sim.block_cog(i), c, atol=1e-6)
    return reward, terminated, info


def _offset(center, distance, direction=(1.0, 0.0)):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return tuple(np.asarray(center, float) + distance * d)


# ------------------------------------------------------------------------------ Multi-Goals
MIDDLE = (256.0, 256.0)  # between the regions: more than EXIT_RADIUS from each


def _multi_goals():
    env = pusht_tasks.make_env("MemoryT/MultiGoals-v0")
    env.reset(seed=0)
    assert all(math.dist(MIDDLE, c) > MG.EXIT_RADIUS for c in MG.REGION_CENTERS)
    return env


def test_multi_goals_counts_a_region_within_the_done_radius_only():
    env = _multi_goals()
    c = MG.REGION_CENTERS[1]
    reward, term, info = _at(env, [_offset(c, MG.DONE_RADIUS + 0.5)])
    assert reward == 0.0 and not env.unwrapped.privileged_info()["done"].any()
    reward, term, info = _at(env, [_offset(c, MG.DONE_RADIUS - 0.5, (0, 1))])
    assert reward == 1.0 and not term and not info["is_success"] and info["failure"] is None
    p = env.unwrapped.privileged_info()
    assert p["done"].tolist() == [False, True, False] and p["order"].tolist() == [-1, 0, -1]
    # staying in a done region earns nothing more
    reward, term, info = _at(env, [c])
    assert reward == 0.0 and not term


def test_multi_goals_success_needs_all_three_regions():
    env = _multi_goals()
    order = [2, 0, 1]
    for k, i in enumerate(order):
        reward, term, info = _at(env, [MG.REGION_CENTERS[i]])
        assert reward == 1.0 and info["failure"] is None
        last = k == len(order) - 1
        assert term == last and info["is_success"] == last, (k, info)
        if not last:  # one or two regions short: no success, however long the T rests there
            for _ in range(3):
                reward, term, info = _at(env, [MIDDLE])
                assert not term and not info["is_success"] and reward == 0.0
    assert env.unwrapped.privileged_info()["order"].tolist() == [1, 2, 0]


def test_multi_goals_reentering_a_left_region_is_repeated_goal():
    env = _multi_goals()
    c = MG.REGION_CENTERS[0]
    _at(env, [c])
    # not left yet (within the exit radius): coming back is the same visit
    _at(env, [_offset(c, MG.EXIT_RADIUS - 5.0)])
    reward, term, info = _at(env, [c])
    assert not term and info["failure"] is None
    assert not env.unwrapped.privileged_info()["left"][0]
    # left (beyond the exit radius), then back inside the done radius: the memory failure
    reward, term, info = _at(env, [_offset(c, MG.EXIT_RADIUS + 5.0)])
    assert not term and env.unwrapped.privileged_info()["left"].tolist() == [True, False, False]
    reward, term, info = _at(env, [_offset(c, MG.DONE_RADIUS - 1.0, (0, 1))])
    assert term and info["failure"] == "repeated_goal" and not info["is_success"]
    assert reward == 0.0


def test_multi_goals_passing_near_a_left_region_is_no_failure():
    env = _multi_goals()
    c = MG.REGION_CENTERS[0]
    _at(env, [c])
    _at(env, [MIDDLE])
    reward, term, info = _at(env, [_offset(c, MG.DONE_RADIUS + 1.0)])
    assert not term and info["failure"] is None


def test_multi_goals_a_repeat_on_the_last_region_still_fails():
    """Two regions done and left, the first one entered again: a failure, not a success."""
    env = _multi_goals()
    for i in (0, 1):
        _at(env, [MG.REGION_CENTERS[i]])
        _at(env, [MIDDLE])
    reward, term, info = _at(env, [MG.REGION_CENTERS[1]])
    assert term and info["failure"] == "repeated_goal" and not info["is_success"]


# ------------------------------------------------------------------------------ Swap
def _swap_env(task_id, seed):
    env = pusht_tasks.make_env(task_id)
    env.reset(seed=seed)
    return env


def _seeds_with_both_assignments(task_id):
    """The first seed of each initial assignment (red left, red right)."""
    seen = {}
    for seed in range(40):
        env = _swap_env(task_id, seed)
        seen.setdefault(int(env.unwrapped.privileged_info()["assignment"][0]), seed)
        if len(seen) == 2:
            break
    return [seen[k] for k in sorted(seen)]


@pytest.mark.parametrize("task_id", ["MemoryT/SwapDirect-v0", "MemoryT/SwapShuffle-v0"])
def test_swap_success_needs_both_blocks_on_the_other_start(task_id):
    seeds = _seeds_with_both_assignments(task_id)
    assert len(seeds) == (1 if task_id.endswith("SwapDirect-v0") else 2)  # Direct: red left
    for seed in seeds:
        env = _swap_env(task_id, seed)
        p = env.unwrapped.privileged_info()
        starts, targets = p["start_cogs"], p["targets"]
        np.testing.assert_array_equal(targets, starts[::-1])
        # the starting picture, a block in the buffer, one block home: no success
        for cogs in ([starts[0], starts[1]], [SD.BUFFER_CENTER, starts[1]],
                     [targets[0], starts[1]], [targets[0], SD.BUFFER_CENTER]):
            reward, term, info = _at(env, cogs)
            assert not term and not info["is_success"] and reward == 0.0
            assert info["failure"] is None
        # each block just outside its tolerance, in turn: no success
        for i in range(2):
            cogs = [targets[0], targets[1]]
            cogs[i] = _offset(targets[i], SD.SWAP_TOLERANCE + 0.5, (0, -1))
            reward, term, info = _at(env, cogs)
            assert not term and not info["is_success"], (seed, i)
        # both just inside: success
        cogs = [_offset(targets[0], SD.SWAP_TOLERANCE - 0.5, (0, -1)),
                _offset(targets[1], SD.SWAP_TOLERANCE - 0.5, (1, 0))]
        reward, term, info = _at(env, cogs)
        assert term and info["is_success"] and reward == 1.0 and info["failure"] is None


def test_swap_shuffle_targets_follow_the_drawn_assignment():
    a, b = _seeds_with_both_assignments("MemoryT/SwapShuffle-v0")
    for seed in (a, b):
        env = _swap_env("MemoryT/SwapShuffle-v0", seed)
        p = env.unwrapped.privileged_info()
        red_slot = int(p["assignment"][0])
        # red starts in its drawn slot (0 left, 1 right): its start is left of purple's iff slot 0
        assert (p["start_cogs"][0][0] < p["start_cogs"][1][0]) == (red_slot == 0)
        # red must end where purple started
        np.testing.assert_array_equal(p["targets"][0], p["start_cogs"][1])


# ------------------------------------------------------------------------------ Find-Track
def _mouth_cog(track: int, dx: float = 0.0, top_above_band_bottom: float = 0.5) -> tuple:
    """CoG of an upright T (angle 0: the bar on top) whose top is just below the band."""
    x0, x1 = FT.TRACKS[track]
    top = FT.BAND_BOTTOM + top_above_band_bottom
    return ((x0 + x1) / 2 + dx, top + 45.0)  # the bar's top edge is 45 px above the CoG


def _find_track(seed=0):
    env = pusht_tasks.make_env("MemoryT/FindTrack-v1")
    env.reset(seed=seed)
    return env


def test_find_track_a_try_is_the_t_at_a_mouth():
    env = _find_track()
    u = env.unwrapped
    # just short of the try margin: nothing tried
    _at(env, [_mouth_cog(1, top_above_band_bottom=FT.TRY_MARGIN + 0.2)])
    assert not u.privileged_info()["tried"].any()
    # straddling a divider: neither track
    x0, x1 = FT.DIVIDERS[0]
    _at(env, [((x0 + x1) / 2, FT.BAND_BOTTOM + 0.5 + 45.0)])
    assert not u.privileged_info()["tried"].any()
    # at the middle mouth: track 1 tried, not yet left
    reward, term, info = _at(env, [_mouth_cog(1)])
    assert u.privileged_info()["tried"].tolist() == [False, True, False]
    assert not u.privileged_info()["left"].any() and not term and info["failure"] is None
    assert u.track_at_mouth() == 1


def test_find_track_pushing_on_at_a_mouth_is_the_same_try():
    env = _find_track()
    for dx in (0.0, -20.0, 15.0, 0.0):
        reward, term, info = _at(env, [_mouth_cog(1, dx)])
        assert not term and info["failure"] is None
    # backing off less than the leave margin and coming back: still the same try
    _at(env, [_mouth_cog(1, top_above_band_bottom=FT.LEAVE_MARGIN - 5.0)])
    reward, term, info = _at(env, [_mouth_cog(1)])
    assert not term and info["failure"] is None


@pytest.mark.parametrize("how", ["backed_out", "sideways"])
def test_find_track_retrying_a_left_track_is_retried_track(how):
    env = _find_track()
    u = env.unwrapped
    _at(env, [_mouth_cog(0)])
    if how == "backed_out":  # pushed back down, more than the leave margin below the band
        _at(env, [_mouth_cog(0, top_above_band_bottom=FT.LEAVE_MARGIN + 5.0)])
    else:  # pushed over to the next track's mouth (trying it too)
        _at(env, [_mouth_cog(1)])
    assert u.privileged_info()["left"][0]
    reward, term, info = _at(env, [_mouth_cog(0)])
    assert term and info["failure"] == "retried_track" and not info["is_success"]


def test_find_track_success_is_the_goal_region():
    env = _find_track()
    reward, term, info = _at(env, [_offset(FT.GOAL_CENTER, FT.GOAL_RADIUS + 0.5)])
    assert not term and not info["is_success"] and reward == 0.0
    reward, term, info = _at(env, [_offset(FT.GOAL_CENTER, FT.GOAL_RADIUS - 0.5, (0, 1))])
    assert term and info["is_success"] and reward == 1.0 and info["failure"] is None


def test_find_track_success_after_a_failed_try_of_another_track():
    env = _find_track()
    _at(env, [_mouth_cog(2)])
    _at(env, [_mouth_cog(2, top_above_band_bottom=FT.LEAVE_MARGIN + 5.0)])
    reward, term, info = _at(env, [FT.GOAL_CENTER])
    assert term and info["is_success"] and info["failure"] is None


# ------------------------------------------------------------------------------ Push-T
def _pose_with_coverage(lo, hi):
    gx, gy, ga = PUSHT_GOAL_POSE
    for d in np.arange(0.0, 20.0, 0.05):
        pose = (gx + d, gy, ga)
        if lo < tee_coverage(pose, PUSHT_GOAL_POSE) < hi:
            return pose
    raise AssertionError("no shift of the goal pose gives that coverage")


@pytest.mark.parametrize("lo,hi,success", [(SUCCESS_COVERAGE - 0.01, SUCCESS_COVERAGE, False),
                                           (SUCCESS_COVERAGE, SUCCESS_COVERAGE + 0.01, True)])
def test_pusht_success_is_the_coverage_threshold(lo, hi, success):
    env = pusht_tasks.make_env("MemoryT/PushT-v0")
    env.reset(seed=0)
    u = env.unwrapped
    x, y, a = _pose_with_coverage(lo, hi)
    state = u.get_state().copy()
    state[0:4] = [*PARK, 0.0, 0.0]
    state[4:10] = [x, y, a, 0.0, 0.0, 0.0]
    u.set_state(state)
    _, reward, term, _, info = env.step(np.array(PARK))
    assert lo < info["coverage"] < hi
    assert info["is_success"] == success and term == success and info["failure"] is None
    assert reward == pytest.approx(min(info["coverage"] / SUCCESS_COVERAGE, 1.0))


# ------------------------------------------------------------------------------ boundaries
def test_progress_starts_as_three_unset_flags_at_every_reset():
    for task_id, keys in (("MemoryT/MultiGoals-v0", ("done", "left")),
                          ("MemoryT/FindTrack-v1", ("tried", "left"))):
        env = pusht_tasks.make_env(task_id)
        env.reset(seed=0)
        if task_id.endswith("MultiGoals-v0"):
            _at(env, [MG.REGION_CENTERS[0]])
        else:
            _at(env, [_mouth_cog(0)])
        env.reset(seed=1)
        p = env.unwrapped.privileged_info()
        for k in keys:
            assert p[k].dtype == np.bool_ and p[k].shape == (3,) and not p[k].any(), (task_id, k)
        if "order" in p:
            assert p["order"].dtype == np.int64 and p["order"].tolist() == [-1, -1, -1]


def test_multi_goals_radii_are_strict():
    """Exactly on the done radius is not done; exactly on the exit radius has not left."""
    env = _multi_goals()
    c = MG.REGION_CENTERS[0]
    reward, _, _ = _at(env, [_offset(c, MG.DONE_RADIUS)])
    assert math.dist(env.unwrapped.sim.block_cog(0), c) == MG.DONE_RADIUS and reward == 0.0
    _at(env, [c])
    _at(env, [_offset(c, MG.EXIT_RADIUS)])
    assert not env.unwrapped.privileged_info()["left"][0]
    _at(env, [_offset(c, MG.EXIT_RADIUS + 1.0)])
    reward, term, info = _at(env, [_offset(c, MG.DONE_RADIUS)])
    assert not term and info["failure"] is None  # on the radius: not back inside


def test_swap_tolerance_is_strict():
    env = _swap_env("MemoryT/SwapDirect-v0", 0)
    t = env.unwrapped.privileged_info()["targets"]
    reward, term, info = _at(env, [_offset(t[0], SD.SWAP_TOLERANCE), t[1]])
    assert env.unwrapped.privileged_info()["errors"][0] == SD.SWAP_TOLERANCE
    assert not info["is_success"] and not term


def test_find_track_boundaries():
    env = _find_track()
    u = env.unwrapped
    # the goal radius is strict
    reward, term, info = _at(env, [_offset(FT.GOAL_CENTER, FT.GOAL_RADIUS)])
    assert not info["is_success"]
    # on the try margin exactly: not trying; on the inset edge exactly: trying
    _at(env, [_mouth_cog(1, top_above_band_bottom=FT.TRY_MARGIN)])
    assert not u.privileged_info()["tried"].any()
    x0, x1 = FT.TRACKS[1]
    for cx in (x0 + FT.TRY_INSET, x1 - FT.TRY_INSET):
        env.reset(seed=0)
        _at(env, [(cx, FT.BAND_BOTTOM + 0.5 + 45.0)])
        assert u.privileged_info()["tried"].tolist() == [False, True, False], cx
    # a CoG exactly on the band's top (in the open track: no stop to collide with) still counts
    env.reset(seed=0)
    k = u.privileged_info()["open_track"]
    _at(env, [(sum(FT.TRACKS[k]) / 2, FT.BAND_TOP)])
    assert u.track_at_mouth() == k
    # leaving: exactly the leave margin below, or exactly on the track's edge, has not left
    for cog in (_mouth_cog(1, top_above_band_bottom=FT.LEAVE_MARGIN), (x0, FT.BAND_BOTTOM + 0.5 + 45.0),
                (x1, FT.BAND_BOTTOM + 0.5 + 45.0)):
        env.reset(seed=0)
        _at(env, [_mouth_cog(1)])
        _at(env, [cog])
        assert not u.privileged_info()["left"][1], cog

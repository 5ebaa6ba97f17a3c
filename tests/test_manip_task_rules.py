"""Memory-Manip-Bench success and failure predicates, on scripted trajectories of the task state.

The predicates live once, simulator-free, in :mod:`memory_manip` and both 3D
simulators use them. Here each one is driven through a scripted sequence of object states (drawer
openings, cover heights, button depressions, peg and block poses): every failure is committed
by a trajectory that commits it, and every success is refused by its near misses (not released,
not seated, tilted, a millimetre short). The simulator-level wiring of the same predicates into
``info`` is tested in ``test_maniskill_task_rules_sim.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from memory_manip import block_swap as BS
from memory_manip import button_lightbulb as BL
from memory_manip import find_soda as FS
from memory_manip import open_door as OD
from memory_manip import probe_insert as PI
from memory_manip import stack_lego as SL
from memory_manip import uncover_blocks as UB

EPS = 1e-4


def _episode(module, seed=0, **options):
    return module.sample_episode(np.random.default_rng(seed), options)


def _run_status(update, status, steps):
    """Feed ``update(status, x) -> (status, failed)`` a trajectory; the statuses and failure flags."""
    out, fails = [], []
    for x in steps:
        status, failed = update(status, x)
        out.append(status.tolist())
        fails.append(failed)
    return out, fails


# ------------------------------------------------------------------------------ Find-Soda
def test_find_soda_reopening_an_empty_drawer_fails():
    o, c = FS.OPEN_OPENING, FS.CLOSED_OPENING
    traj = [[0, 0, 0], [o, 0, 0], [c + EPS, 0, 0], [c, 0, 0], [o - EPS, 0, 0], [0, o, 0], [o, 0, 0]]
    statuses, fails = _run_status(FS.update_status, np.zeros(3, int), traj)
    assert statuses == [[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0], [2, 1, 0], [2, 2, 0]]
    assert fails == [False] * 6 + [True]


def test_find_soda_a_drawer_opened_but_not_shut_is_no_failure():
    o, c = FS.OPEN_OPENING, FS.CLOSED_OPENING
    _, fails = _run_status(FS.update_status, np.zeros(3, int),
                           [[o, 0, 0], [c + EPS, 0, 0], [o, 0, 0], [0.1, 0, 0]])
    assert not any(fails)


def test_find_soda_success_is_the_sodas_drawer_open():
    ep = _episode(FS, soda=1)
    assert FS.is_success([0, FS.OPEN_OPENING, 0], ep)
    assert not FS.is_success([0, FS.OPEN_OPENING - EPS, 0], ep)
    assert not FS.is_success([FS.TRAVEL, 0, FS.TRAVEL], ep)  # the empty ones
    assert FS.soda_visible([ep.front_x - EPS, 0, 0], ep) and not FS.soda_visible([ep.front_x + EPS, 0, 0], ep)


# ------------------------------------------------------------------------------ Open-Door
def test_open_door_success_is_the_unlocked_door_open():
    ep = _episode(OD, unlocked=2)
    assert OD.is_success([0, 0, OD.OPEN_ANGLE], ep)
    assert not OD.is_success([0, 0, OD.OPEN_ANGLE - EPS], ep)
    assert not OD.is_success([OD.MAX_ANGLE, OD.MAX_ANGLE, 0], ep)
    np.testing.assert_array_equal(OD.door_limits(ep), [[0, 0], [0, 0], [0, OD.MAX_ANGLE]])


def test_open_door_progress_is_the_unlocked_doors_share_of_the_success_angle():
    ep = _episode(OD, unlocked=2)
    assert OD.measure_progress([OD.MAX_ANGLE, OD.MAX_ANGLE, 0.0], ep) == {"door_opening": 0.0}
    assert OD.measure_progress([0, 0, OD.OPEN_ANGLE / 4], ep)["door_opening"] == pytest.approx(0.25)
    assert OD.measure_progress([0, 0, OD.OPEN_ANGLE - EPS], ep)["door_opening"] < 1.0
    assert OD.measure_progress([0, 0, OD.MAX_ANGLE], ep) == {"door_opening": 1.0}
    assert OD.measure_progress([0, 0, -0.01], ep) == {"door_opening": 0.0}


def test_open_door_counts_each_entry_into_a_handle_and_the_locked_rehooks():
    ep = _episode(OD, unlocked=2)
    closed = np.zeros(3)
    hook0 = OD.hook_position(ep, 0)
    inside = OD.in_handles(hook0, closed, ep)
    assert inside.tolist() == [True, False, False]
    # the region's edge belongs to it (a layout where a TCP exactly IN_HANDLE_RADIUS from the
    # hook is a float: x = 0.046 - 0.02); beyond it, above it, and the approach are outside
    edge_ep = OD.OpenDoorEpisode(0.07, 0.0, 2)
    edge = OD.hook_position(edge_ep, 0) - [OD.IN_HANDLE_RADIUS, 0, 0]
    assert np.linalg.norm(edge[:2] - OD.hook_position(edge_ep, 0)[:2]) == OD.IN_HANDLE_RADIUS
    assert OD.in_handles(edge, closed, edge_ep).tolist() == [True, False, False]
    assert not OD.in_handles(edge - [EPS, 0, 0], closed, edge_ep).any()
    assert OD.in_handles(hook0 + [0, OD.IN_HANDLE_RADIUS - EPS, OD.IN_HANDLE_DZ - EPS], closed, ep)[0]
    assert not OD.in_handles(hook0 + [0, 0, OD.IN_HANDLE_DZ + EPS], closed, ep)[0]
    assert not OD.in_handles(hook0 - [0, 0, OD.IN_HANDLE_DZ + EPS], closed, ep)[0]
    assert not OD.in_handles(hook0 + [0, 0, OD.APPROACH_DZ], closed, ep).any()
    # the unlocked door's handle moves with its door: the hand that swings it stays in it
    swung = np.array([0.0, 0.0, 0.8])
    assert OD.in_handles(OD.hook_position(ep, 2, 0.8), swung, ep).tolist() == [False, False, True]
    assert not OD.in_handles(OD.hook_position(ep, 2, 0.0), swung, ep)[2]
    # pull door 0, leave, pull door 1, come back to door 0, then open door 2
    above = hook0 + [0, 0, OD.APPROACH_DZ]
    path = [above, hook0, hook0, above, OD.hook_position(ep, 1), above, hook0, hook0, above,
            OD.hook_position(ep, 2)]
    visits, now = np.zeros(3, int), np.zeros(3, bool)
    seen = []
    for p in path:
        visits, now = OD.update_handle_visits(visits, now, OD.in_handles(p, closed, ep))
        seen.append(visits.tolist())
    assert seen[2] == [1, 0, 0] and seen[4] == [1, 1, 0] and seen[-1] == [2, 1, 1]
    assert OD.measure_handle_visits(visits, ep) == {"locked_tried": 2.0, "locked_rehooks": 1.0}
    # the unlocked door's own visits are no rehook of a locked one
    assert OD.measure_handle_visits([0, 0, 3], ep) == {"locked_tried": 0.0, "locked_rehooks": 0.0}


# ------------------------------------------------------------------------------ Block-Swap
def _block_swap(red_on_a):
    ep = _episode(BS, red_on_a=red_on_a)
    z = BS.CUBE_HALF
    red_t = np.array([*ep.slot_xy(BS.target_slot(ep, "red")), z])
    blue_t = np.array([*ep.slot_xy(BS.target_slot(ep, "blue")), z])
    return ep, red_t, blue_t


@pytest.mark.parametrize("red_on_a", [0, 1])
def test_block_swap_success_needs_both_swapped_and_let_go(red_on_a):
    ep, red, blue = _block_swap(red_on_a)
    assert ep.start_slot("red") == (0 if red_on_a else 1) and ep.start_slot("blue") == (1 if red_on_a else 0)
    w = BS.RELEASED_WIDTH
    assert BS.is_success(red, blue, w, ep)
    assert not BS.is_success(red, blue, w - EPS, ep)  # still holding a cube
    assert not BS.is_success(blue, red, w, ep)  # each cube where it started: not swapped
    near = np.array([BS.PLACE_TOL + EPS, 0, 0])
    assert BS.is_success(red + near - 2 * EPS * np.array([1, 0, 0]), blue, w, ep)
    assert not BS.is_success(red + near, blue, w, ep)
    assert not BS.is_success(red, blue - near, w, ep)
    lifted = np.array([0, 0, 0.01 + EPS])
    assert not BS.is_success(red + lifted, blue, w, ep)  # a cube held above its place
    assert not BS.is_success(red, blue + lifted, w, ep)
    buffer = np.array([*ep.slot_xy(2), BS.CUBE_HALF])
    assert not BS.is_success(red, buffer, w, ep)


@pytest.mark.parametrize("red_on_a", [0, 1])
def test_block_swap_progress_follows_the_plan_park_place_place(red_on_a):
    ep, red_target, blue_target = _block_swap(red_on_a)
    a, b, buffer = (np.array([*ep.slot_xy(i), BS.CUBE_HALF]) for i in range(3))
    # the cube on A goes to the buffer, the one on B to A, then the first from the buffer to B
    first, second = ("red", "blue") if red_on_a else ("blue", "red")
    targets = {"red": red_target, "blue": blue_target}
    np.testing.assert_array_equal(targets[first], b)
    np.testing.assert_array_equal(targets[second], a)

    def measure(first_pos, second_pos):
        poses = {first: first_pos, second: second_pos}
        return BS.measure_progress(poses["red"], poses["blue"], ep)

    lifted = np.array([0, 0, 0.01 + EPS])
    assert measure(a, b) == {"parked": 0.0, "blocks_placed": 0.0}
    assert measure(buffer + lifted, b) == {"parked": 0.0, "blocks_placed": 0.0}  # still carried
    assert measure(buffer, b) == {"parked": 1.0, "blocks_placed": 0.0}
    assert measure(buffer, a) == {"parked": 1.0, "blocks_placed": 1.0}  # the second cube on A
    assert measure(b, a) == {"parked": 0.0, "blocks_placed": 2.0}
    near = np.array([0, BS.PLACE_TOL + EPS, 0])
    assert measure(b + near, a) == {"parked": 0.0, "blocks_placed": 1.0}
    assert measure(buffer + near, a) == {"parked": 0.0, "blocks_placed": 1.0}
    assert measure(a, buffer) == {"parked": 0.0, "blocks_placed": 0.0}  # the wrong cube parked


def test_block_swap_a_cube_off_the_table_is_the_failure():
    on = np.array([0.0, 0.0, BS.CUBE_HALF])
    assert not BS.is_failure(on, on)
    assert not BS.is_failure(on, [0, 0, -0.02 + EPS])
    assert BS.is_failure([0, 0, -0.02 - EPS], on) and BS.is_failure(on, [0, 0, -0.5])


# ------------------------------------------------------------------------------ Uncover-Blocks
def test_uncover_relifting_a_put_back_cover_fails():
    up, down = UB.LIFTED_Z, UB.PUT_BACK_Z
    traj = [[0, 0, 0], [up - EPS, 0, 0], [up, 0, 0], [down + EPS, 0, 0], [down, 0, 0],
            [up - EPS, 0, 0], [0, up, 0], [up, 0, 0]]
    statuses, fails = _run_status(UB.update_status, np.zeros(3, int), traj)
    assert statuses == [[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0],
                        [2, 1, 0], [2, 2, 0]]
    assert fails == [False] * 7 + [True]


def test_uncover_success_is_the_block_uncovered():
    ep = _episode(UB, block=0)
    block = UB.block_position(ep)
    covers = np.array([[*UB.cover_xy(ep, k), 0.0] for k in range(UB.N_COVERS)])
    assert not UB.is_success(block, covers)  # under its cover
    lifted = covers.copy()
    clear = block[2] + UB.BLOCK_HALF + 0.01
    lifted[0, 2] = clear - EPS
    assert not UB.is_success(block, lifted)  # lifted, but not past the block's top
    lifted[0, 2] = clear + EPS
    assert UB.is_success(block, lifted)
    aside = covers.copy()
    aside[0, 1] += UB.COVER_HALF[1] - EPS  # slid, still over the block
    assert not UB.is_success(block, aside)
    aside[0, 1] += 2 * EPS
    assert UB.is_success(block, aside)
    others = covers.copy()
    others[1:, 2] = 0.2  # the empty covers lifted: the block stays hidden
    assert not UB.is_success(block, others)


# ------------------------------------------------------------------------------ Button-Lightbulb
def _button_episode():
    ep = _episode(BL, red=0, mapping=[1, 0, 2])
    assert ep.target_button == 1  # button 1 lights bulb 0, the red-base one
    return ep


def _press(ep, presses):
    """Run update_progress over depressions; statuses, held counters and failure flags."""
    status, held = np.zeros(3, int), np.zeros(3, int)
    out = []
    for d in presses:
        status, held, failed = BL.update_progress(status, held, ep, np.asarray(d, float))
        out.append((status.tolist(), held.tolist(), failed))
    return out


def test_button_lights_the_bulb_wired_to_it():
    ep = _button_episode()
    p = BL.PRESS_DEPTH
    assert BL.lit_bulbs(ep, [0, p, 0]).tolist() == [True, False, False]
    assert BL.lit_bulbs(ep, [p, 0, p - EPS]).tolist() == [False, True, False]
    assert not BL.lit_bulbs(ep, [p - EPS] * 3).any()


def test_button_repressing_a_probed_wrong_button_fails():
    ep = _button_episode()
    p, r = BL.PRESS_DEPTH, BL.RELEASED_DEPTH
    out = _press(ep, [[p, 0, 0], [p, 0, 0], [r + EPS, 0, 0], [r, 0, 0], [0, 0, 0], [p, 0, 0]])
    assert [s for s, _, _ in out] == [[1, 0, 0]] * 3 + [[2, 0, 0]] * 3
    assert [h[0] for _, h, _ in out] == [1, 2, 0, 0, 0, 1]
    assert [f for _, _, f in out] == [False] * 5 + [True]


def test_button_repressing_the_target_after_its_probe_is_no_failure():
    ep = _button_episode()
    p = BL.PRESS_DEPTH
    out = _press(ep, [[0, p, 0], [0, 0, 0], [0, p, 0], [0, p, 0]])
    assert not any(f for _, _, f in out) and out[-1][0][1] == BL.PROBED


def test_button_success_is_a_long_press_of_the_target():
    ep = _button_episode()
    p = BL.PRESS_DEPTH
    n = BL.ACTIVATE_STEPS
    held = _press(ep, [[0, p, 0]] * (n - 1) + [[0, 0, 0]] + [[0, p, 0]] * (n - 1))[-1][1]
    assert not BL.is_success(ep, held)  # two presses one step short each
    held = _press(ep, [[0, p, 0]] * n)[-1][1]
    assert held[1] == n and BL.is_success(ep, held)
    held = _press(ep, [[p, 0, p]] * (n + 5))[-1][1]
    assert not BL.is_success(ep, held)  # long presses of the wrong buttons



def test_button_memory_targets_say_which_probes_were_wrong():
    """``known_wrong``: probed (pressed and released) and not the red bulb's button; a button
    only pressed, or the red bulb's button probed, is not; ``red_found``: the latter."""
    ep = _button_episode()  # target button 1
    assert ep.target_button == 1
    vec = ep.to_vector()
    u, d, pr = BL.UNTOUCHED, BL.DOWN_FIRST, BL.PROBED
    status = np.array([[u, u, u], [pr, u, u], [pr, d, u], [pr, pr, u], [pr, pr, d], [pr, pr, pr]])
    out = BL.ButtonLightbulbRules.derived_memory_targets(
        {"status": status.astype(np.float64), "episode": np.tile(vec, (len(status), 1))})
    assert out["known_wrong"].tolist() == [[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0],
                                           [1, 0, 1]]
    assert out["red_found"][:, 0].tolist() == [0, 0, 0, 1, 1, 1]
    other = BL.ButtonLightbulbEpisode(ep.panel_x, ep.center_y, ep.mapping[2], ep.mapping)
    out = BL.ButtonLightbulbRules.derived_memory_targets(
        {"status": status[-1:].astype(np.float64), "episode": other.to_vector()[None]})
    assert out["known_wrong"].tolist() == [[1, 1, 0]] and out["red_found"].tolist() == [[1]]

# ------------------------------------------------------------------------------ Probe-Insert
def _peg_in(ep, k, bottom):
    return np.array([*PI.hole_xy(ep, k), bottom + PI.PEG_HALF[2]])


def test_probe_insert_reprobing_a_left_hole_fails():
    ep = _episode(PI, deep=2)
    high = PI.CARRY_BOTTOM
    traj = [_peg_in(ep, 0, high), _peg_in(ep, 0, PI.ENTERED_BOTTOM + EPS), _peg_in(ep, 0, PI.SHALLOW_FLOOR),
            _peg_in(ep, 0, PI.LEFT_BOTTOM - EPS), _peg_in(ep, 0, PI.ENTERED_BOTTOM - EPS),
            _peg_in(ep, 0, PI.LEFT_BOTTOM + EPS), _peg_in(ep, 1, high), _peg_in(ep, 0, PI.SHALLOW_FLOOR)]
    statuses, fails = _run_status(lambda s, p: PI.update_status(s, ep, p), np.zeros(3, int), traj)
    assert statuses == [[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0],
                        [2, 0, 0], [2, 0, 0]]
    assert fails == [False] * 7 + [True]


def test_probe_insert_moving_to_another_hole_leaves_the_first():
    ep = _episode(PI, deep=2)
    traj = [_peg_in(ep, 0, PI.SHALLOW_FLOOR), _peg_in(ep, 1, PI.SHALLOW_FLOOR)]
    statuses, fails = _run_status(lambda s, p: PI.update_status(s, ep, p), np.zeros(3, int), traj)
    assert statuses == [[1, 0, 0], [2, 1, 0]] and not any(fails)
    assert PI.hole_under_peg(ep, _peg_in(ep, 1, 0.1)) == 1
    off = _peg_in(ep, 1, 0.1) + [0, PI.HOLE_HALF + EPS, 0]
    assert PI.hole_under_peg(ep, off) == -1


def test_probe_insert_success_is_full_depth_in_the_deep_hole():
    ep = _episode(PI, deep=1)
    assert PI.is_success(ep, _peg_in(ep, 1, PI.INSERTED_BOTTOM - EPS))
    assert not PI.is_success(ep, _peg_in(ep, 1, PI.INSERTED_BOTTOM + EPS))  # not in far enough
    assert not PI.is_success(ep, _peg_in(ep, 0, PI.DEEP_FLOOR))  # a shallow hole's place
    np.testing.assert_array_equal(PI.hole_floors(ep), [PI.SHALLOW_FLOOR, PI.DEEP_FLOOR, PI.SHALLOW_FLOOR])


# ------------------------------------------------------------------------------ Stack-Lego
def _tilt_quat(deg):
    a = np.deg2rad(deg) / 2
    return np.array([np.cos(a), np.sin(a), 0.0, 0.0])  # about the x axis


def _stack_poses(ep, seated_pos, quat=None):
    poses = np.zeros((2, 7))
    for k in range(2):
        poses[k, :3] = [*SL.block_spot(ep, k), 0.0]
        poses[k, 3] = 1.0
    poses[ep.good, :3] = seated_pos
    if quat is not None:
        poses[ep.good, 3:] = quat
    return poses


def test_stack_lego_success_and_its_near_misses():
    ep = _episode(SL, good=1)
    seat = np.array([*SL.base_xy(ep), SL.BASE_TOP])
    w = SL.RELEASED_WIDTH
    assert SL.is_success(ep, _stack_poses(ep, seat), w)
    assert not SL.is_success(ep, _stack_poses(ep, seat), w - EPS)  # not released
    assert not SL.is_success(ep, _stack_poses(ep, seat + [0, 0, SL.SEATED_TOL + EPS]), w)  # not seated
    assert SL.is_success(ep, _stack_poses(ep, seat + [0, 0, SL.SEATED_TOL - EPS]), w)
    assert not SL.is_success(ep, _stack_poses(ep, seat + [SL.CENTRED_TOL + EPS, 0, 0]), w)  # off centre
    assert SL.is_success(ep, _stack_poses(ep, seat + [0, SL.CENTRED_TOL - EPS, 0]), w)
    assert not SL.is_success(ep, _stack_poses(ep, seat, _tilt_quat(6.5)), w)  # tipped
    assert SL.is_success(ep, _stack_poses(ep, seat, _tilt_quat(5.5)), w)
    wrong = np.zeros((2, 7))
    wrong[:, 3] = 1.0
    wrong[0, :3] = seat  # the solid block on the base
    wrong[1, :3] = [*SL.block_spot(ep, 1), 0.0]
    assert not SL.is_success(ep, wrong, w)


def test_stack_lego_retrying_the_returned_block_fails():
    ep = _episode(SL, good=1)
    spot = np.array([*SL.block_spot(ep, 0), 0.0])
    on_base = np.array([*SL.base_xy(ep), SL.ON_BASE_Z - EPS])

    def poses(p0):
        out = np.zeros((2, 7))
        out[:, 3] = 1.0
        out[0, :3] = p0
        out[1, :3] = [*SL.block_spot(ep, 1), 0.0]
        return out

    traj = [spot, spot + [0, 0, 0.1], on_base + [0, 0, 2 * EPS], on_base, spot + [0, 0, 0.05],
            spot + [SL.BACK_TOL + EPS, 0, 0], spot + [0, SL.BACK_TOL - EPS, 0], on_base + [0, 0, 0.05],
            on_base]
    statuses, fails = _run_status(lambda s, p: SL.update_status(s, ep, poses(p)), np.zeros(2, int), traj)
    assert [s[0] for s in statuses] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert fails == [False] * 8 + [True]
    assert SL.on_base(ep, on_base) and not SL.on_base(ep, on_base + [SL.BASE_HALF[0] + EPS, 0, 0])


# ------------------------------------------------------------------------------ boundaries and types
def test_thresholds_are_strict():
    """On a threshold exactly is on the failing side of it (the definitions say "below" and
    "within"); the positions are built so that the distances are exact in floating point."""
    ep = FS.FindSodaEpisode(front_x=0.25, center_y=0.0, soda=0)
    assert not FS.soda_visible([0.25, 0.0, 0.05], ep)
    on = [0.0, 0.0, BS.CUBE_HALF]
    assert not BS.is_failure(on, [0.0, 0.0, -0.02])
    sl = SL.StackLegoEpisode(row_x=0.0, base_y=0.0, good=1)
    assert not SL.on_base(sl, [SL.BASE_HALF[0], 0.0, 0.0])
    assert not SL.on_base(sl, [0.0, 0.0, SL.ON_BASE_Z])
    assert SL.on_base(sl, [0.0, 0.0, 0.0])
    spot = SL.block_spot(sl, 0)  # (0, -0.13)

    def returned(p0):
        poses = np.zeros((2, 7))
        poses[:, 3] = 1.0
        poses[0, :3] = p0
        poses[1, :3] = [*SL.block_spot(sl, 1), 0.0]
        return SL.update_status(np.array([SL.TRIED, 0]), sl, poses)[0][0]

    assert returned([spot[0] + SL.BACK_TOL, spot[1], 0.0]) == SL.TRIED
    assert returned([spot[0], spot[1], 0.005]) == SL.TRIED
    assert returned([spot[0], spot[1], 0.0]) == SL.RETURNED


def test_statuses_and_lit_bulbs_have_their_types():
    """Progress comes back as int64 statuses (whatever the caller kept, e.g. the float vector of
    a saved state) and the bulbs as booleans."""
    assert FS.update_status(np.zeros(3), np.zeros(3))[0].dtype == np.int64
    assert UB.update_status(np.zeros(3), np.zeros(3))[0].dtype == np.int64
    pi = _episode(PI, deep=0)
    assert PI.update_status(np.zeros(3), pi, _peg_in(pi, 0, 0.1))[0].dtype == np.int64
    sl = _episode(SL, good=0)
    poses = np.zeros((2, 7))
    poses[:, 3] = 1.0
    assert SL.update_status(np.zeros(2), sl, poses)[0].dtype == np.int64
    bl = _button_episode()
    status, held, _ = BL.update_progress(np.zeros(3), np.zeros(3), bl, np.zeros(3))
    assert status.dtype == np.int64 and held.dtype == np.int64
    assert BL.lit_bulbs(bl, [0, BL.PRESS_DEPTH, 0]).dtype == np.bool_


@pytest.mark.parametrize("rules, name, statuses", [
    (FS.FindSodaRules, "drawers_opened", [FS.OPENED, FS.CLOSED_AGAIN]),
    (UB.UncoverBlocksRules, "covers_lifted", [UB.LIFTED, UB.PUT_BACK]),
    (BL.ButtonLightbulbRules, "buttons_probed", [BL.DOWN_FIRST, BL.PROBED]),
    (PI.ProbeInsertRules, "holes_probed", [PI.PROBED, PI.LEFT]),
    (SL.StackLegoRules, "blocks_tried", [SL.TRIED, SL.RETURNED]),
])
def test_search_progress_counts_the_alternatives_tried_in_any_later_status(rules, name, statuses):
    task = rules.__new__(rules)  # the rules alone: progress reads nothing from a simulator
    n = task.N_SEARCH
    task.status = np.zeros(n, dtype=np.int64)
    assert task.progress() == {name: 0.0}
    for later in statuses:
        task.status = np.zeros(n, dtype=np.int64)
        task.status[n - 1] = later
        assert task.progress() == {name: 1.0}
    task.status = np.array([statuses[-1]] * (n - 1) + [statuses[0]])
    assert task.progress() == {name: float(n)}


def _quat_with_up_cos(c):
    """A quaternion (tilted about x) whose ``up_cos`` is exactly ``c``: the float nearest the
    exact tilt, moved ulp by ulp until ``up_cos`` lands on ``c``."""
    x0 = np.sqrt((1 - c) / 2)
    w = np.sqrt(1 - x0 * x0)
    for i in range(4096):
        for x in (x0 + i * np.spacing(x0), x0 - i * np.spacing(x0)):
            if SL.up_cos([w, x, 0.0, 0.0]) == c:
                return np.array([w, x, 0.0, 0.0])
    raise AssertionError(f"no float quaternion near the tilt with up_cos == {c}")


def test_success_thresholds_are_strict():
    """Exactly on a tolerance is outside it: a block exactly 4 mm low, exactly 12 mm off centre
    or tilted exactly 6 degrees is not seated, and a cover whose footprint or rim ends exactly at
    the block does not hide it (the predicates use strict comparisons; a `<=` would count these)."""
    sl = SL.StackLegoEpisode(row_x=0.0, base_y=0.0, good=0)
    w = SL.RELEASED_WIDTH

    def seated(p, quat=(1.0, 0.0, 0.0, 0.0)):
        poses = np.zeros((2, 7))
        poses[:, 3] = 1.0
        poses[0, :3] = p
        poses[0, 3:] = quat
        poses[1, :3] = [*SL.block_spot(sl, 1), 0.0]
        return SL.is_success(sl, poses, w)

    assert seated([0.0, 0.0, SL.BASE_TOP]) and not seated([SL.CENTRED_TOL, 0.0, SL.BASE_TOP])
    low = SL.BASE_TOP - SL.SEATED_TOL  # exact: the difference of the two floats is SEATED_TOL
    assert abs(low - SL.BASE_TOP) == SL.SEATED_TOL
    assert seated([0.0, 0.0, low + EPS]) and not seated([0.0, 0.0, low])
    tilt = _quat_with_up_cos(SL.UPRIGHT_COS)
    assert not seated([0.0, 0.0, SL.BASE_TOP], tilt)
    assert seated([0.0, 0.0, SL.BASE_TOP], [tilt[0], tilt[1] * 0.99, 0.0, 0.0])
    ub = UB.UncoverBlocksEpisode(row_x=0.0, center_y=0.0, block=1)
    block = np.array([0.0, 0.0, UB.BLOCK_HALF])
    assert UB.block_visible(block, [[UB.COVER_HALF[0], 0.0, 0.0]])  # the rim's edge exactly on it
    assert not UB.block_visible(block, [[UB.COVER_HALF[0] - EPS, 0.0, 0.0]])
    rim = block[2] + UB.BLOCK_HALF + 0.01
    assert UB.block_visible(block, [[0.0, 0.0, rim]]) and not UB.block_visible(block, [[0.0, 0.0, rim - EPS]])
    assert UB.cover_xy(ub, 1).tolist() == [0.0, 0.0]


def _z_with_bottom(b):
    """A peg centre height whose ``peg_bottom`` is exactly ``b`` (ulp by ulp from the nearest)."""
    z0 = b + PI.PEG_HALF[2]
    for i in range(4096):
        for z in (z0 + i * np.spacing(z0), z0 - i * np.spacing(z0)):
            if PI.peg_bottom([0.0, 0.0, z]) == b:
                return z
    raise AssertionError(f"no float height with peg_bottom == {b}")


def test_block_swap_and_probe_insert_thresholds_are_strict():
    """Exactly on a tolerance is outside it: a cube exactly 25 mm from its target place or
    exactly 1 cm above resting height is not placed; a peg exactly on a hole's edge is over no
    hole; a peg end exactly at the inserted, entered or left height has not crossed it."""
    bs = BS.BlockSwapEpisode(slots=((0.0, 0.0), (0.0, 0.1), (0.0, -0.1)), red_on_a=1)
    red_at, blue_at = bs.slot_xy(1), bs.slot_xy(0)  # each on the other's start
    assert BS.target_slot(bs, "red") == 1 and BS.target_slot(bs, "blue") == 0
    w, rest = BS.RELEASED_WIDTH, BS.CUBE_HALF

    def placed(red_dx, red_z):
        return BS.is_success([red_at[0] + red_dx, red_at[1], red_z], [*blue_at, rest], w, bs)

    assert placed(0.0, rest) and placed(BS.PLACE_TOL - EPS, rest)
    assert np.linalg.norm([BS.PLACE_TOL, 0.0]) == BS.PLACE_TOL and not placed(BS.PLACE_TOL, rest)
    high = rest + 0.01
    assert placed(0.0, high - EPS) and not placed(0.0, high)

    pi = PI.ProbeInsertEpisode(fixture_x=0.0, fixture_y=0.0, peg_x=0.0, peg_y=-0.15, deep=1)
    assert PI.hole_xy(pi, 1).tolist() == [0.0, 0.0]
    z = _z_with_bottom(PI.INSERTED_BOTTOM)
    assert PI.hole_under_peg(pi, [PI.HOLE_HALF - EPS, 0.0, z]) == 1
    assert PI.hole_under_peg(pi, [PI.HOLE_HALF, 0.0, z]) == -1
    assert PI.hole_under_peg(pi, [0.0, PI.HOLE_HALF, z]) == -1
    assert not PI.is_success(pi, [0.0, 0.0, z]) and PI.is_success(pi, [0.0, 0.0, z - EPS])
    untouched = np.zeros(3, np.int64)  # (no float height puts the end exactly at ENTERED_BOTTOM)
    z = PI.ENTERED_BOTTOM + PI.PEG_HALF[2]
    assert PI.update_status(untouched, pi, [0.0, 0.0, z + EPS])[0].tolist() == [0, 0, 0]
    assert PI.update_status(untouched, pi, [0.0, 0.0, z - EPS])[0].tolist() == [0, PI.PROBED, 0]
    z = _z_with_bottom(PI.LEFT_BOTTOM)
    probed = np.array([0, PI.PROBED, 0])
    assert PI.update_status(probed, pi, [0.0, 0.0, z])[0].tolist() == [0, PI.PROBED, 0]
    assert PI.update_status(probed, pi, [0.0, 0.0, z + EPS])[0].tolist() == [0, PI.LEFT, 0]


def test_up_cos_is_the_tilt_of_the_z_axis_about_any_axis_and_for_any_quaternion_norm():
    """``up_cos`` is cos(tilt) for a tilt about x or y, ignores the quaternion's norm, and
    computes in float64 whatever the input's dtype (a float32 pose gives the float64 answer)."""
    for theta in (0.1, 0.5, 1.2):
        c, s = np.cos(theta / 2), np.sin(theta / 2)
        for q in ([c, s, 0.0, 0.0], [c, 0.0, s, 0.0], [c, s / np.sqrt(2), s / np.sqrt(2), 0.0]):
            assert SL.up_cos(q) == pytest.approx(np.cos(theta), abs=1e-12)
            assert SL.up_cos(2.5 * np.asarray(q)) == pytest.approx(np.cos(theta), abs=1e-12)
        assert SL.up_cos([c, 0.0, 0.0, s]) == pytest.approx(1.0)  # a turn about z tilts nothing
    q32 = np.array([0.9, 0.31, -0.27, 0.11], np.float32)
    assert SL.up_cos(q32) == SL.up_cos(q32.astype(np.float64))

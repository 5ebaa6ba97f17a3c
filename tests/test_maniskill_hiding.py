"""Memory-Manip-Bench: no observation shows a task's hidden variable, and every task's evidence is in view.

Hiding: for a seed, the task is reset with every value of its hidden variable (for Block-Swap: the
very same mid-task scene, first cube in the buffer, is put into episodes whose place A lies
elsewhere) and everything a policy could see is compared, at that point and after the robot has
held still for 15 steps: the state observation, the proprioception and both cameras' images.
At the hiding point everything must be identical, bit for bit. After the hold, state entries
must agree to 1 micrometre (:data:`STATE_ATOL`): the only differences seen are PhysX solver
residue of about 2e-8 m (a closed drawer carrying the soda sits 19 nm further out than an empty
one), thousands of times below a pixel's footprint on the table (~3 mm). That residue can put a
drawer's edge on the other side of a pixel centre: after the hold, an image may differ in at
most :data:`EDGE_PIXELS` pixels, and only by an edge shift (each such pixel's colour is one of
its neighbours' in the other image; seen once in 20 seeds x 3 values x 2 cameras of Find-Soda).
A hidden object showing through a gap brings a new colour and always fails.

Evidence: where an attempt can succeed or fail, the first attempt's decisive moment (an opened
drawer, a lifted cover, a probe, a push into a hole, a loosened grip, a pulled handle) is
rendered once with the first choice right and once wrong; at least one camera must show the
difference at the default 128 x 128 resolution.

The default run checks 3 seeds per task (about 1.5 min on 2 cores for the seven tasks); ``-m slow``
checks 20 (about 8 min).
"""

from __future__ import annotations

import numpy as np
import pytest

maniskill_tasks = pytest.importorskip("maniskill_tasks")
from memory_manip import block_swap as BS  # noqa: E402
from memory_manip import checks  # noqa: E402
from memory_manip import (  # noqa: E402
    button_lightbulb, find_soda, open_door, probe_insert, stack_lego, uncover_blocks,
)

DEFINITIONS = {
    "MemoryManip/FindSoda-v1": find_soda,
    "MemoryManip/OpenDoor-v1": open_door,
    "MemoryManip/BlockSwap-v1": BS,
    "MemoryManip/UncoverBlocks-v1": uncover_blocks,
    "MemoryManip/ButtonLightbulb-v1": button_lightbulb,
    "MemoryManip/ProbeInsert-v1": probe_insert,
    "MemoryManip/StackLego-v1": stack_lego,
}
TASKS = list(DEFINITIONS)
STATE_ATOL = 1e-6
EDGE_PIXELS = 4
#: evidence: at least this many pixels change by more than 60 grey levels in some camera
EVIDENCE_PIXELS = 30


@pytest.fixture(scope="module")
def envs():
    made = {}
    yield made
    for e in made.values():
        e.close()


def _env(envs, task):
    if task not in envs:
        envs[task] = maniskill_tasks.make_env(task, obs_mode="state", ignore_terminations=True)
    return envs[task]


def _assert_hidden(env, task, seeds):
    definition = DEFINITIONS[task]
    for seed in seeds:
        res = checks.hiding_views(env, definition, seed, make_expert=maniskill_tasks.make_expert)
        assert len(res) == len(definition.hidden_options(env.unwrapped.episode)) >= 2
        for opt, views in res[1:]:
            (first, held), (first_b, held_b) = res[0][1], views
            diff = checks.view_differences(first, first_b)
            assert not diff, f"{task} seed {seed}: {opt} differs from {res[0][0]} at the hiding point: {diff}"
            diff = checks.view_differences(held, held_b, obs_atol=STATE_ATOL, edge_pixels=EDGE_PIXELS)
            assert not diff, f"{task} seed {seed}: {opt} differs from {res[0][0]} after the hold: {diff}"
        if definition is BS:
            # the aliasing: the same picture, but the cube on B must go to a different place
            places = [np.asarray(opt["slots"])[0] for opt, _ in res]
            assert min(np.linalg.norm(p - places[0]) for p in places[1:]) > BS.PLACE_TOL


@pytest.mark.parametrize("task", TASKS)
def test_hidden_variable_is_hidden(envs, task):
    _assert_hidden(_env(envs, task), task, seeds=range(3))


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_hidden_variable_is_hidden_20_seeds(envs, task):
    _assert_hidden(_env(envs, task), task, seeds=range(20))


def test_the_check_sees_a_visible_difference(envs):
    """Not vacuous: Block-Swap's colours swapped at reset (visible) are reported, in the state and both cameras."""
    env = _env(envs, "MemoryManip/BlockSwap-v1")
    env.reset(seed=0, options={"red_on_a": 0})
    a = checks.look(env)
    env.reset(seed=0, options={"red_on_a": 1})
    b = checks.look(env)
    diff = checks.view_differences(a, b, obs_atol=STATE_ATOL, edge_pixels=EDGE_PIXELS)
    assert {"obs/state", "camera/third_rgb", "camera/wrist_rgb"} <= set(diff)
    assert "obs/proprio" not in diff


def test_edge_shift_tolerance_refuses_new_colours():
    """A pixel may flip to a neighbour's colour (an edge moved); a colour from nowhere (a can seen
    through a slit, v0's Find-Soda leak) is a difference even in a single pixel."""
    img = np.zeros((8, 8, 3), np.uint8)
    img[:4] = (176, 202, 225)
    img[4:] = (140, 161, 179)
    shifted = img.copy()
    shifted[4, 3] = (176, 202, 225)
    leaked = img.copy()
    leaked[4, 3] = (200, 40, 40)
    assert not checks.view_differences({"camera/x": img}, {"camera/x": shifted}, edge_pixels=1)
    assert checks.view_differences({"camera/x": img}, {"camera/x": shifted})  # exact by default
    assert checks.view_differences({"camera/x": img}, {"camera/x": leaked}, edge_pixels=1)


def test_block_swap_places_are_unmarked(envs):
    """Mid-task, the state holds the cubes and the buffer only (no place A or B)."""
    env = _env(envs, "MemoryManip/BlockSwap-v1")
    obs, _ = env.reset(seed=1)
    ep = env.unwrapped.episode
    assert obs["state"].shape == (16,)
    np.testing.assert_allclose(obs["state"][14:], ep.slot_xy(2), atol=1e-6)


def test_render_cameras_is_the_rgb_observation():
    """The hiding and evidence checks render a state-mode env on demand: the very images of obs_mode='rgb'."""
    task = "MemoryManip/FindSoda-v1"
    rgb = maniskill_tasks.make_env(task, obs_mode="rgb")
    state = maniskill_tasks.make_env(task, obs_mode="state")
    try:
        obs, _ = rgb.reset(seed=2)
        state.reset(seed=2)
        shown = state.unwrapped.render_cameras()
        for k in ("third_rgb", "wrist_rgb"):
            np.testing.assert_array_equal(shown[k], obs[k])
    finally:
        rgb.close()
        state.close()


@pytest.mark.parametrize("task", [t for t in TASKS if DEFINITIONS[t].EVIDENCE_WAYPOINT is not None])
def test_evidence_is_in_view(envs, task):
    env = _env(envs, task)
    for seed in range(2):
        views = checks.evidence_views(env, DEFINITIONS[task], seed, maniskill_tasks.make_expert)
        shown = {k: checks.changed_pixels(views["right"][f"camera/{k}"], views["wrong"][f"camera/{k}"])
                 for k in ("third_rgb", "wrist_rgb")}
        assert max(shown.values()) >= EVIDENCE_PIXELS, f"{task} seed {seed}: changed pixels {shown}"

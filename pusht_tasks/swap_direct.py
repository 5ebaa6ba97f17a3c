"""Swap-Direct: exchange two coloured T-blocks through a buffer, fixed initial assignment."""

from __future__ import annotations

import math

import numpy as np

from pusht_tasks.base_env import MemoryTEnv
from pusht_tasks.layout import origin_from_cog, sample_agent
from pusht_tasks.render import (DARK_ORCHID, LEMON_CHIFFON, TOMATO, Scene, StaticLayer,
                                pusht_walls)

SLOT_CENTERS = ((140.0, 340.0), (372.0, 340.0))  # nominal left / right slots (centre of gravity)
SLOT_JITTER = 25.0     # each episode's slot positions: nominal +- this, per axis
ANGLE_JITTER = 0.2     # initial block angles: U(-0.2, 0.2) rad (stem pointing down)
BUFFER_CENTER = (256.0, 118.0)
BUFFER_HALF = 58.0     # the drawn buffer square's half side
SWAP_TOLERANCE = 25.0  # success: each T's centre of gravity this close to its target


class SwapDirectEnv(MemoryTEnv):
    """Exchange the places of a red and a purple T, using a buffer (``MemoryT/SwapDirect-v0``).

    Description
        Push-T dynamics with two T-blocks, told apart by colour (block 0 red, block 1 purple),
        resting in two slots at the left and right, and a free buffer area (yellow square) at the
        top. The slots are not marked: they are wherever the blocks start, jittered per episode.
        The task is to bring each block to the other's starting place; with one pusher that
        needs the buffer (red to buffer, purple to red's place, red to purple's place).
    Observation
        ``state``: ``[agent_x, agent_y, red_x, red_y, red_angle, purple_x, purple_y,
        purple_angle]`` (body origins, angles in [0, 2 pi)). Images show both blocks in colour.
    Action
        Absolute pusher target ``(x, y)`` in [0, 512]^2, as Push-T.
    Hidden state
        The starting places (the targets) of both blocks and the initial assignment (always
        red-left here); ``privileged_info()`` gives ``start_cogs``, ``targets``, ``assignment``.
    Aliasing
        Once a block has left its slot nothing marks where it was. Take two episodes that differ
        only in where the red block started (the slots are jittered by up to 25 px per axis):
        after the red block sits in the buffer, both show the same picture (same pusher, same
        purple block, red block in the buffer), but the purple block must go to two different
        places. ``tests/test_pusht_aliasing.py`` builds both.
    Success
        Both blocks' centres of gravity within 25 px of their targets (terminating); no
        orientation requirement. No failure mode. Reward: 1 on success.
    Randomization
        Slot centres: nominal ``(140, 340)`` / ``(372, 340)`` +- U(25) px per axis; block angles
        U(-0.2, 0.2); pusher uniform in the workspace, clear of both blocks. Red starts left.
    Version
        v0: 300 steps (TimeLimit).
    """

    n_blocks = 2
    shuffle = False

    def _scene_description(self) -> Scene:
        bx, by = BUFFER_CENTER
        h = BUFFER_HALF
        square = ((bx - h, by - h), (bx + h, by - h), (bx + h, by + h), (bx - h, by + h))
        return Scene(statics=pusht_walls() + [StaticLayer("poly", square, LEMON_CHIFFON)],
                     block_colors=(TOMATO, DARK_ORCHID))

    def _sample_initial(self):
        rng = self.np_random
        slots = np.array(SLOT_CENTERS) + rng.uniform(-SLOT_JITTER, SLOT_JITTER, size=(2, 2))
        angles = rng.uniform(-ANGLE_JITTER, ANGLE_JITTER, size=2)
        # assignment[i]: the slot block i starts in (0 left, 1 right)
        red_slot = int(rng.integers(2)) if self.shuffle else 0
        self._assignment = np.array([red_slot, 1 - red_slot], np.int64)
        self._start_cogs = slots[self._assignment]
        agent = sample_agent(rng, list(self._start_cogs))
        poses = [origin_from_cog(c[0], c[1], a) for c, a in zip(self._start_cogs, angles)]
        return agent, poses

    def targets(self) -> np.ndarray:
        """Target centre of gravity of each block: the other block's start, ``(2, 2)``."""
        return self._start_cogs[::-1].copy()

    def _errors(self) -> list[float]:
        t = self.targets()
        return [math.hypot(*(np.array(self.sim.block_cog(i)) - t[i])) for i in range(2)]

    def _update_task(self):
        success = max(self._errors()) < SWAP_TOLERANCE
        return float(success), success, None

    memory_slices = {"start_cogs": slice(0, 4)}  # where the two blocks started

    def _hidden_vector(self) -> np.ndarray:
        return np.concatenate([self._start_cogs.ravel(), self._assignment]).astype(np.float64)

    def _set_hidden_vector(self, vec: np.ndarray) -> None:
        self._start_cogs = vec[0:4].reshape(2, 2).copy()
        self._assignment = vec[4:6].astype(np.int64)

    def _task_progress(self) -> dict:
        # the swap's phases: red parked in the buffer, then each block in its target place
        red_parked = math.dist(self.sim.block_cog(0), BUFFER_CENTER) < SWAP_TOLERANCE
        placed = sum(e < SWAP_TOLERANCE for e in self._errors())
        return {"red_in_buffer": float(red_parked), "blocks_placed": float(placed)}

    def privileged_info(self) -> dict:
        return {"start_cogs": self._start_cogs.copy(), "targets": self.targets(),
                "assignment": self._assignment.copy(), "errors": np.array(self._errors()),
                "buffer_center": np.array(BUFFER_CENTER)}

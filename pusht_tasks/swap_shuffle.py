"""Swap-Shuffle: Swap-Direct with a random initial assignment of the two T-blocks."""

from __future__ import annotations

from pusht_tasks.swap_direct import SwapDirectEnv


class SwapShuffleEnv(SwapDirectEnv):
    """Exchange two coloured T's whose initial sides are random (``MemoryT/SwapShuffle-v0``).

    Description
        As Swap-Direct (two T-blocks, red = block 0, purple = block 1, jittered unmarked slots,
        a buffer at the top), but each episode draws which block starts on the left. The final
        picture of one episode is therefore the first picture of another.
    Observation
        ``state``: ``[agent_x, agent_y, red_x, red_y, red_angle, purple_x, purple_y,
        purple_angle]``, as Swap-Direct.
    Action
        Absolute pusher target ``(x, y)`` in [0, 512]^2, as Push-T.
    Hidden state
        The initial assignment (``privileged_info()["assignment"]``: the slot each block
        started in) and the starting places (the targets).
    Aliasing
        The expert always parks the red block first. Picture: red in the buffer, purple on the
        left, right slot empty. History A: red started left, purple started right and has
        already been moved left, so red must go right next. History B: red started right and
        purple left, purple has not moved yet, so purple must go right next. Same observation,
        different next push; on top of that, the jittered places are forgotten as in
        Swap-Direct. ``tests/test_pusht_aliasing.py`` builds both.
    Success
        Both blocks' centres of gravity within 25 px of their targets (terminating). No failure
        mode. Reward: 1 on success.
    Randomization
        As Swap-Direct, plus the red block's starting side ~ U{left, right}.
    Version
        v0: 300 steps (TimeLimit).
    """

    shuffle = True

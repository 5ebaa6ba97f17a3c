"""What a Memory-Manip-Bench task's progress measures read at the end of an expert's success,
shared by the ManiSkill and the PyBullet tests (both simulators use the same definitions)."""

from __future__ import annotations

#: the measure of each task that tries its alternatives one by one, and how many it has
TRIED = {"FindSoda": ("drawers_opened", 3), "UncoverBlocks": ("covers_lifted", 3),
         "ButtonLightbulb": ("buttons_probed", 3), "ProbeInsert": ("holes_probed", 3),
         "StackLego": ("blocks_tried", 2)}


def assert_finished(task: str, progress: dict[str, float], longest: bool = False) -> None:
    """The expert succeeded: Block-Swap has both cubes placed and none left in the buffer,
    Open-Door its unlocked door open all the way to the success angle after at most the two
    locked doors' handles, each pulled once, a search task at least the right alternative tried
    and at most all of them. ``longest``: the right alternative was the expert's last, so every
    one was tried (Open-Door: both locked handles, once each)."""
    name = task.split("/")[1].split("-")[0]
    if name == "BlockSwap":
        assert progress == {"parked": 0.0, "blocks_placed": 2.0}, progress
    elif name == "OpenDoor":
        assert set(progress) == {"door_opening", "locked_tried", "locked_rehooks"}, progress
        assert progress["door_opening"] == 1.0 and progress["locked_rehooks"] == 0.0, progress
        assert progress["locked_tried"] in ((2.0,) if longest else (0.0, 1.0, 2.0)), progress
    else:
        key, n = TRIED[name]
        assert set(progress) == {key} and (n if longest else 1) <= progress[key] <= n, progress

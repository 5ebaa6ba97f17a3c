"""Multi-Goals: push the T into three identical goal regions, each once, in any order."""

from __future__ import annotations

import math

import numpy as np

from pusht_tasks.base_env import MemoryTEnv
from pusht_tasks.layout import origin_from_cog, sample_agent
from pusht_tasks.render import LIGHT_GREEN, SLATE_GRAY, Scene, StaticLayer, pusht_walls

REGION_CENTERS = ((128.0, 136.0), (384.0, 136.0), (256.0, 376.0))
REGION_DRAW_RADIUS = 42.0
DONE_RADIUS = 30.0   # the T's centre of gravity this close to a centre completes the region
EXIT_RADIUS = 75.0   # ... and this far away has left it (re-entry after that is a failure)


class MultiGoalsEnv(MemoryTEnv):
    """Visit three identical goal regions with the T, once each (``MemoryT/MultiGoals-v0``).

    Description
        Push-T dynamics with one T-block and three identical, always-visible circular goal
        regions at fixed places (two at the top, one at the bottom centre). The T must be pushed
        into each region once, in any order, without returning to a finished one.
    Observation
        ``state``: ``[agent_x, agent_y, block_x, block_y, block_angle]`` (the Push-T layout; the
        regions are fixed and drawn in the images). No progress information.
    Action
        Absolute pusher target ``(x, y)`` in [0, 512]^2, as Push-T.
    Hidden state
        Which regions are done (and whether the T has left each one since), exposed by
        ``privileged_info()["done"]`` / ``["left"]`` / ``["order"]``.
    Aliasing
        The regions look the same before and after they are done. Take the T resting between the
        regions after history A (region 0 finished) and after history B (region 1 finished):
        pusher and T can be in the same place, so every observation mode gives the same
        observation, yet the expert must push towards region 1 or 2 after A and towards region 0
        or 2 after B (going back is a failure). ``tests/test_pusht_aliasing.py`` builds both.
    Success
        A region is done when the T's centre of gravity comes within 30 px of its centre; it is
        left once that distance exceeds 75 px. Success (terminating) when all three are done;
        re-entering a finished region that was left, before the end, terminates with
        ``info["failure"] == "repeated_goal"``. Reward: 1 for each newly finished region.
    Randomization
        T centre of gravity ~ U([150, 362]^2), at least 110 px from every region centre; angle ~
        U(-pi, pi); pusher uniform in [40, 472]^2, clear of the T.
    Version
        v0: 250 steps (TimeLimit).
    """

    def _scene_description(self) -> Scene:
        layers = pusht_walls() + [StaticLayer("disc", (cx, cy, REGION_DRAW_RADIUS), LIGHT_GREEN)
                                  for cx, cy in REGION_CENTERS]
        return Scene(statics=layers, block_colors=(SLATE_GRAY,))

    def _sample_initial(self):
        rng = self.np_random
        for _ in range(1000):
            c = rng.uniform(150.0, 362.0, size=2)
            if all(math.hypot(c[0] - x, c[1] - y) >= 110.0 for x, y in REGION_CENTERS):
                break
        angle = rng.uniform(-np.pi, np.pi)
        agent = sample_agent(rng, [c])
        return agent, [origin_from_cog(c[0], c[1], angle)]

    def _reset_progress(self) -> None:
        self._done = np.zeros(3, bool)
        self._left = np.zeros(3, bool)
        self._order = np.full(3, -1, np.int64)

    def _distances(self) -> list[float]:
        cx, cy = self.sim.block_cog(0)
        return [math.hypot(cx - x, cy - y) for x, y in REGION_CENTERS]

    def _update_task(self):
        reward, failure = 0.0, None
        for i, d in enumerate(self._distances()):
            if self._done[i]:
                if d > EXIT_RADIUS:
                    self._left[i] = True
                elif d < DONE_RADIUS and self._left[i] and not self._done.all():
                    failure = "repeated_goal"
            elif d < DONE_RADIUS:
                self._done[i] = True
                self._order[i] = int(self._done.sum()) - 1
                reward += 1.0
        return reward, bool(self._done.all()) and failure is None, failure

    memory_slices = {"done": slice(0, 3)}  # the regions done

    def _hidden_vector(self) -> np.ndarray:
        return np.concatenate([self._done, self._left, self._order]).astype(np.float64)

    def _set_hidden_vector(self, vec: np.ndarray) -> None:
        self._done = vec[0:3] > 0.5
        self._left = vec[3:6] > 0.5
        self._order = vec[6:9].astype(np.int64)

    def _task_progress(self) -> dict:
        return {"goals_done": float(self._done.sum())}

    def privileged_info(self) -> dict:
        return {"done": self._done.copy(), "left": self._left.copy(), "order": self._order.copy(),
                "region_centers": np.array(REGION_CENTERS)}

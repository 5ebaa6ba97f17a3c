"""Scripted experts for Memory-Manip-Bench: end-effector waypoints from the privileged state.

An expert reads the episode's layout and hidden variable from the environment (privileged), draws
a random search order (it never knows in advance which door/drawer is the right one: it searches
like a human demonstrator, fails visibly and never repeats an attempt), asks the task definition
for the waypoint plan and follows it closed loop on the measured TCP with
:class:`~memory_manip.common.WaypointFollower`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from memory_manip.common import WaypointFollower


class WaypointExpert:
    """Expert for every Memory-Manip-Bench task (the plan comes from the task's definition).

    Parameters
    ----------
    env : an env from :func:`maniskill_tasks.make_env` or :func:`pybullet_franka.make_env`.
    seed : seeds the search order. ``None`` (default) derives it from the episode's own random
        key, so the same env seed gives the same demonstration.
    """

    def __init__(self, env: Any, seed: int | None = None):
        self.env = env
        self.seed = seed
        self.order: np.ndarray | None = None
        self.plan: list = []
        self._follower: WaypointFollower | None = None
        self._key: int | None = None
        self._episodes = 0

    @property
    def _task(self):
        # the ManiSkill adapter holds the task as base_env; the PyBullet twin is the task itself
        u = self.env.unwrapped
        return getattr(u, "base_env", u)

    def reset(self, seed: int | None = None) -> None:
        """Plan the current episode (call after ``env.reset``; ``act`` also re-plans on a new episode).

        ``seed`` seeds this episode's search order; without it the order comes from the expert's
        ``seed`` and episode count or, failing that, from the episode's own random key.
        """
        task = self._task
        self._key = task.episode_key
        if seed is not None:
            rng = np.random.default_rng([int(seed), 0x5EA7C4])
        elif self.seed is None:
            rng = np.random.default_rng([self._key, 0x5EA7C4])
        else:
            rng = np.random.default_rng([self.seed, self._episodes])
        self._episodes += 1
        self.order = rng.permutation(task.N_SEARCH) if task.N_SEARCH else np.zeros(0, dtype=int)
        self.plan = task.expert_plan(self.order)
        self._follower = WaypointFollower(self.plan)

    @property
    def done(self) -> bool:
        """True once the whole plan has been executed."""
        return self._follower is not None and self._follower.done

    @property
    def current_label(self) -> str:
        """Label of the waypoint being followed."""
        return self._follower.current.label if self._follower is not None else ""

    def act(self, obs: dict, info: dict | None = None) -> np.ndarray:
        """7-D absolute end-effector action for ``obs`` (uses ``obs["proprio"]`` and the privileged plan)."""
        if self._follower is None or self._task.episode_key != self._key:
            self.reset()
        p = np.asarray(obs["proprio"], dtype=np.float64)
        return self._follower.act(p[:3], p[3:6])

"""Push-T: the reference task of Diffusion Policy / gym-pusht, on the shared dynamics core."""

from __future__ import annotations

import numpy as np

from pusht_tasks.base_env import MemoryTEnv
from pusht_tasks.core import PUSHT_GOAL_POSE, SUCCESS_COVERAGE, tee_coverage, tee_polygons
from pusht_tasks.render import LIGHT_GREEN, SLATE_GRAY, Scene, StaticLayer, pusht_walls


class PushTEnv(MemoryTEnv):
    """Push a T-shaped block onto a fixed T-shaped goal (``MemoryT/PushT-v0``).

    Description
        The reference Push-T (Chi et al., Diffusion Policy; packaged as gym-pusht): a kinematic
        circular pusher (r = 15) pushes a T-block (bar 120 x 30, stem 30 x 90, mass 1,
        frictionless contacts) on a 512 x 512 floor without friction and with full velocity
        damping (quasi-static). The same action sequence from the same initial state gives the
        reference's block trajectory bit for bit (pymunk 6.11.1; see :mod:`pusht_tasks.core`).
    Observation
        ``state``: ``[agent_x, agent_y, block_x, block_y, block_angle]`` float64, the block's
        body origin (centre of the bar's top edge) and its angle wrapped to [0, 2 pi), exactly the
        reference's layout. ``pixels``: (96, 96, 3) uint8 top view. ``pixels_agent_pos``:
        ``{"pixels", "agent_pos"}``.
    Action
        Absolute pusher target ``(x, y)`` in [0, 512]^2 (float), tracked by the PD law
        ``acc = 100 (target - pos) - 20 vel`` for 10 substeps of 10 ms.
    Hidden state
        None: the task is Markovian (the control baseline of Memory-T-Bench).
    Aliasing
        None by design; the current frame determines the task.
    Success
        Coverage of the goal T by the block above 0.95 (polygon intersection over goal area);
        the episode terminates there. Reward: ``clip(coverage / 0.95, 0, 1)``; ``info["coverage"]``.
    Randomization
        As the reference, from the env's RNG in this order: agent x, y ~ U{50..449}, block x, y
        ~ U{100..399}, block angle ~ U(-pi, pi); so a seed gives the reference's initial state.
        ``reset(options={"reset_to_state": [ax, ay, bx, by, angle]})`` places the bodies as the
        reference does (block position set before its angle, then one settling substep; the
        observed state therefore differs from the vector passed, exactly as in the reference).
    Version
        v0: reference dynamics and reset, 300 steps (TimeLimit).
    """

    goal_pose = PUSHT_GOAL_POSE
    legacy_placement = True

    def _scene_description(self) -> Scene:
        layers = pusht_walls()
        layers += [StaticLayer("poly", tuple(p), LIGHT_GREEN) for p in tee_polygons(*self.goal_pose)]
        return Scene(statics=layers, block_colors=(SLATE_GRAY,))

    def _sample_initial(self):
        rng = self.np_random
        state = np.array([rng.integers(50, 450), rng.integers(50, 450), rng.integers(100, 400),
                          rng.integers(100, 400), rng.uniform(-np.pi, np.pi)])
        self._initial_vector = state
        return state[:2], [state[2:5]]

    def _coverage(self) -> float:
        return tee_coverage(self.sim.block_pose(0), self.goal_pose)

    def _update_task(self):
        cov = self._coverage()
        self._last_coverage = cov
        return float(np.clip(cov / SUCCESS_COVERAGE, 0.0, 1.0)), cov > SUCCESS_COVERAGE, None

    def _reset_progress(self) -> None:
        self._last_coverage = self._coverage()

    def _extra_info(self) -> dict:
        return {"coverage": float(self._last_coverage)}

    def privileged_info(self) -> dict:
        return {"goal_pose": np.array(self.goal_pose), "coverage": float(self._last_coverage)}

    def _task_progress(self) -> dict:
        return {"coverage": float(self._last_coverage)}

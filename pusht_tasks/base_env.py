"""The Gymnasium base class every Memory-T-Bench task derives from.

It owns what the tasks share: the :class:`~pusht_tasks.core.Sim`, the observation modes
(``state``, ``keypoints``, ``pixels``, ``pixels_agent_pos``), rendering, the full-state accessors used to prove
exact replay (``get_state`` / ``set_state``) and the ``info`` keys. A task adds its layout, its
initial-state distribution, its hidden variable and its success / failure predicates.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pusht_tasks.core import WORKSPACE, Sim, StaticBox, tee_polygons
from pusht_tasks.render import Renderer, Scene

OBS_MODES = ("state", "keypoints", "pixels", "pixels_agent_pos")
KEYPOINTS_PER_BLOCK = 8  # the four corners of the T's bar and of its stem
NEAR_WALL_PX = 20.0      # a T corner closer than this to the boundary is "at a wall"


class MemoryTEnv(gym.Env):
    """Base class of the Memory-T-Bench tasks (not registered itself).

    Parameters
    ----------
    obs_type : str
        ``"state"`` (flat float64 vector of what a camera sees; see each task's layout),
        ``"keypoints"`` (flat float64: the pusher's ``(x, y)``, then per block the eight
        corners of the T, as gym-pusht's ``environment_state``; no angle wrap, so nearby poses
        always have nearby vectors), ``"pixels"`` ((96, 96, 3) uint8 image) or ``"pixels_agent_pos"`` (dict with ``pixels``
        and ``agent_pos``).
    render_mode : str or None
        ``"rgb_array"`` for :meth:`render` frames of ``render_size`` pixels, or None.
    observation_size : int
        Side of the observation image in pixels.
    render_size : int
        Side of the :meth:`render` frame in pixels.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    n_blocks = 1
    version = "v0"
    # Push-T places blocks as the reference does (position before angle); the others angle first.
    legacy_placement = False

    def __init__(self, obs_type: str = "state", render_mode: str | None = None,
                 observation_size: int = 96, render_size: int = 512):
        super().__init__()
        if obs_type not in OBS_MODES:
            raise ValueError(f"unknown obs_type {obs_type!r}; choose one of {OBS_MODES}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array' or None")
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.observation_size = int(observation_size)
        self.render_size = int(render_size)
        self.sim = Sim(self.n_blocks, self._static_boxes())
        self._scene = self._scene_description()
        self._obs_renderer: Renderer | None = None
        self._big_renderer: Renderer | None = None
        self.action_space = spaces.Box(low=0.0, high=WORKSPACE, shape=(2,), dtype=np.float32)
        self.observation_space = self._make_observation_space()
        self._elapsed = 0

    # --- task hooks (override) ---------------------------------------------------------------
    def _static_boxes(self) -> list[StaticBox]:
        """Extra static walls of the task (after the boundary walls)."""
        return []

    def _scene_description(self) -> Scene:
        """Static drawing layers and block colours."""
        raise NotImplementedError

    def _sample_initial(self) -> tuple[np.ndarray, list]:
        """Draw ``(agent_xy, block_poses)`` and the hidden variable from ``self.np_random``."""
        raise NotImplementedError

    def _reset_progress(self) -> None:
        """Reset the task-progress counters (after the bodies are placed)."""

    def _update_task(self) -> tuple[float, bool, str | None]:
        """Update progress after a step; return ``(reward, is_success, failure)``."""
        raise NotImplementedError

    def _hidden_vector(self) -> np.ndarray:
        """Hidden variable and progress counters as float64 (part of :meth:`get_state`)."""
        return np.zeros(0)

    def _set_hidden_vector(self, vec: np.ndarray) -> None:
        """Inverse of :meth:`_hidden_vector`."""

    #: what a memory has to hold, as ``{name: slice of the hidden vector}`` (override)
    memory_slices: dict[str, slice] = {}

    def memory_targets(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """The hidden state a policy must remember, from :meth:`get_state` rows ``(S, D)``:
        ``{name: (S, k)}`` (empty for Push-T, which needs no memory). Probes of a trained
        memory (``camp-cli probe``) ask whether it holds these."""
        if not self.memory_slices:
            return {}
        states = np.asarray(states, dtype=np.float64)
        width = self.sim.physical_state_size + len(self._hidden_vector()) + 1
        if states.ndim != 2 or states.shape[1] != width:
            raise ValueError(f"states of shape {states.shape}; {type(self).__name__}.get_state() "
                             f"rows are ({width},): are these states of another task?")
        n = self.sim.physical_state_size
        return {name: states[:, n + sl.start:n + sl.stop] for name, sl in self.memory_slices.items()}

    def _extra_info(self) -> dict:
        """Visible, task-specific ``info`` entries (never the hidden variable)."""
        return {}

    def privileged_info(self) -> dict[str, Any]:
        """The hidden variables, for scripted experts and tests (never in observations)."""
        return {}

    def progress(self) -> dict[str, float]:
        """How far the task has got, for evaluation (not an observation): the task's own
        measures (override :meth:`_task_progress`) and ``near_wall``, whether a T is within
        :data:`NEAR_WALL_PX` of the boundary (where pushing policies get stuck)."""
        near = any(min(x - 5.0, 506.0 - x, y - 5.0, 506.0 - y) < NEAR_WALL_PX
                   for pose in self._block_poses() for part in tee_polygons(*pose)
                   for x, y in part)
        return {**self._task_progress(), "near_wall": float(near)}

    def _task_progress(self) -> dict[str, float]:
        return {}

    # --- observation -------------------------------------------------------------------------
    def _state_size(self) -> int:
        return 2 + 3 * self.n_blocks

    def _make_observation_space(self) -> spaces.Space:
        if self.obs_type == "keypoints":
            n = 2 + 2 * KEYPOINTS_PER_BLOCK * self.n_blocks
            return spaces.Box(low=np.full(n, -WORKSPACE), high=np.full(n, 2 * WORKSPACE),
                              dtype=np.float64)
        n = self._state_size()
        high = np.full(n, WORKSPACE)
        high[4::3] = 2 * math.pi  # every block angle, wrapped to [0, 2 pi) as in the reference
        state = spaces.Box(low=np.zeros(n), high=high, dtype=np.float64)
        s = self.observation_size
        pixels = spaces.Box(low=0, high=255, shape=(s, s, 3), dtype=np.uint8)
        if self.obs_type == "state":
            return state
        if self.obs_type == "pixels":
            return pixels
        return spaces.Dict({"pixels": pixels,
                            "agent_pos": spaces.Box(low=np.zeros(2), high=np.full(2, WORKSPACE),
                                                    dtype=np.float64)})

    def visible_state(self) -> np.ndarray:
        """``[agent_x, agent_y] + per block [x, y, angle mod 2 pi]`` (the ``state`` observation)."""
        out = [*self.sim.agent.position]
        for b in self.sim.blocks:
            x, y = b.position
            out += [x, y, b.angle % (2 * math.pi)]
        return np.array(out, dtype=np.float64)

    def keypoints(self) -> np.ndarray:
        """``[agent_x, agent_y] + per block the 8 corners (x, y) of its bar then its stem``
        (the ``keypoints`` observation)."""
        out = [*self.sim.agent.position]
        for pose in self._block_poses():
            for part in tee_polygons(*pose):
                for vx, vy in part:
                    out += [vx, vy]
        return np.array(out, dtype=np.float64)

    def _block_poses(self) -> list:
        return [self.sim.block_pose(i) for i in range(self.n_blocks)]

    def _pixels(self) -> np.ndarray:
        if self._obs_renderer is None:
            self._obs_renderer = Renderer(self._scene, self.observation_size)
        return self._obs_renderer.render(self.sim.agent.position, self._block_poses())

    def _get_obs(self):
        if self.obs_type == "state":
            return self.visible_state()
        if self.obs_type == "keypoints":
            return self.keypoints()
        pixels = self._pixels()
        if self.obs_type == "pixels":
            return pixels
        return {"pixels": pixels, "agent_pos": np.array(self.sim.agent.position, np.float64)}

    def render(self) -> np.ndarray | None:
        """An RGB frame of ``render_size`` pixels (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._big_renderer is None:
            self._big_renderer = Renderer(self._scene, self.render_size)
        return self._big_renderer.render(self.sim.agent.position, self._block_poses())

    # --- state -------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Everything that tells states apart, as flat float64.

        Layout: ``[agent x, y, vx, vy] + per block [x, y, angle, vx, vy, omega] + hidden
        variable and progress (task-specific) + [elapsed steps]``. Same seed and same actions
        give bit-identical vectors.
        """
        return np.concatenate([self.sim.physical_state(), self._hidden_vector(),
                               [float(self._elapsed)]]).astype(np.float64)

    def set_state(self, state: np.ndarray) -> None:
        """Restore a :meth:`get_state` vector (fresh pymunk space: contact caches start empty,
        so the continuation is deterministic but not guaranteed bit-identical to the original)."""
        s = np.asarray(state, dtype=np.float64)
        n = self.sim.physical_state_size
        expected = n + len(self._hidden_vector()) + 1
        if s.shape != (expected,):
            raise ValueError(f"state has shape {s.shape}; {type(self).__name__}.get_state() "
                             f"gives ({expected},)")
        # hidden first: a task's static layout may depend on it (Find-Track's stops), and the
        # physical restore rebuilds the space from that layout
        self._set_hidden_vector(s[n:-1])
        self.sim.set_physical_state(s[:n])
        self._elapsed = int(s[-1])

    # --- gym API -----------------------------------------------------------------------------
    def _place_from_visible(self, vec) -> None:
        v = np.asarray(vec, dtype=np.float64)
        if v.shape != (self._state_size(),):
            raise ValueError(f"reset_to_state has shape {v.shape}; this task's state layout has "
                             f"({self._state_size()},)")
        self.sim.place(v[:2], [v[2 + 3 * i: 5 + 3 * i] for i in range(self.n_blocks)],
                       legacy_order=self.legacy_placement)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset; ``options`` may hold ``reset_to_state`` (a ``state`` observation vector to place
        the bodies at; the hidden variable is still drawn from the seed) or ``state`` (a full
        :meth:`get_state` vector)."""
        super().reset(seed=seed)
        options = options or {}
        agent, poses = self._sample_initial()
        if options.get("state") is not None:
            self.set_state(options["state"])
        else:
            if options.get("reset_to_state") is not None:
                self._place_from_visible(options["reset_to_state"])
            else:
                self.sim.place(agent, poses, legacy_order=self.legacy_placement)
            self._elapsed = 0
            self._reset_progress()
        info = {"is_success": False, "failure": None, **self._extra_info()}
        return self._get_obs(), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action has shape {a.shape}; expected (2,): the pusher's absolute "
                             "target (x, y) in [0, 512]^2")
        self.sim.step(a)
        self._elapsed += 1
        reward, success, failure = self._update_task()
        info = {"is_success": bool(success), "failure": failure, **self._extra_info()}
        terminated = bool(success or failure is not None)
        return self._get_obs(), float(reward), terminated, False, info

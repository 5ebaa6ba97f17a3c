"""ManiSkill's nested observations as the named parts a policy reads: the one rule for files and
live envs.

A ManiSkill observation in an image mode (and in ``state_dict``) is a tree of groups:
``agent/{qpos, qvel}``, ``extra/{tcp_pose, goal_pos, ...}``, ``sensor_param/<camera>/...`` and
``sensor_data/<camera>/{rgb, depth, ...}``, each leaf with a leading batch (live env) or time
(trajectory file) dimension. :func:`flatten_observation` turns such a tree into flat parts, and
the same function serves the loader (:func:`camp.data.load_dataset` on ManiSkill's own ``.h5``
files), the stock-task env (:mod:`camp.maniskill.stock`) and the drop-in agent
(:mod:`camp.maniskill.agent`), so that a policy trained on a file sees at evaluation exactly the
parts it was trained on.

The rule
--------
Memory-Manip-Bench tasks (``MemoryManip/...``, ``MemoryManipBullet/...``): the parts of the
project's adapter (:mod:`maniskill_tasks.adapter`): ``proprio`` <- ``extra/proprio``, ``state``
<- ``extra/visible_state``, ``third_rgb`` <- ``sensor_data/third_camera/rgb``, ``wrist_rgb`` <-
``sensor_data/hand_camera/rgb`` (those present); the rest is left out (``agent/qvel`` and
``extra/tcp_pose`` repeat ``proprio``).

Any other task:

* the colour image of each camera, ``sensor_data/<uid>/rgb``, becomes ``<name>_rgb``, where
  ``<name>`` is the camera uid without a trailing ``_camera`` (``base_camera`` -> ``base_rgb``),
  except the Panda's wrist camera ``hand_camera`` -> ``wrist_rgb`` (the project's name for a
  wrist view: CAMP's memory leaves wrist views out by that name);
* every other leaf outside ``sensor_data`` and ``sensor_param`` (``agent/qpos``, ``agent/qvel``,
  ``extra/...``, a top-level ``state``) is flattened per step and concatenated into ``state``
  (float32, booleans as 0/1), in **sorted path order**: h5py lists a file's groups
  alphabetically, ManiSkill's live dicts are in insertion order, and sorting makes both give the
  same vector;
* ``sensor_param`` (camera matrices, constant) and the other sensor outputs (depth,
  segmentation, position, normals) are left out: the policies read ``uint8`` colour images and
  vectors.

ManiSkill's ``state`` mode is already a flat vector (its own flattening, in insertion order) and
is used as it is, under the name ``state``.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

#: Memory-Manip-Bench: part name -> path in ManiSkill's observation tree (the adapter's parts)
MEMORY_MANIP_PATHS: dict[str, str] = {
    "proprio": "extra/proprio",
    "state": "extra/visible_state",
    "third_rgb": "sensor_data/third_camera/rgb",
    "wrist_rgb": "sensor_data/hand_camera/rgb",
}

#: camera uids with a project name of their own
CAMERA_NAMES: dict[str, str] = {"hand_camera": "wrist_rgb"}

_SKIPPED_GROUPS = ("sensor_param", "sensor_data")


def is_memory_manip(env_id: str | None) -> bool:
    """Whether ``env_id`` is a Memory-Manip-Bench task (either simulator)."""
    return bool(env_id) and str(env_id).split("/", 1)[0] in ("MemoryManip", "MemoryManipBullet")


def is_nested(obs: Any) -> bool:
    """Whether an observation is a tree of groups rather than named arrays."""
    return isinstance(obs, Mapping) and any(isinstance(v, Mapping) for v in obs.values())


def camera_part_name(uid: str) -> str:
    """The part name of a camera's colour image (see the module docstring)."""
    if uid in CAMERA_NAMES:
        return CAMERA_NAMES[uid]
    base = uid[: -len("_camera")] if uid.endswith("_camera") and uid != "_camera" else uid
    return f"{base}_rgb"


def leaves(tree: Mapping, prefix: str = "") -> dict[str, Any]:
    """``{"agent/qpos": array, ...}``: every leaf of a nested observation by its path."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        path = f"{prefix}/{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(leaves(value, path))
        else:
            out[path] = value
    return out


def _is_torch(x: Any) -> bool:
    return hasattr(x, "detach") and hasattr(x, "device")


def _rows(x: Any) -> Any:
    """A leaf as ``(N, D)`` float32 (a per-step scalar becomes one column)."""
    if _is_torch(x):
        import torch

        x = x.reshape(x.shape[0], -1) if x.ndim >= 1 else x.reshape(1, 1)
        return x.to(torch.float32)
    x = np.asarray(x)
    x = x.reshape(x.shape[0], -1) if x.ndim >= 1 else x.reshape(1, 1)
    return x.astype(np.float32)


def _concat(parts: list[Any]) -> Any:
    if _is_torch(parts[0]):
        import torch

        return torch.cat(parts, dim=1)
    return np.concatenate(parts, axis=1)


def state_paths(tree: Mapping) -> list[str]:
    """The leaves that make up ``state`` under the generic rule, in their order."""
    return sorted(p for p in leaves(tree) if p.split("/", 1)[0] not in _SKIPPED_GROUPS)


def flatten_observation(obs: Any, env_id: str | None = None) -> Any:
    """Named parts of a ManiSkill observation by the rule of the module docstring.

    Parameters
    ----------
    obs
        A nested observation (numpy arrays or torch tensors with a leading batch or time
        dimension); anything else (a flat ``state`` vector, a dict of named arrays) is returned
        as it is.
    env_id
        The task: Memory-Manip-Bench tasks use their adapter's part names.

    Returns
    -------
    dict or the input
        ``{name: array}``; images keep their ``(N, H, W, 3)`` layout.
    """
    if not is_nested(obs):
        return obs
    flat = leaves(obs)
    if is_memory_manip(env_id):
        out = {name: flat[path] for name, path in MEMORY_MANIP_PATHS.items() if path in flat}
        if not out:
            raise ValueError(f"this observation of {env_id} has none of the Memory-Manip parts "
                             f"{sorted(MEMORY_MANIP_PATHS.values())}; it has {sorted(flat)}")
        return out
    out: dict[str, Any] = {}
    paths = state_paths(obs)
    if paths:
        out["state"] = _concat([_rows(flat[p]) for p in paths])
    for path, value in flat.items():
        parts = path.split("/")
        if len(parts) == 3 and parts[0] == "sensor_data" and parts[2] == "rgb":
            out[camera_part_name(parts[1])] = value
    return out


def state_layout(tree: Mapping, env_id: str | None = None) -> dict[str, slice]:
    """Where each part lies in ManiSkill's flat ``state`` vector (its own flattening of
    ``{agent, extra}`` in insertion order), given one ``state_dict`` observation ``tree``:
    ``{"proprio": slice(a, b), ...}`` for a Memory-Manip task, ``{"state": slice(0, D)}``
    otherwise. Lets a multi-part policy run on an env made with ``obs_mode="state"``."""
    offsets, pos = {}, 0
    for path, value in leaves(tree).items():
        width = int(np.prod(tuple(value.shape[1:]))) if len(value.shape) > 1 else 1
        offsets[path] = slice(pos, pos + width)
        pos += width
    if is_memory_manip(env_id):
        return {name: offsets[path] for name, path in MEMORY_MANIP_PATHS.items()
                if path in offsets}
    return {"state": slice(0, pos)}

"""Importer of Diffusion Policy's zarr replay buffers (the published Push-T demonstrations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from camp.data.trajectory import Dataset, DatasetError, Episode


def import_diffusion_policy_zarr(path: str | Path) -> Dataset:
    """Read a Diffusion Policy zarr replay buffer into episodes.

    The buffer holds flat arrays ``data/<name>`` (all episodes concatenated) and
    ``meta/episode_ends`` (exclusive end index of each episode). For Push-T buffers,
    ``data/img`` becomes ``pixels``, ``data/state`` becomes ``state`` and its first two columns
    ``agent_pos``; any other ``data/<name>`` besides ``action`` is kept under its own name.
    """
    import zarr

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path} does not exist")
    try:
        root = zarr.open(str(path), mode="r")
        data, ends = root["data"], np.asarray(root["meta"]["episode_ends"][:], dtype=np.int64)
    except Exception as e:  # zarr raises several types for a wrong or broken store
        raise DatasetError(f"{path} is not a Diffusion Policy replay buffer (needs data/... and "
                           f"meta/episode_ends): {e}") from e
    if "action" not in data:
        raise DatasetError(f"{path}: no data/action array; found {sorted(data.keys())}")
    actions = np.asarray(data["action"][:], dtype=np.float32)
    n = len(actions)
    if len(ends) == 0 or np.any(np.diff(ends) <= 0) or ends[0] <= 0 or ends[-1] != n:
        raise DatasetError(f"{path}: meta/episode_ends {ends[:5]}... must increase strictly and end "
                           f"at the number of steps ({n})")
    arrays: dict[str, np.ndarray] = {}
    for name in data.keys():
        if name == "action":
            continue
        arr = np.asarray(data[name][:])
        if len(arr) != n:
            raise DatasetError(f"{path}: data/{name} has {len(arr)} rows, data/action has {n}")
        arrays[name] = arr
    if "img" in arrays:
        img = arrays.pop("img")
        if img.dtype != np.uint8:  # DP stores float 0..255 in some buffers
            img = np.clip(img, 0, 255).astype(np.uint8)
        arrays["pixels"] = img
    if "state" in arrays:
        arrays["state"] = arrays["state"].astype(np.float32)
        arrays.setdefault("agent_pos", arrays["state"][:, :2].copy())
    episodes = []
    start = 0
    for i, end in enumerate(ends):
        obs = {k: v[start:end] for k, v in arrays.items()}
        episodes.append(Episode(obs=obs, actions=actions[start:end], seed=None, success=True,
                                info={"episode_id": i, "source": str(path)}))
        start = int(end)
    meta = {"format": {"name": "diffusion-policy-zarr", "version": None}, "source": str(path)}
    return Dataset(episodes, None, {}, meta)

"""Load a saved policy folder as a rollout policy, whatever estimator wrote it.

:func:`load_policy` reads the folder's ``config.json`` (``class``) and hands it to that
estimator's ``load``; the evaluator uses it for policy paths (and in worker processes).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def _saved_folder(path: str | Path) -> Path:
    path = Path(path)
    if not (path / "meta.json").exists() and (path / "checkpoint" / "meta.json").exists():
        path = path / "checkpoint"  # a run folder of `camp-cli train`
    return path


def trained_obs_mode(path: str | Path) -> str | None:
    """The observation mode of the demonstrations a saved policy was trained on (None when the
    folder does not record one), so that an evaluation can default to it."""
    try:
        cfg = json.loads((_saved_folder(path) / "config.json").read_text())
        return cfg["spec"]["env_kwargs"].get("obs_mode")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def load_estimator(path: str | Path, device: str | None = None) -> Any:
    """The fitted estimator saved in ``path`` (a saved folder, or a run folder holding ``checkpoint/``)."""
    path = _saved_folder(path)
    cfg_path = path / "config.json"
    if not cfg_path.exists():
        raise FileNotFoundError(f"{path} is not a saved policy (no config.json); train one with "
                                f"`camp-cli train` or save an estimator with est.save(path)")
    cls_name = json.loads(cfg_path.read_text()).get("class")
    if cls_name in ("CAMP", "DiffusionPolicy"):
        from camp.estimator import load

        return load(path, device=device)
    raise ValueError(f"{path}: no loader for estimator class {cls_name!r} (known: CAMP, "
                     f"DiffusionPolicy)")


def load_policy(path: str | Path, deterministic: bool = True, device: str | None = None) -> Any:
    """A rollout policy (``reset()`` / ``act(obs)``) from a saved folder."""
    return load_estimator(path, device=device).as_policy(deterministic=deterministic)

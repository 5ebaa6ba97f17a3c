"""Writing rollout frames to mp4 (imageio's ffmpeg plugin; the binary ships in imageio-ffmpeg)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: int = 10) -> Path:
    """Write RGB uint8 frames (H, W, 3) to an mp4; returns the path."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [np.ascontiguousarray(f[..., :3]).astype(np.uint8) for f in frames]
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    # macro_block_size=1 keeps odd frame sizes as they are instead of resizing with a warning
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=1,
                            ffmpeg_log_level="error") as w:
        for f in frames:
            w.append_data(f)
    return path


def annotate(frame: np.ndarray, success: bool | None, border: int = 4) -> np.ndarray:
    """A coloured border: green once the episode has succeeded, red at a failed end."""
    if success is None:
        return frame
    out = frame.copy()
    color = np.array([40, 200, 60] if success else [220, 40, 40], dtype=np.uint8)
    out[:border], out[-border:], out[:, :border], out[:, -border:] = color, color, color, color
    return out

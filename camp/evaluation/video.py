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


def mark_progress(frame: np.ndarray, env) -> np.ndarray:
    """Draw the task progress a viewer cannot see on a Memory-T-Bench frame (for videos only):
    a dark ring on every finished Multi-Goals region, a cross on every tried Find-Track mouth."""
    from PIL import Image, ImageDraw

    info = getattr(env.unwrapped, "privileged_info", lambda: {})()
    if "done" not in info and "tried" not in info:
        return frame
    img = Image.fromarray(np.ascontiguousarray(frame[..., :3]))
    draw = ImageDraw.Draw(img)
    s = frame.shape[1] / 512.0  # frames are drawn from the 512 px workspace
    if "done" in info and "region_centers" in info:
        for (cx, cy), done in zip(info["region_centers"], info["done"]):
            if done:
                r = 44 * s
                draw.ellipse([cx * s - r, cy * s - r, cx * s + r, cy * s + r],
                             outline=(20, 90, 20), width=max(2, int(4 * s)))
    if "tried" in info and "tracks" in info:
        from pusht_tasks.find_track import BAND_BOTTOM

        for (x0, x1), tried in zip(info["tracks"], info["tried"]):
            if tried:
                x, y, r = 0.5 * (x0 + x1) * s, (BAND_BOTTOM - 20) * s, 12 * s
                w = max(2, int(4 * s))
                draw.line([x - r, y - r, x + r, y + r], fill=(200, 30, 30), width=w)
                draw.line([x - r, y + r, x + r, y - r], fill=(200, 30, 30), width=w)
    return np.asarray(img)


def label(frame: np.ndarray, text: str) -> np.ndarray:
    """``text`` in the frame's top-left corner, on a white box."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(frame[..., :3]))
    draw = ImageDraw.Draw(img)
    box = draw.textbbox((6, 6), text)
    draw.rectangle([box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2], fill=(255, 255, 255))
    draw.text((6, 6), text, fill=(0, 0, 0))
    return np.asarray(img)


def side_by_side(policies: dict, task_id: str, seed: int, path: str | Path,
                 obs_mode: str | None = None, size: int = 384) -> dict:
    """One episode per policy from the same ``reset(seed=...)``, side by side in one mp4 (the
    first policy on the left), each panel labelled, the hidden progress marked, a green or red
    border once each episode has succeeded or failed. Returns ``{name: EpisodeResult}``.

    ``policies`` maps a label to a rollout policy, an estimator or a saved folder.
    """
    import inspect

    from camp import envs
    from camp.base import trained_obs_mode
    from camp.evaluation.rollouts import EpisodeResult, _as_rollout_policy

    panels, results = [], {}
    for name, pol in policies.items():
        mode = obs_mode or (trained_obs_mode(pol) if isinstance(pol, (str, Path)) else None) \
            or "state"
        policy = _as_rollout_policy(pol)
        env = envs.make_env(task_id, obs_mode=mode, render_mode="rgb_array", render_size=size)
        if "seed" in inspect.signature(policy.reset).parameters:
            policy.reset(seed=seed)
        else:
            policy.reset()
        obs, info = env.reset(seed=seed)
        frames = [label(mark_progress(env.render(), env), name)]
        steps, done_ok = 0, False
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            steps += 1
            done_ok = done_ok or bool(info.get("is_success", False))
            frame = label(mark_progress(env.render(), env), f"{name}  step {steps}")
            frames.append(annotate(frame, True if done_ok else None))
            if term or trunc:
                break
        frames[-1] = annotate(frames[-1], done_ok)
        results[name] = EpisodeResult(seed=seed, success=done_ok, steps=steps,
                                      failure=info.get("failure"), success_once=done_ok,
                                      success_at_end=bool(info.get("is_success", False)))
        panels.append(frames)
        env.close()
    n = max(len(p) for p in panels)
    gap = np.full((size, 6, 3), 255, np.uint8)
    joined = []
    for t in range(n):
        row = []
        for p in panels:
            row += [p[min(t, len(p) - 1)], gap]
        joined.append(np.concatenate(row[:-1], axis=1))
    write_video(path, joined)
    return results

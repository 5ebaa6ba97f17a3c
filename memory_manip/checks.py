"""Simulator-free checks that a task hides its hidden variable, for either simulator's binding.

:func:`hiding_views` resets a task with every value of its hidden variable (the task definition's
``hidden_options``) and collects everything a policy could see: the state observation and every
camera's image, at the hiding point and again after the robot has held still for a while (so
that nothing the hidden variable sets in motion, a can settling in its drawer, shows up later).
:func:`view_differences` says where two such views differ. A task hides its variable when all
views of one seed are identical.

The env only needs the interface both bindings share: ``reset(seed=, options=)``, ``step``,
``unwrapped.get_state()`` / ``set_state()`` (hidden variable under ``"task"``),
``unwrapped.observe()``, ``unwrapped.render_cameras()`` and ``unwrapped.episode``; and, for a task
whose hiding point is a stage of the plan (Block-Swap), an expert with ``reset()``, ``act(obs,
info)`` and ``current_label``.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, Callable

import numpy as np

#: steps the robot holds still after the hiding point before the second look
HOLD_STEPS = 15


def look(env: Any) -> dict[str, np.ndarray]:
    """Everything a policy can see now: ``obs/<key>`` (the observation) and ``camera/<key>`` (every camera)."""
    u = env.unwrapped
    views = {f"obs/{k}": np.asarray(v) for k, v in u.observe().items()}
    views.update({f"camera/{k}": np.asarray(v) for k, v in u.render_cameras().items()})
    return views


def _go_to_stage(env: Any, make_expert: Callable, seed: int, options: dict, stage: str) -> None:
    obs, info = env.reset(seed=seed, options=options)
    expert = make_expert(env)
    expert.reset()
    for _ in range(10_000):
        a = expert.act(obs, info)
        if expert.current_label.startswith(stage):
            return
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    raise RuntimeError(f"the expert never reached the hiding stage {stage!r} (seed {seed})")


def hiding_views(env: Any, definition: ModuleType, seed: int, hold_steps: int = HOLD_STEPS,
                 make_expert: Callable | None = None) -> list[tuple[dict, list[dict[str, np.ndarray]]]]:
    """For every value of the hidden variable: its reset options and the views at the hiding point and after a hold.

    Parameters
    ----------
    env : a task env of either simulator (see the module docstring for the interface).
    definition : the task's definition module (``hidden_options``, ``HIDING_STAGE``).
    seed : the episode seed; every value is tried on this seed's layout.
    hold_steps : steps of holding still (the action is the proprioception at the hiding point:
        the TCP pose and gripper state there) before the second look.
    make_expert : ``make_expert(env)``; needed where ``definition.HIDING_STAGE`` is not ``None``:
        the expert then plays the first value's episode to that stage, and the very same
        simulator state is put into an episode reset with each value (the hidden variable, under
        ``"task"``, is that episode's own), as if its history had led to the same scene.

    Returns
    -------
    ``[(options, [views_at_hiding_point, views_after_hold]), ...]``, one entry per value.
    """
    env.reset(seed=seed)
    options = definition.hidden_options(env.unwrapped.episode)
    stage = definition.HIDING_STAGE
    scene = None
    if stage is not None:
        if make_expert is None:
            raise ValueError(f"{definition.__name__} hides at the stage {stage!r}: pass make_expert")
        _go_to_stage(env, make_expert, seed, options[0], stage)
        scene = env.unwrapped.get_state()
    out = []
    for opt in options:
        env.reset(seed=seed, options=opt)
        if scene is not None:
            state = dict(scene)
            state["task"] = env.unwrapped.get_state()["task"]
            env.unwrapped.set_state(state)
        first = look(env)
        hold = np.asarray(first["obs/proprio"], dtype=np.float32)
        for _ in range(hold_steps):
            env.step(hold)
        out.append((opt, [first, look(env)]))
    return out


def evidence_views(env: Any, definition: ModuleType, seed: int, make_expert: Callable) -> dict[str, dict]:
    """What the cameras show when an attempt succeeds and when it fails, at the same moment.

    Two episodes of ``seed`` (made with ``ignore_terminations=True`` so that neither stops early):
    in ``"right"`` the expert's first choice is the right one, in ``"wrong"`` it is not (the
    definition's ``target_options``). Both are played until the expert of ``"wrong"`` finishes
    its first ``EVIDENCE_WAYPOINT`` (the empty drawer pulled out, the locked handle pulled, ...);
    up to there the expert does the same in both, so whatever differs in the pictures is the
    outcome of the attempt: the hidden evidence.

    Returns ``{"right": views, "wrong": views}`` (see :func:`look`).
    """
    env.reset(seed=seed)
    expert = make_expert(env)
    expert.reset()
    order = [int(k) for k in expert.order]
    ep = env.unwrapped.episode
    steps = None
    out = {}
    for case, k in (("wrong", order[-1]), ("right", order[0])):
        obs, info = env.reset(seed=seed, options=definition.target_options(ep, k))
        expert = make_expert(env)
        expert.reset()
        if [int(j) for j in expert.order] != order:
            raise RuntimeError("the expert's search order changed with the hidden variable; it must not")
        label, t = expert.current_label, 0
        while steps is None or t < steps:
            a = expert.act(obs, info)
            if steps is None and label.startswith(definition.EVIDENCE_WAYPOINT) and expert.current_label != label:
                steps = t
                break
            label = expert.current_label
            obs, _, _, trunc, info = env.step(a)
            t += 1
            if trunc:
                raise RuntimeError(f"the episode ended before the first {definition.EVIDENCE_WAYPOINT!r} did")
        out[case] = look(env)
    return out


def changed_pixels(a: np.ndarray, b: np.ndarray, threshold: int = 60) -> int:
    """Number of pixels whose colour differs by more than ``threshold`` grey levels in some channel."""
    d = np.abs(np.asarray(a, dtype=np.int64) - np.asarray(b, dtype=np.int64))
    return int((d.max(axis=-1) > threshold).sum())


def _edge_shifts(x: np.ndarray, y: np.ndarray, changed: np.ndarray) -> np.ndarray:
    """Of the ``changed`` pixels, those whose colour in each image is one of its 8 neighbours' in the other."""
    h, w = changed.shape
    out = np.zeros_like(changed)
    for i, j in zip(*np.nonzero(changed)):
        box = (slice(max(i - 1, 0), min(i + 2, h)), slice(max(j - 1, 0), min(j + 2, w)))
        in_y = (y[box].reshape(-1, y.shape[-1]) == x[i, j]).all(-1).any()
        in_x = (x[box].reshape(-1, x.shape[-1]) == y[i, j]).all(-1).any()
        out[i, j] = in_y and in_x
    return out


def view_differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray], obs_atol: float = 0.0,
                     edge_pixels: int = 0) -> dict[str, str]:
    """``{key: description}`` of the views that differ.

    Observations may differ by ``obs_atol``. An image may differ in at most ``edge_pixels``
    pixels, and only where an edge moved by less than a pixel: each such pixel's colour in either
    image is one of its 8 neighbours' colours in the other (an object nearly on a pixel centre that
    solver residue put on its other side). A new colour anywhere (a hidden object showing through
    a gap, however few pixels) is always a difference.
    """
    out = {}
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            out[k] = "missing in one view"
            continue
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.shape != y.shape:
            out[k] = f"shapes {x.shape} and {y.shape}"
            continue
        if k.startswith("camera/"):
            changed = (x != y).any(-1)
            n = int(changed.sum())
            if not n:
                continue
            shifts = int(_edge_shifts(x, y, changed).sum()) if n <= edge_pixels else 0
            if shifts < n:
                d = np.abs(x.astype(np.int64) - y.astype(np.int64)).max()
                out[k] = f"{n} pixels differ ({shifts} of them edge shifts), by up to {int(d)} grey levels"
        else:
            d = np.abs(x.astype(np.float64) - y.astype(np.float64))
            if d.max(initial=0.0) > obs_atol:
                out[k] = f"{int((d > obs_atol).sum())} entries differ, by up to {d.max():.3g}"
    return out

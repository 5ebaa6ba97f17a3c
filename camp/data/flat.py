"""A dataset as a policy trains on it: what its observations look like, and flat per-step tensors.

Every policy fits on the same view of its demonstrations (:func:`dataset_spec`,
:func:`fit_normalizer`, :func:`build_flat_data`), so that the methods compared see the same
data, normalized the same way.

Layout. All episodes are concatenated into flat per-step tensors (normalized low-dim
observations, ``uint8`` images, normalized actions, action chunks, and for a policy with a
memory its reconstruction targets); an episode is a ``(start, length)`` slice. Row ``t`` of an
episode pairs the observation before action ``t`` with that action.

* Action chunk at ``t``: ``a_t .. a_{t+H-1}``, past the episode end padded with the last action
  (the robot holds its final target), as Diffusion Policy pads. In noise-injected (DART-style)
  demonstrations the chunk holds the expert's actions (``Episode.label_actions``), while
  ``actions`` (a memory's inputs and reconstruction targets) stay the executed ones: the head
  learns the expert's correction, a memory remembers what the robot really did.
* Observation history at ``t``: ``o_{t-n+1} .. o_t``, before the episode start padded with
  ``o_0``.
* Relative chunks (``relative_actions="proprio[0:3]"``, a diffusion head's option): the chunk's
  first ``j - i`` action dimensions minus those observation columns at ``t`` (for a Franka
  task the TCP target minus the TCP now), normalized by statistics of their own (the
  normalizer's ``"chunk"`` key). Why: with absolute targets a head that under-weights a
  small-ranged object column (a peg whose start varies over 8% of its column) lands its
  grasp beside the object whatever it replans; with targets relative to the hand, the same
  shortfall only slows the approach, since each replan closes part of the remaining gap. The
  memory's inputs and targets stay the absolute executed actions. Measured on Memory-Manip
  Block-Swap it did not help (docs/results/memory_manip/pick_precision): the expert's targets
  run far ahead of the hand, so relative chunks span as wide a range as absolute ones.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch

from camp.data.normalize import Normalizer


def infer_obs_spec(obs: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Kind, per-step shape and layout of each observation part of an episode.

    ``uint8`` arrays with 3 per-step dims are images (``hwc`` when the last dim is 1, 3 or 4,
    else ``chw``); 1-D per-step arrays are low-dimensional.
    """
    spec = {}
    for key, arr in obs.items():
        arr = np.asarray(arr)
        per = tuple(int(s) for s in arr.shape[1:])
        if arr.dtype == np.uint8 and len(per) == 3:
            layout = "hwc" if per[-1] in (1, 3, 4) else "chw"
            spec[key] = {"kind": "image", "shape": per, "layout": layout}
        elif len(per) <= 1:
            spec[key] = {"kind": "lowdim", "shape": per or (1,), "layout": None}
        else:
            raise ValueError(f"observation part '{key}' has per-step shape {per}: expected a "
                             f"vector (D,) or a uint8 image (H, W, C)")
    return spec


def to_chw(images: np.ndarray, layout: str) -> np.ndarray:
    """``(..., H, W, C)`` -> ``(..., C, H, W)`` when the layout is ``hwc``."""
    if layout == "hwc":
        return np.moveaxis(images, -1, -3)
    return images


def episode_obs(ep: Any) -> dict[str, np.ndarray]:
    """Observation parts of an episode, ``T`` rows each (an array observation is ``state``)."""
    obs = ep.obs if isinstance(ep.obs, dict) else {"state": np.asarray(ep.obs)}
    t = len(ep.actions)
    return {k: np.asarray(v)[:t] for k, v in obs.items()}


def dataset_spec(episodes: Sequence[Any], obs_keys: Sequence[str] | None) -> dict[str, Any]:
    """What the demonstrations look like, checked to be the same in every episode.

    Parameters
    ----------
    episodes
        The non-empty episodes.
    obs_keys
        The observation parts to use; None = every part of the first episode.

    Returns
    -------
    dict
        ``obs`` (:func:`infer_obs_spec`), ``obs_keys``, ``lowdim_keys``, ``image_keys``,
        ``image_shapes`` (C, H, W per camera), ``action_dim``, ``lowdim_dim``,
        ``max_episode_length``, ``n_episodes``, ``n_steps``.
    """
    obs0 = episode_obs(episodes[0])
    keys = list(obs_keys) if obs_keys is not None else list(obs0)
    missing = [k for k in keys if k not in obs0]
    if missing:
        raise ValueError(f"obs_keys {missing} are not in the dataset; it has {sorted(obs0)}")
    obs_spec = infer_obs_spec({k: obs0[k] for k in keys})
    act_dim = int(np.asarray(episodes[0].actions).shape[1])
    for i, ep in enumerate(episodes):
        obs = episode_obs(ep)
        if np.asarray(ep.actions).shape[1] != act_dim:
            raise ValueError(f"episode {i} has action dim {np.asarray(ep.actions).shape[1]}, "
                             f"episode 0 has {act_dim}")
        for k in keys:
            if k not in obs or tuple(np.asarray(obs[k]).shape[1:]) != tuple(
                    np.asarray(obs0[k]).shape[1:]):
                raise ValueError(f"episode {i}: observation '{k}' is missing or has another "
                                 f"shape than in episode 0 ({np.asarray(obs0[k]).shape[1:]})")
    image_keys = [k for k in keys if obs_spec[k]["kind"] == "image"]
    lowdim_keys = [k for k in keys if obs_spec[k]["kind"] == "lowdim"]
    image_shapes = {}
    for k in image_keys:
        s = obs_spec[k]["shape"]
        image_shapes[k] = list(s[2:] + s[:2]) if obs_spec[k]["layout"] == "hwc" else list(s)
    lengths = [len(ep.actions) for ep in episodes]
    return {"obs": obs_spec, "obs_keys": keys, "lowdim_keys": lowdim_keys,
            "image_keys": image_keys, "image_shapes": image_shapes, "action_dim": act_dim,
            "lowdim_dim": int(sum(int(np.prod(obs_spec[k]["shape"])) for k in lowdim_keys)),
            "max_episode_length": int(max(lengths)), "n_episodes": len(episodes),
            "n_steps": int(sum(lengths))}


_PART_SLICE = re.compile(r"^(?P<part>[^\[\]]+)\[(?P<i>\d*):(?P<j>\d*)\]$")


def lowdim_columns(obs_spec: dict, lowdim_keys: Sequence[str]) -> dict[str, tuple[int, int]]:
    """The columns ``[start, stop)`` of the flat low-dim observation that each part fills."""
    columns, col = {}, 0
    for k in lowdim_keys:
        width = int(np.prod(obs_spec[k]["shape"]))
        columns[k] = (col, col + width)
        col += width
    return columns


def part_columns(key: str, columns: dict[str, tuple[int, int]], setting: str
                 ) -> tuple[int, int]:
    """The flat low-dim columns ``[lo, hi)`` that ``key`` names: a part (``"proprio"``) or some
    of its columns (``"proprio[0:3]"``); ``setting`` names the option in the errors."""
    m = _PART_SLICE.match(key)
    part = m["part"] if m else key
    if part not in columns:
        raise ValueError(f"{setting} names {key!r}, which is not a low-dimensional part of these "
                         f"observations; they are {sorted(columns)} (a part's columns alone: "
                         f"'part[i:j]')")
    lo, hi = columns[part]
    if not m:
        return lo, hi
    i = int(m["i"]) if m["i"] else 0
    j = int(m["j"]) if m["j"] else hi - lo
    if not 0 <= i < j <= hi - lo:
        raise ValueError(f"{setting} key {key!r}: {part!r} has {hi - lo} columns, so the slice "
                         f"must satisfy 0 <= i < j <= {hi - lo}")
    return lo + i, lo + j


def _part_slice(key: str, obs_spec: dict, lowdim_keys: Sequence[str], setting: str
                ) -> tuple[str, int, int]:
    """``(part, i, j)``: the part that ``key`` names and its columns ``i .. j-1``."""
    columns = lowdim_columns(obs_spec, lowdim_keys)
    lo, hi = part_columns(key, columns, setting)
    part = next(k for k, (a, b) in columns.items() if a <= lo and hi <= b)
    return part, lo - columns[part][0], hi - columns[part][0]


def relative_reference(key: str | None, obs_spec: dict, lowdim_keys: Sequence[str],
                       action_dim: int) -> tuple[str, int, int] | None:
    """``relative_actions`` checked against the data: ``(part, i, j)``, the columns of one
    low-dim part that the first ``j - i`` action dimensions are taken relative to; None when
    the chunks stay absolute."""
    if key is None:
        return None
    part, lo, hi = _part_slice(key, obs_spec, lowdim_keys, "relative_actions")
    if hi - lo > action_dim:
        raise ValueError(f"relative_actions={key!r} names {hi - lo} columns, but the actions "
                         f"have {action_dim} dimensions: name as many columns as the leading "
                         f"action dimensions they are a reference for (e.g. the TCP position "
                         f"'proprio[0:3]' for a 7-D TCP target)")
    return part, lo, hi


def relative_obs_affine(episodes: Sequence[Any], pairs: dict[str, str], obs_spec: dict,
                        lowdim_keys: Sequence[str], normalizer: Normalizer) -> dict[str, list]:
    """The fixed linear map from the normalized low-dim observation to the normalized
    differences that ``relative_obs`` asks for (``{"state[0:3]": "proprio[0:3]"}``: the cube's
    position minus the TCP's), each difference min-max normalized over the demonstrations.

    Why: a grasp needs "object minus hand", which a head otherwise forms from two columns that
    are each normalized over the whole table, where a layout's few centimetres are a small
    share of the range; the difference as an input is the needed offset itself.

    Returns ``{"weight": (D, R), "bias": (R,)}`` as lists (JSON, kept in the data spec): the
    network appends ``low @ weight + bias`` to its low-dim input.
    """
    columns = lowdim_columns(obs_spec, lowdim_keys)
    dim = sum(b - a for a, b in columns.values())
    rows = []
    for src, ref in pairs.items():
        a = _part_slice(src, obs_spec, lowdim_keys, "relative_obs")
        b = _part_slice(ref, obs_spec, lowdim_keys, "relative_obs")
        if a[2] - a[1] != b[2] - b[1]:
            raise ValueError(f"relative_obs {src!r}: {ref!r} must name as many columns "
                             f"({a[2] - a[1]}), e.g. {{'state[0:3]': 'proprio[0:3]'}}")
        rows.append((a, b))

    def columns_of(obs: dict, part: str, i: int, j: int) -> np.ndarray:
        return obs[part].reshape(len(obs[part]), -1)[:, i:j]

    per_episode = []
    for ep in episodes:
        obs = episode_obs(ep)
        per_episode.append(np.concatenate([columns_of(obs, *a) - columns_of(obs, *b)
                                           for a, b in rows], axis=1))
    diff = Normalizer.fit({"d": np.concatenate(per_episode).astype(np.float64)})
    sd, od = (v.astype(np.float64) for v in diff.affine("d"))
    weight, bias, k = np.zeros((dim, len(sd))), np.zeros(len(sd)), 0
    for (pa, ia, ja), (pb, ib, jb) in rows:
        for c in range(ja - ia):
            for part, i, sign in ((pa, ia + c, 1.0), (pb, ib + c, -1.0)):
                scale, offset = (v[i].astype(np.float64) for v in normalizer.affine(part))
                weight[columns[part][0] + i, k] += sign * sd[k] / scale  # raw = (n - off) / s
                bias[k] -= sign * sd[k] * offset / scale
            bias[k] += od[k]
            k += 1
    return {"weight": weight.tolist(), "bias": bias.tolist()}


def _chunk_index(t_len: int, horizon: int) -> np.ndarray:
    """``(T, H)`` step of each chunk slot, past the episode end the last step."""
    return np.minimum(np.arange(t_len)[:, None] + np.arange(horizon)[None, :], t_len - 1)


def _labels(ep: Any) -> np.ndarray:
    """The actions a head learns: the expert's where noise was injected, else the executed."""
    return np.asarray(ep.actions if ep.expert_actions is None else ep.expert_actions, np.float32)


def relative_chunks(ep: Any, reference: tuple[str, int, int], horizon: int) -> np.ndarray:
    """Raw ``(T, H, A)`` label chunks of an episode, the first ``j - i`` dimensions minus the
    reference columns of the observation at the chunk's first step."""
    part, i, j = reference
    labels = _labels(ep)
    ref = episode_obs(ep)[part].reshape(len(labels), -1)[:, i:j].astype(np.float32)
    chunks = labels[_chunk_index(len(labels), horizon)]
    chunks[..., : j - i] -= ref[:, None, :]
    return chunks


def fit_normalizer(episodes: Sequence[Any], lowdim_keys: Sequence[str],
                   relative: tuple[str, int, int] | None = None, horizon: int = 1
                   ) -> Normalizer:
    """Statistics of the actions (executed and, where noise was injected, the expert's) and of
    each low-dimensional observation part, over every step; with a ``relative`` reference
    (:func:`relative_reference`) also of the relative chunks of ``horizon`` steps
    (``"chunk"``)."""
    arrays = {"action": np.concatenate(
        [np.asarray(a, np.float32) for ep in episodes
         for a in (ep.actions, ep.expert_actions) if a is not None])}
    for k in lowdim_keys:
        arrays[k] = np.concatenate([episode_obs(ep)[k].reshape(len(ep.actions), -1)
                                    for ep in episodes]).astype(np.float32)
    if relative is not None:
        arrays["chunk"] = np.concatenate([relative_chunks(ep, relative, horizon).reshape(
            -1, arrays["action"].shape[1]) for ep in episodes])
    return Normalizer.fit(arrays)


@dataclass
class FlatData:
    """The dataset as flat per-step tensors (see the module docstring)."""

    lowdim: torch.Tensor
    images: dict[str, torch.Tensor]
    actions: torch.Tensor
    chunks: torch.Tensor
    targets: torch.Tensor | None
    history: torch.Tensor
    starts: np.ndarray
    lengths: np.ndarray
    #: the columns of ``lowdim`` that each low-dimensional part fills, ``{key: (start, stop)}``
    lowdim_columns: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_episodes(self) -> int:
        return len(self.starts)

    def sequences(self, episodes: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat indices ``(N, T_max)`` of whole episodes (padded by repeating the last step) and
        the mask of real steps."""
        lengths = self.lengths[list(episodes)]
        t_max = int(lengths.max())
        t = np.arange(t_max)[None, :]
        idx = self.starts[list(episodes)][:, None] + np.minimum(t, lengths[:, None] - 1)
        dev = self.actions.device
        return (torch.as_tensor(idx, device=dev),
                torch.as_tensor(t < lengths[:, None], device=dev))


def build_flat_data(episodes: Sequence[Any], obs_spec: dict, lowdim_keys: Sequence[str],
                    image_keys: Sequence[str], normalizer: Normalizer, horizon: int,
                    n_obs_steps: int, net: Any = None, device: torch.device | None = None,
                    relative: tuple[str, int, int] | None = None) -> FlatData:
    """Normalize and flatten the episodes.

    Parameters
    ----------
    episodes, obs_spec, lowdim_keys, image_keys
        The demonstrations and what :func:`dataset_spec` found in them.
    normalizer
        Maps actions and low-dim parts to ``[-1, 1]``.
    horizon, n_obs_steps
        Length of the action chunks and of the observation history.
    net
        A network with a memory gives its reconstruction targets of an episode's normalized
        actions (``net.memory_targets(actions)``, CAMP's); None, or a network without one, for
        policies that have no memory.
    device
        Where the tensors go (CPU when None).
    relative
        The reference of relative chunks (:func:`relative_reference`; the normalizer must have
        been fit with it); None: absolute chunks.
    """
    device = device if device is not None else torch.device("cpu")
    low, imgs, acts, chunks, targets, hist = [], {k: [] for k in image_keys}, [], [], [], []
    starts, lengths, offset = [], [], 0
    memory_targets = getattr(net, "memory_targets", None)
    for ep in episodes:
        obs = episode_obs(ep)
        t_len = len(ep.actions)
        if t_len == 0:
            continue
        a = torch.as_tensor(normalizer.normalize("action", ep.actions))
        parts = [normalizer.normalize(k, obs[k].reshape(t_len, -1)) for k in lowdim_keys]
        low.append(torch.as_tensor(np.concatenate(parts, axis=1) if parts
                                   else np.zeros((t_len, 0), np.float32)))
        for k in image_keys:
            imgs[k].append(torch.as_tensor(np.ascontiguousarray(
                to_chw(obs[k], obs_spec[k]["layout"]))))
        acts.append(a)
        if relative is None:
            labels = torch.as_tensor(normalizer.normalize("action", _labels(ep)))
            chunks.append(labels[torch.as_tensor(_chunk_index(t_len, horizon))])
        else:
            rel = relative_chunks(ep, relative, horizon)
            chunks.append(torch.as_tensor(normalizer.normalize(
                "chunk", rel.reshape(-1, rel.shape[-1])).reshape(rel.shape)))
        steps = torch.arange(t_len)
        hi = (steps[:, None] + torch.arange(-n_obs_steps + 1, 1)[None, :]).clamp(min=0)
        hist.append(hi + offset)
        target = memory_targets(a) if memory_targets is not None else None
        if target is not None:
            targets.append(target)
        starts.append(offset)
        lengths.append(t_len)
        offset += t_len
    if not acts:
        raise ValueError("the dataset holds no steps: every episode is empty")
    columns = lowdim_columns(obs_spec, lowdim_keys)
    return FlatData(
        lowdim=torch.cat(low).to(device), images={k: torch.cat(v).to(device) for k, v in imgs.items()},
        actions=torch.cat(acts).to(device), chunks=torch.cat(chunks).to(device),
        targets=torch.cat(targets).to(device) if targets else None,
        history=torch.cat(hist).to(device), starts=np.asarray(starts), lengths=np.asarray(lengths),
        lowdim_columns=columns)

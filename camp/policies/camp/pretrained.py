"""One memory pretraining, several finetunings: CAMP's pretrained memory kept and taken again.

Why: a search over the head training (``commitment``, ``rec_weight``, ``code_dropout``,
``alpha``, the step counts, ...) repeats the memory pretraining for every variant, although it
is the same one; on long episodes that is much of a fit (a ``cpu`` CAMP on one core: 15 of 50
min on Stack-Lego, ~70 of ~130 on Find-Track-v1 with 9000 pretraining steps; 3 of ~40 on
Multi-Goals).

Every CAMP fit with a run folder writes ``pretrained_memory.pt`` there when its pretraining
ends: the pretrained weights (memory, readout, observation encoders), the trainer's random
streams at that point, the pretraining's summary and log, and two keys of what made it:

* the *setting key*: method, seed, the data spec, digests of the demonstrations (observations,
  images, actions, memory targets) and every hyperparameter but :data:`HEAD_TRAINING_ONLY`
  (those the pretraining does not read: the head's training and build, the memory code's);
* the *start digest*: the pretrained modules' initial weights and buffers and the trainer's
  random streams as the pretraining started, which would catch a head setting that changed how
  the memory is initialised. (Training draws nothing from torch's global stream, which some
  import seeds at random in every process; a resumed fit matches an unstopped one without it.)

A fit given that file (``fit(..., memory_from=...)``, ``camp-cli train --memory-from``,
``camp-cli bench --memory-from``) whose keys are the same skips its pretraining and takes the
file's state instead: it then ends with the weights, bit for bit, that pretraining itself would
have given (``tests/test_pretrained_memory.py``), so the file is a cache and not a setting (it
is in neither the checkpoint's configuration nor the training-state fingerprint). A file of
another setting is refused, naming what differs.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch

FILE_NAME = "pretrained_memory.pt"
FORMAT_VERSION = 1

#: hyperparameters the pretraining does not read: the head's training, the head's build and the
#: memory code's (variants that differ in these alone share one pretraining; ``schedule``: every
#: schedule but ``joint`` pretrains the same way). The network is built on a forked random stream
#: seeded by the fit's seed, memory first; were a build to change the pretrained modules' initial
#: weights, the start digest would refuse the file.
HEAD_TRAINING_ONLY = frozenset({
    # head training
    "warmup_steps", "finetune_steps", "lr", "alpha", "commitment", "code_dropout", "rec_weight",
    "adam_betas", "ema_power", "batch_size", "obs_noise", "schedule",
    # the head and the memory code: build and inference
    "down_dims", "step_embed_dim", "kernel_size", "n_groups", "num_train_timesteps",
    "num_inference_steps", "ddim_spacing", "prediction_type", "n_action_steps",
    "vq", "codebook_size", "code_dim", "code_norm",
})

#: the network's parts the pretraining trains (top-level module names)
PRETRAINED_MODULES = ("memory", "lowdim", "image_encoder")


def _sha1(*tensors: torch.Tensor) -> str:
    h = hashlib.sha1()
    for t in tensors:
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def pretrained_state(net: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The weights and buffers of the modules the pretraining trains."""
    return {k: v for k, v in net.state_dict().items() if k.split(".")[0] in PRETRAINED_MODULES}


def setting_key(method: str, seed: int, cfg: dict[str, Any], spec: dict[str, Any],
                data: Any) -> dict[str, Any]:
    """What must match for another fit's pretraining to be this one's (JSON-able)."""
    from camp.base import jsonable

    images = [data.images[k] for k in sorted(data.images)]
    return {"method": method, "seed": int(seed),
            "config": {k: v for k, v in jsonable(cfg).items() if k not in HEAD_TRAINING_ONLY},
            "spec": jsonable(spec),
            "data_sha1": _sha1(data.lowdim, data.actions, *images,
                               *([data.targets] if data.targets is not None else []))}


def start_digest(net: torch.nn.Module, trainer: Any) -> str:
    """Digest of the pretrained modules' initial state and of the random streams, taken as the
    pretraining starts."""
    h = hashlib.sha1()
    for k, v in sorted(pretrained_state(net).items()):
        h.update(k.encode())
        h.update(_sha1(v).encode())
    h.update(json.dumps(trainer.rng.bit_generator.state, sort_keys=True, default=str).encode())
    h.update(_sha1(trainer.gen.get_state()).encode())
    return h.hexdigest()


def save(path: Path, key: dict[str, Any], digest: str, net: torch.nn.Module,
         trainer: Any) -> None:
    """Write the end of a pretraining (atomically)."""
    state = {"version": FORMAT_VERSION, "setting_key": json.dumps(key, sort_keys=True),
             "start_digest": digest, "weights": pretrained_state(net),
             "rng": trainer.rng.bit_generator.state, "gen": trainer.gen.get_state(),
             "summary": dict(trainer.summary),
             "history": [r for r in trainer.logger.history if r.get("stage") == "pretrain"]}
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def resolve(source: str | Path) -> Path:
    """``source`` is the file or a run folder holding it."""
    p = Path(source)
    if p.is_dir():
        p = p / FILE_NAME
    if not p.exists():
        raise FileNotFoundError(f"no pretrained memory at {p}: a CAMP fit with a run folder "
                                f"writes {FILE_NAME} there when its memory pretraining ends")
    return p


def load(source: str | Path, key: dict[str, Any], digest: str) -> dict[str, Any]:
    """The pretraining state in ``source`` if it is this fit's own, else ValueError naming what
    differs."""
    path = resolve(source)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ValueError(f"{path} is not a readable pretrained memory ({e})") from e
    if state.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path} is pretrained-memory format {state.get('version')}, this camp "
                         f"reads {FORMAT_VERSION}: pretrain here instead (drop --memory-from)")
    theirs = json.loads(state["setting_key"])
    mine = json.loads(json.dumps(key, sort_keys=True))
    if theirs != mine:
        raise ValueError(f"{path} is the pretraining of another setting "
                         f"({_differences(theirs, mine)}); only these may differ: {', '.join(sorted(HEAD_TRAINING_ONLY))}. Drop "
                         f"--memory-from to pretrain this setting's memory")
    if state["start_digest"] != digest:
        raise ValueError(f"{path} started from other initial weights or random streams than "
                         f"this fit (a head setting that changes how the network is built, or "
                         f"another torch version): drop --memory-from to pretrain here")
    return state


def _differences(theirs: dict[str, Any], mine: dict[str, Any]) -> str:
    out = []
    for part in ("method", "seed", "spec", "data_sha1"):
        if theirs.get(part) != mine.get(part):
            out.append({"data_sha1": "the demonstrations", "spec": "the data spec"}.get(part, part))
    a, b = theirs.get("config", {}), mine.get("config", {})
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            out.append(f"{k}: {a.get(k)!r} there, {b.get(k)!r} here")
    return "; ".join(out) or "unknown"

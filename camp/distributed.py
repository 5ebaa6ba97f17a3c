"""Training on several processes, GPUs or machines: PyTorch distributed data parallelism,
launched by ``torchrun``.

Why torchrun and ``torch.distributed`` rather than Hugging Face Accelerate: they come with
torch (no new dependency, nothing between the trainers and the process group), the same
launcher runs one machine (``--standalone``) or many (``--nnodes``, ``--rdzv-endpoint``), gloo
trains on CPUs and NCCL on GPUs, and our trainers keep their own loops, random streams and
resumable state (:mod:`camp.train_state`), which Accelerate's ``prepare``/``save_state`` would
duplicate. Why the gradient average is done in the optimizer step rather than by wrapping the
network in ``DistributedDataParallel``: the trainers compute their losses from several parts of
the network (encoders, memory, head) outside one ``forward``, and CAMP changes which parameters
train between stages; DDP's reducer only hooks a ``forward`` through its wrapper over a fixed
parameter set. One flat all-reduce per step is the same algorithm without the overlap of
communication with the backward pass, which matters little at these model sizes.

What a fit does when ``torchrun`` started it (``WORLD_SIZE`` > 1, see
:func:`data_parallel`):

* every process builds the same network from the seed; at the first step of each optimizer the
  weights are broadcast from rank 0, so that anything drawn at a stage start (CAMP's codebook
  initialisation) is rank 0's everywhere;
* process ``r`` draws its own samples and noise (its trainer is seeded with
  :func:`stream_seed`: ``seed + r * RANK_SEED_STRIDE``; rank 0 keeps the single-process
  streams) and takes
  ``batch_size / N`` of them per step (every ``*batch_size`` setting is split), so a step sees
  the global batch of a single-process step;
* gradients are averaged over the processes before each optimizer step, so all processes keep
  the same weights (a trainer that clips gradients, ACT's, clips each process's share before
  the average);
* a stop (Ctrl-C, SIGTERM) asked on any process stops all of them after the same step;
* only rank 0 writes the run folder (config, metrics, ``train_state.pt``, the checkpoint); a
  resumed run reads rank 0's state on every process, and ranks > 0 derive fresh streams from
  it (:func:`rank_streams`): a resumed multi-process run is statistically, not bitwise, the one
  that was stopped.

Use ``camp-cli train --num-processes N`` (it runs ``torchrun --standalone --nproc-per-node N``),
or run ``torchrun ... -m cli.main train ...`` yourself across machines.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import weakref
from typing import Any, Iterator

import numpy as np
import torch

#: seed offset between the data streams of two processes
RANK_SEED_STRIDE = 1_000_003


def world_size() -> int:
    """Processes in the training (1 without torchrun)."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_world_size()
    return int(os.environ.get("WORLD_SIZE", "1"))


def rank() -> int:
    """This process's rank (0 without torchrun)."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank()
    return int(os.environ.get("RANK", "0"))


def is_main() -> bool:
    """Whether this process writes the run folder (rank 0)."""
    return rank() == 0


def setup(device: torch.device) -> bool:
    """Join the process group torchrun describes (``WORLD_SIZE``, ``RANK``, ``MASTER_ADDR``,
    ...), with NCCL for CUDA and gloo otherwise; True when training is distributed."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return False
    if not torch.distributed.is_available():
        raise RuntimeError("this torch build has no torch.distributed: train in one process")
    if not torch.distributed.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend=backend)
    return True


def local_device(device: torch.device) -> torch.device:
    """The device of this process: ``cuda:LOCAL_RANK`` for CUDA (one GPU per process)."""
    if device.type == "cuda" and device.index is None and "LOCAL_RANK" in os.environ:
        index = int(os.environ["LOCAL_RANK"])
        torch.cuda.set_device(index)
        return torch.device("cuda", index)
    return device


def stream_seed(seed: int) -> int:
    """The seed of this process's trainer streams (data order, training noise): ``seed`` on
    rank 0 (a single-process fit's), ``seed + rank * RANK_SEED_STRIDE`` elsewhere."""
    return int(seed) + rank() * RANK_SEED_STRIDE


def split_batches(cfg: dict[str, Any], n: int) -> dict[str, Any]:
    """``cfg`` with every ``*batch_size`` divided by ``n`` (the per-process share)."""
    out = dict(cfg)
    for key, value in cfg.items():
        if key.endswith("batch_size") and isinstance(value, int) and n > 1:
            if value % n:
                raise ValueError(f"{key}={value} does not split over {n} processes: choose a "
                                 f"multiple of {n} (--set {key}=...) or another --num-processes")
            out[key] = value // n
    return out


def _derived(seed_material: bytes, r: int) -> int:
    return int.from_bytes(hashlib.sha256(seed_material + r.to_bytes(4, "little")).digest()[:8],
                          "little") % (2 ** 63 - 1)


def rank_streams(saved: dict[str, Any], r: int) -> dict[str, Any]:
    """A saved training state with its random streams (numpy ``rng``, torch ``gen``) replaced
    by ones derived from them and rank ``r`` (rank 0 keeps them)."""
    if r == 0:
        return saved
    out = dict(saved)
    if isinstance(saved.get("rng"), dict):
        seed = _derived(repr(saved["rng"]).encode(), r)
        out["rng"] = np.random.Generator(np.random.PCG64(seed)).bit_generator.state
    if isinstance(saved.get("gen"), torch.Tensor):
        seed = _derived(saved["gen"].numpy().tobytes(), r)
        out["gen"] = torch.Generator().manual_seed(seed).get_state()
    return out


class _Averager:
    """The optimizer step pre-hook: broadcast at an optimizer's first step, then average the
    gradients (and combine the stop requests) over the processes."""

    def __init__(self, state: Any) -> None:
        self.state = state
        self.seen: weakref.WeakSet = weakref.WeakSet()
        if state is not None:
            state.collective_stop = True

    def __call__(self, opt: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        dist = torch.distributed
        params = [p for g in opt.param_groups for p in g["params"]]
        if opt not in self.seen:
            self.seen.add(opt)
            with torch.no_grad():
                for p in params:
                    dist.broadcast(p.data, src=0)
        grads = [p for p in params if p.grad is not None]
        device = grads[0].grad.device if grads else params[0].device
        stop = float(bool(self.state is not None and self.state.stop_asked))
        flat = torch.cat([p.grad.reshape(-1) for p in grads]
                         + [torch.tensor([stop], device=device, dtype=torch.float32)])
        dist.all_reduce(flat)
        if self.state is not None and flat[-1].item() > 0:
            self.state.stop_requested = True
        flat = flat[:-1] / dist.get_world_size()
        offset = 0
        for p in grads:
            n = p.grad.numel()
            p.grad.copy_(flat[offset: offset + n].view_as(p.grad))
            offset += n


@contextlib.contextmanager
def data_parallel(state: Any = None) -> Iterator[None]:
    """Within: every optimizer step of this process averages its gradients with the other
    processes' (and combines their stop requests, for ``state``), when the process group is up;
    a no-op otherwise."""
    if not (torch.distributed.is_available() and torch.distributed.is_initialized()
            and torch.distributed.get_world_size() > 1):
        yield
        return
    from torch.optim.optimizer import register_optimizer_step_pre_hook

    handle = register_optimizer_step_pre_hook(_Averager(state))
    try:
        yield
    finally:
        handle.remove()


def launch_command(n: int, module_args: list[str]) -> list[str]:
    """The ``torchrun`` command running ``python -m cli.main <module_args>`` on ``n`` local
    processes."""
    import sys

    return [sys.executable, "-m", "torch.distributed.run", "--standalone",
            f"--nproc-per-node={int(n)}", "-m", "cli.main", *module_args]

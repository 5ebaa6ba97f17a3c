"""One process of a 2-process fit, launched by torchrun from tests/test_distributed.py: fits,
then writes what the test compares across the processes (not a test module itself).

Modes (the fourth argument):
- ``stop``: rank 1 alone gets SIGTERM at its 30th optimizer step, as from a scheduler that
  signals one process; record how the fit ended on each rank.
- ``resume``: go on from the saved state (or fit, without one); record the weights' digest and
  one of this rank's own gradients at its first optimizer step (before they are averaged), i.e.
  of the samples it drew.
"""

import hashlib
import json
import os
import signal
import sys

import torch
from torch.optim.optimizer import register_optimizer_step_pre_hook

import camp
from camp import distributed


def _digest(tensors) -> str:
    return hashlib.sha1(b"".join(t.detach().cpu().contiguous().numpy().tobytes()
                                 for t in tensors)).hexdigest()


def main(demos: str, run_dir: str, out_dir: str, mode: str) -> None:
    rank = distributed.rank()
    steps: list[int] = [0]
    first_grads: list[str] = []

    def hook(opt, args, kwargs):  # registered before the fit's own, so it runs first
        steps[0] += 1
        if mode == "stop" and rank == 1 and steps[0] == 30:
            os.kill(os.getpid(), signal.SIGTERM)
        if mode != "stop" and not first_grads:
            first_grads.append(_digest(p.grad for g in opt.param_groups for p in g["params"]
                                       if p.grad is not None))

    register_optimizer_step_pre_hook(hook)
    est = camp.CAMP(preset="smoke", seed=0, verbose=False, pretrain_steps=20, warmup_steps=20,
                    finetune_steps=20)
    record = {"rank": rank, "world": distributed.world_size(),
              "local_rank": int(os.environ["LOCAL_RANK"]), "threads": torch.get_num_threads()}
    try:
        est.fit(demos, run_dir=run_dir)
    except KeyboardInterrupt as e:
        record.update(stopped=str(e), optimizer_steps=steps[0])
    else:
        record.update(raw_weights_sha1=_digest(v for _, v in sorted(est.raw_state_.items())),
                      seed_after_fit=est.seed, optimizer_steps=steps[0],
                      first_local_grads_sha1=first_grads[0])
    with open(os.path.join(out_dir, f"rank{rank}.json"), "w") as f:
        json.dump(record, f)


if __name__ == "__main__":
    main(*sys.argv[1:5])

"""One process of a 2-process fit, launched by torchrun from tests/test_distributed.py: fits,
then writes what the test compares across the processes (not a test module itself)."""

import hashlib
import json
import os
import sys

import torch

import camp
from camp import distributed


def main(demos: str, run_dir: str, out_dir: str) -> None:
    est = camp.CAMP(preset="smoke", seed=0, verbose=False, pretrain_steps=20, warmup_steps=20,
                    finetune_steps=20)
    est.fit(demos, run_dir=run_dir)
    digest = hashlib.sha1(b"".join(v.detach().cpu().contiguous().numpy().tobytes()
                                   for _, v in sorted(est.raw_state_.items()))).hexdigest()
    rank = distributed.rank()
    record = {"rank": rank, "world": distributed.world_size(), "raw_weights_sha1": digest,
              "seed_after_fit": est.seed, "threads": torch.get_num_threads(),
              "local_rank": int(os.environ["LOCAL_RANK"])}
    with open(os.path.join(out_dir, f"rank{rank}.json"), "w") as f:
        json.dump(record, f)


if __name__ == "__main__":
    main(*sys.argv[1:4])

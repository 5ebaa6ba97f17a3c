"""The cheapest proof that the memory works: a cue POMDP (camp.synthetic) where the right final
action depends on a cue shown only at t = 0. CAMP must learn it; the memoryless DP, which sees
the last two observations, cannot beat chance."""

from __future__ import annotations

import torch

from camp import CAMP, DiffusionPolicy
from camp.synthetic import cue_dataset, cue_success_rate

BUDGET = dict(preset="smoke", verbose=False, pretrain_steps=150, warmup_steps=150,
              finetune_steps=100)


def test_camp_remembers_the_cue_and_dp_is_at_chance():
    torch.set_num_threads(1)
    data = cue_dataset(40, 16, seed=0)
    camp = CAMP(seed=0, **BUDGET).fit(data)
    dp = DiffusionPolicy(seed=0, **BUDGET).fit(data)
    camp_rate = cue_success_rate(camp.as_policy(), n_episodes=20)
    dp_rate = cue_success_rate(dp.as_policy(), n_episodes=20)
    dp_stochastic = cue_success_rate(dp.as_policy(deterministic=False), n_episodes=20)
    assert camp_rate >= 0.9, camp_rate
    assert dp_rate <= 0.7, dp_rate
    assert dp_stochastic <= 0.8, dp_stochastic
    # the memory was trained to reconstruct the past, and does better than its untrained start
    summary = camp.history_["summary"]
    first = next(r["pretrain/loss_rec"] for r in camp.history_["metrics"]
                 if "pretrain/loss_rec" in r)
    assert summary["pretrain_final_loss_rec"] < first

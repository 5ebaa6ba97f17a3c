"""Noise-injected (DART-style) demonstrations: collected on the real simulator, replayed exactly,
and trained on with the expert's actions as labels and the executed ones in the memory."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.spaces import Box

from camp.data import load_dataset, read_meta
from camp.evaluation.demos import ActionNoise, collect_demonstrations, replay_episode
from camp.data.normalize import Normalizer
from camp.data.flat import build_flat_data, infer_obs_spec


@pytest.fixture(scope="module")
def noisy_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("noisy") / "multigoals.h5"
    collect_demonstrations("MemoryT/MultiGoals-v0", 2, 0, out, obs_mode="keypoints",
                           action_noise=0.02, progress=False)
    return out


def test_noisy_collection_records_both_and_replays_exactly(noisy_demos):
    ds = load_dataset(noisy_demos)
    assert read_meta(noisy_demos)["source"]["action_noise"]["scale"] == 0.02
    for ep in ds:
        assert ep.success and ep.expert_actions is not None
        gap = np.abs(ep.actions - ep.expert_actions)
        # ~10 px stationary std on a 512 px range: clearly there, far from the range
        assert 3.0 < gap.mean() < 25.0
    res = replay_episode(noisy_demos, 1)
    assert res.exact and res.success


def test_noisy_collection_is_deterministic(noisy_demos, tmp_path):
    again = tmp_path / "again.h5"
    collect_demonstrations("MemoryT/MultiGoals-v0", 2, 0, again, obs_mode="keypoints",
                           action_noise=0.02, progress=False)
    for a, b in zip(load_dataset(noisy_demos), load_dataset(again)):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.expert_actions, b.expert_actions)


def test_action_noise_is_correlated_clipped_and_checked():
    space = Box(0.0, 512.0, (2,), np.float32)
    noise = ActionNoise(space, 0.05, seed=3)
    offsets = np.stack([noise(np.full(2, 256.0, np.float32)) - 256.0 for _ in range(4000)])
    assert abs(offsets.std() - 0.05 * 512) < 0.2 * 0.05 * 512
    lag1 = np.corrcoef(offsets[:-1, 0], offsets[1:, 0])[0, 1]
    assert 0.8 < lag1 < 0.97  # AR(1), rho 0.9: slow drift, not jitter
    edge = ActionNoise(space, 0.5, seed=0)
    assert all(0.0 <= v <= 512.0 for _ in range(100) for v in edge(np.zeros(2, np.float32)))
    with pytest.raises(ValueError, match="bounded"):
        ActionNoise(Box(-np.inf, np.inf, (2,)), 0.02, seed=0)
    with pytest.raises(ValueError, match="action_noise must be >= 0"):
        collect_demonstrations("MemoryT/MultiGoals-v0", 1, 0, "unused.h5", action_noise=-0.1)


def test_head_learns_the_expert_actions_and_memory_sees_the_executed(noisy_demos):
    ds = load_dataset(noisy_demos)
    episodes = list(ds)
    arrays = {"action": np.concatenate([np.concatenate([e.actions, e.expert_actions]) for e in episodes]),
              "state": np.concatenate([e.step_obs()["state"] for e in episodes])}
    norm = Normalizer.fit(arrays)
    spec = infer_obs_spec(episodes[0].step_obs())
    data = build_flat_data(episodes, spec, ["state"], [], norm, horizon=4, n_obs_steps=2, net=None,
                           device=torch.device("cpu"))
    first = episodes[0]
    np.testing.assert_allclose(data.chunks[: first.length, 0].numpy(),
                               norm.normalize("action", first.expert_actions), atol=1e-6)
    np.testing.assert_allclose(data.actions[: first.length].numpy(),
                               norm.normalize("action", first.actions), atol=1e-6)


def test_camp_fits_noisy_demonstrations(noisy_demos):
    import camp

    est = camp.CAMP(preset="smoke", seed=0, pretrain_steps=5, warmup_steps=5, finetune_steps=5)
    est.fit(str(noisy_demos))
    ep = load_dataset(noisy_demos)[0]
    # the normalizer spans the executed and the expert actions alike
    lo, hi = est.normalizer_.stats["action"]["min"], est.normalizer_.stats["action"]["max"]
    both = np.concatenate([ep.actions, ep.expert_actions])
    assert np.all(both.min(0) >= lo - 1e-4) and np.all(both.max(0) <= hi + 1e-4)
    action, _ = est.predict({"state": ep.obs["state"][0]})
    assert action.shape == (2,)

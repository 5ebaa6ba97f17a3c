"""Relative chunks and inputs: with ``relative_actions`` the head learns targets relative to the
hand and ``predict`` still returns absolute targets; ``relative_obs`` gives the head an
object's position minus the hand's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from camp.data import Dataset, Episode
from camp.data.flat import relative_chunks
from camp.policies import make_policy

T = 20


def _tracking_dataset(n: int = 6) -> Dataset:
    """The first action follows the hand (``proprio[0] + 0.01``); the hand starts elsewhere in
    each episode. The second action dimension is a constant the data never change."""
    eps = []
    for i in range(n):
        hand = np.linspace(0.1 * i, 0.1 * i + 1.0, T).astype(np.float32)
        proprio = np.stack([hand, np.full(T, 0.2), np.zeros(T)], 1).astype(np.float32)
        state = np.stack([np.full(T, 0.1 * i), np.linspace(0, 1, T)], 1).astype(np.float32)
        actions = np.stack([hand + 0.01, np.zeros(T)], 1).astype(np.float32)
        eps.append(Episode(obs={"state": state, "proprio": proprio}, actions=actions,
                           success=True))
    return Dataset(eps)


def test_relative_chunks_add_back_to_the_absolute_chunks():
    """The flat data hold normalized relative chunks; unnormalized and with the reference
    columns of the chunk's first observation added back, they are the absolute label chunks
    (padded with the last action past the episode end)."""
    est = make_policy("dp", preset="smoke", relative_actions="proprio[0:1]", seed=0)
    cfg, spec, normalizer, _, data = est._prepare(_tracking_dataset())
    assert spec["relative_reference"] == ["proprio", 0, 1] and "chunk" in normalizer.stats
    ep = _tracking_dataset().episodes[2]
    s = int(data.starts[2])
    rel = normalizer.unnormalize("chunk", data.chunks[s: s + T]).numpy()
    h = cfg["horizon"]
    idx = np.minimum(np.arange(T)[:, None] + np.arange(h)[None], T - 1)
    absolute = ep.actions[idx]
    np.testing.assert_allclose(rel[..., 0] + ep.obs["proprio"][:, None, 0], absolute[..., 0],
                               atol=1e-5)
    np.testing.assert_allclose(rel[..., 1], absolute[..., 1], atol=1e-6)
    np.testing.assert_allclose(relative_chunks(ep, ("proprio", 0, 1), h)[..., 0],
                               absolute[..., 0] - ep.obs["proprio"][:, None, 0], atol=1e-6)


@pytest.mark.parametrize("method", ["dp", "camp"])
def test_predict_adds_the_hand_back_even_far_outside_the_training_range(method, tmp_path):
    """A hand at 7 (the data span 0 to 1.5): a relative policy's first action is the hand plus
    an offset of the training chunks, which an absolute policy cannot reach (its targets are
    clipped to the range it saw). Save and load give the same actions."""
    ds = _tracking_dataset()
    rel = make_policy(method, preset="smoke", relative_actions="proprio[0:1]", seed=0).fit(ds)
    absolute = make_policy(method, preset="smoke", seed=0).fit(ds)
    obs = {"state": np.array([0.2, 0.5], np.float32),
           "proprio": np.array([7.0, 0.2, 0.0], np.float32)}
    lo, hi = rel.normalizer_.stats["chunk"]["min"][0], rel.normalizer_.stats["chunk"]["max"][0]
    a, _ = rel.predict(obs)
    assert 7.0 + lo - 1e-4 <= a[0] <= 7.0 + hi + 1e-4
    assert a[1] == 0.0  # a constant dimension keeps its constant
    b, _ = absolute.predict(obs)
    assert b[0] <= float(absolute.normalizer_.stats["action"]["max"][0]) + 1e-4
    rel.save(tmp_path / "rel")
    again = type(rel).load(tmp_path / "rel")
    np.testing.assert_array_equal(again.predict(obs)[0], a)


def test_relative_actions_refused_where_it_cannot_work():
    ds = _tracking_dataset(2)
    with pytest.raises(ValueError, match=r"relative_actions names 'tcp'.*\['proprio', 'state'\]"):
        make_policy("dp", preset="smoke", relative_actions="tcp", seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"names 3 columns, but the actions have 2"):
        make_policy("dp", preset="smoke", relative_actions="proprio", seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"'proprio' has 3 columns"):
        make_policy("dp", preset="smoke", relative_actions="proprio[2:5]", seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"PTP.*relative_actions"):
        make_policy("ptp", preset="smoke", relative_actions="proprio[0:1]", seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"must name observation columns"):
        make_policy("dp", preset="smoke", relative_actions=3, seed=0).fit(ds)


@pytest.mark.parametrize("method", ["dp", "camp"])
def test_relative_obs_are_the_normalized_differences_and_survive_save_and_load(method, tmp_path):
    """The low-dim path sees the observation and then ``state[0:2] - proprio[0:2]``, each
    difference min-max normalized over the demonstrations (so within [-1, 1] on them); the
    policy takes the same observations as without, and a loaded copy acts the same."""
    from camp.data.normalize import Normalizer

    ds = _tracking_dataset()
    est = make_policy(method, preset="smoke", relative_obs={"state[0:2]": "proprio[0:2]"},
                      seed=0)
    _, spec, normalizer, net, data = est._prepare(ds)
    feats = net.encode(data.lowdim, {})["lowdim"]  # identity encoder: the inputs themselves
    assert feats.shape[1] == data.lowdim.shape[1] + 2
    raw = np.concatenate([ep.obs["state"][:T] - ep.obs["proprio"][:T, :2] for ep in ds.episodes])
    want = Normalizer.fit({"d": raw}).normalize("d", raw)
    np.testing.assert_allclose(feats[:, -2:].detach().numpy(), want, atol=1e-5)
    torch.testing.assert_close(feats[:, :-2], data.lowdim)
    est.fit(ds)
    obs = {"state": np.array([0.2, 0.5], np.float32),
           "proprio": np.array([0.4, 0.2, 0.0], np.float32)}
    a, _ = est.predict(obs)
    est.save(tmp_path / "p")
    np.testing.assert_array_equal(type(est).load(tmp_path / "p").predict(obs)[0], a)


def test_relative_obs_refused_when_the_columns_do_not_pair():
    ds = _tracking_dataset(2)
    with pytest.raises(ValueError, match=r"'proprio' must name as many columns \(2\)"):
        make_policy("dp", preset="smoke", relative_obs={"state": "proprio"}, seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"relative_obs names 'cube'"):
        make_policy("dp", preset="smoke", relative_obs={"cube": "proprio[0:2]"}, seed=0).fit(ds)
    with pytest.raises(ValueError, match=r"relative_obs must map observation columns"):
        make_policy("dp", preset="smoke", relative_obs=["state"], seed=0).fit(ds)

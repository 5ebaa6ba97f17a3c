"""The diffusion head: U-Net shapes, cached FiLM == plain forward, overfitting a tiny dataset."""

from __future__ import annotations

import pytest
import torch

from camp.nn.diffusion import DiffusionHead
from camp.nn.unet import ConditionalUnet1D


def test_unet_shapes_and_horizon_check():
    net = ConditionalUnet1D(3, 10, down_dims=(16, 32, 64), step_embed_dim=16)
    out = net(torch.randn(4, 8, 3), torch.randint(0, 100, (4,)), torch.randn(4, 10))
    assert out.shape == (4, 8, 3)
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(4, 6, 3), torch.randint(0, 100, (4,)), torch.randn(4, 10))
    with pytest.raises(ValueError, match="horizon"):
        DiffusionHead(3, 6, 10, down_dims=(16, 32, 64), step_embed_dim=16)


def test_cached_film_equals_plain_forward():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16).eval()
    cond = torch.randn(3, 5)
    x = torch.randn(3, 8, 2)
    ts = head.infer_scheduler.timesteps
    films = head.unet.film_for_sampling(ts, cond)
    with torch.no_grad():
        for i in (0, 7, len(ts) - 1):
            plain = head.unet(x, ts[i].repeat(3), cond)
            cached = head.unet.forward_film(x, films[i])
            torch.testing.assert_close(plain, cached, atol=1e-5, rtol=1e-5)


def test_condition_changes_the_prediction():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16).eval()
    x, t = torch.randn(1, 8, 2), torch.tensor([50])
    with torch.no_grad():
        a = head.unet(x, t, torch.zeros(1, 5))
        b = head.unet(x, t, torch.ones(1, 5))
    assert (a - b).abs().max() > 1e-4


def test_head_overfits_a_tiny_dataset():
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    horizon, adim = 8, 2
    s = torch.linspace(0, 1, horizon)
    # four conditions, four distinct smooth chunks in [-1, 1]
    chunks = torch.stack([torch.stack([0.8 * s - 0.4, -0.5 + 0 * s], -1),
                          torch.stack([-0.8 * s + 0.4, 0.5 + 0 * s], -1),
                          torch.stack([0.6 * torch.sin(6 * s), 0.3 * s], -1),
                          torch.stack([-0.7 + 0 * s, 0.7 - s], -1)])
    cond = torch.eye(4)
    head = DiffusionHead(adim, horizon, 4, down_dims=(32, 64), step_embed_dim=32)
    opt = torch.optim.AdamW(head.parameters(), lr=2e-3)
    for _ in range(500):
        idx = torch.randint(0, 4, (64,), generator=g)
        loss = head.loss(chunks[idx], cond[idx], g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    head.eval()
    samples = head.sample(cond.repeat(4, 1), torch.randn(16, horizon, adim, generator=g))
    err = (samples - chunks.repeat(4, 1, 1)).abs()
    assert float(err.mean()) < 0.05
    # every sample lands nearest to the chunk of its own condition
    dist = (samples[:, None] - chunks[None]).abs().mean((2, 3))  # (16, 4)
    assert torch.equal(dist.argmin(1), torch.arange(4).repeat(4))
    # the four chunks differ by far more than that
    assert float((chunks[0] - chunks[1]).abs().mean()) > 0.5


def test_traced_sampling_equals_eager_for_any_batch():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32, 64), step_embed_dim=16).eval()
    fast = head.traced_forward()
    for b in (1, 3):
        cond, noise = torch.randn(b, 5), torch.randn(b, 8, 2)
        torch.testing.assert_close(head.sample(cond, noise, fast), head.sample(cond, noise),
                                   atol=1e-5, rtol=1e-4)

"""The vector quantizer: nearest code, straight-through gradients, codebook use."""

from __future__ import annotations

import math

import pytest
import torch

from camp.nn.vq import VectorQuantizer, perplexity, usage


def test_forward_is_the_nearest_code():
    torch.manual_seed(0)
    vq = VectorQuantizer(16, 4, beta=0.25)
    h = torch.randn(50, 4)
    hq, loss, idx = vq(h)
    d = torch.cdist(h, vq.codebook)
    assert torch.equal(idx, d.argmin(1))
    torch.testing.assert_close(hq, vq.codebook[idx])
    expected = ((h - vq.codebook[idx]) ** 2).mean() * 1.25
    assert float(loss.detach()) == pytest.approx(float(expected.detach()), rel=1e-5)


def test_straight_through_passes_gradients_to_the_encoder():
    torch.manual_seed(0)
    encoder = torch.nn.Linear(3, 8)
    vq = VectorQuantizer(32, 8, beta=0.25)
    x = torch.randn(20, 3)
    h = encoder(x)
    h.retain_grad()
    hq, vq_loss, _ = vq(h)
    w = torch.randn_like(hq)
    (hq * w).sum().backward()
    # d(hq)/d(h) is the identity
    torch.testing.assert_close(h.grad, w)
    assert encoder.weight.grad is not None and encoder.weight.grad.abs().sum() > 0
    # the codebook learns from the codebook term only, the encoder also from the commitment term
    vq.zero_grad()
    encoder.zero_grad()
    h = encoder(x)
    _, vq_loss, _ = vq(h)
    vq_loss.backward()
    assert vq.codebook.grad.abs().sum() > 0
    assert encoder.weight.grad.abs().sum() > 0


def test_codebook_initialised_from_data_is_used():
    g = torch.Generator().manual_seed(0)
    centers = torch.randn(6, 8, generator=g) * 3
    data = centers[torch.randint(0, 6, (600,), generator=g)] + 0.05 * torch.randn(600, 8,
                                                                                  generator=g)
    vq = VectorQuantizer(32, 8, beta=0.25)
    vq.init_from(data, g)
    _, _, idx = vq(data)
    assert perplexity(idx, 32) > 3.0
    assert usage(idx, 32) >= 6 / 32


def test_perplexity_bounds():
    assert perplexity(torch.zeros(100, dtype=torch.long), 8) == pytest.approx(1.0)
    assert perplexity(torch.arange(8).repeat(10), 8) == pytest.approx(8.0)
    assert perplexity(torch.tensor([0, 0, 1, 1]), 8) == pytest.approx(2.0)
    assert usage(torch.tensor([0, 3, 3]), 8) == pytest.approx(2 / 8)
    assert math.isfinite(perplexity(torch.tensor([], dtype=torch.long), 8))


def test_sequences_quantize_row_by_row():
    """(B, T, d) memory states quantize to (B, T) indices, each the nearest code of its row."""
    torch.manual_seed(0)
    vq = VectorQuantizer(16, 4, beta=0.25)
    h = torch.randn(3, 5, 4)
    hq, _, idx = vq(h)
    assert idx.shape == (3, 5) and hq.shape == h.shape
    flat = vq.indices(h.reshape(15, 4))
    assert torch.equal(idx.reshape(-1), flat)
    torch.testing.assert_close(hq, vq.codebook[idx])


def test_codebook_starts_uniform_in_plus_minus_one_over_k():
    torch.manual_seed(0)
    k = 64
    cb = VectorQuantizer(k, 32, beta=0.25).codebook.detach()
    assert cb.min() >= -1.0 / k and cb.max() <= 1.0 / k
    assert cb.min() < -0.9 / k and cb.max() > 0.9 / k and abs(float(cb.mean())) < 0.1 / k


def test_perplexity_of_a_single_index_is_one():
    assert perplexity(torch.tensor([3]), 8) == pytest.approx(1.0)

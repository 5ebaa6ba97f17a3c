"""The memory's parts: the DCT/DFT/raw targets, the losses' conventions, streaming == training."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from camp.nn.memory import (ActionMemory, TrajectoryBasis, consistency_loss, dct_basis, dft_basis,
                         past_windows, reconstruction_loss)


def test_dct_basis_is_orthonormal():
    b = dct_basis(300, 32)
    assert b.shape == (300, 32)
    np.testing.assert_allclose(b.T @ b, np.eye(32), atol=1e-10)
    full = dct_basis(50, 50)
    np.testing.assert_allclose(full @ full.T, np.eye(50), atol=1e-10)


def test_dct_basis_matches_scipy_dct_ii():
    fft = pytest.importorskip("scipy.fft")
    x = np.random.default_rng(0).normal(size=64)
    np.testing.assert_allclose(dct_basis(64, 10).T @ x, fft.dct(x, type=2, norm="ortho")[:10],
                               atol=1e-10)


def test_dct_basis_takes_every_k_from_one_to_the_length_and_refuses_the_rest():
    """k = 1 (the mean alone) and k = L (the whole basis) are valid; k = 0 and k > L are errors
    that say what is allowed."""
    one = dct_basis(40, 1)
    np.testing.assert_allclose(one, np.full((40, 1), 1.0 / math.sqrt(40)), atol=1e-12)
    assert dct_basis(40, 40).shape == (40, 40)
    for bad in (0, 41):
        with pytest.raises(ValueError, match="1 <= k <= length"):
            dct_basis(40, bad)


def test_smooth_trajectory_is_reconstructed_from_k_coefficients():
    length, k = 300, 32
    s = np.linspace(0.0, 1.0, length)
    smooth = np.stack([np.sin(2 * np.pi * s) + 0.3 * s ** 2, np.cos(3 * s) - s], axis=1)
    basis = TrajectoryBasis("dct", length, k, gamma=1.0)
    x = torch.as_tensor(smooth, dtype=torch.float32)
    rec = basis.reconstruct(basis.coefficients(x))
    rel = float((rec - x).norm() / x.norm())
    assert rel < 1e-2
    # white noise is not low-frequency: K of 300 coefficients keep only ~K/L of its energy
    noise = torch.as_tensor(np.random.default_rng(1).normal(size=(length, 2)), dtype=torch.float32)
    rel_noise = float((basis.reconstruct(basis.coefficients(noise)) - noise).norm() / noise.norm())
    assert rel_noise > 0.9


def test_dft_target_matches_its_definition():
    length, k = 40, 6
    b, freqs = dft_basis(length, k)
    assert b.shape == (length, 2 * k - 1)
    np.testing.assert_allclose(b.T @ b, np.eye(2 * k - 1), atol=1e-10)
    x = np.random.default_rng(0).normal(size=length)
    c = b.T @ x
    spec = np.fft.rfft(x)
    scale = np.where(np.arange(k) == 0, math.sqrt(1.0 / length), math.sqrt(2.0 / length))
    np.testing.assert_allclose(c[0], scale[0] * spec[0].real, atol=1e-10)
    for f in range(1, k):
        np.testing.assert_allclose(c[2 * f - 1], scale[f] * spec[f].real, atol=1e-10)
        np.testing.assert_allclose(c[2 * f], -scale[f] * spec[f].imag, atol=1e-10)
    assert list(freqs[:5]) == [0, 1, 1, 2, 2]
    # a periodic signal made of frequencies < k is reconstructed exactly
    n = np.arange(length)
    periodic = 0.5 + np.cos(2 * np.pi * 2 * n / length) - 0.7 * np.sin(2 * np.pi * 5 * n / length)
    np.testing.assert_allclose(b @ (b.T @ periodic), periodic, atol=1e-10)


def test_raw_target_is_the_window_itself():
    basis = TrajectoryBasis("raw", 12, 32, gamma=3.0)
    x = torch.randn(5, 12, 3)
    torch.testing.assert_close(basis.coefficients(x), x)
    torch.testing.assert_close(basis.reconstruct(x), x)
    assert torch.all(basis.weights == 1)


def test_frequency_weights():
    basis = TrajectoryBasis("dct", 100, 32, gamma=2.0)
    w = basis.weights.numpy()
    assert w[0] == pytest.approx(1.0)
    assert w[-1] == pytest.approx(math.exp(-2.0))
    assert np.all(np.diff(w) < 0)
    assert TrajectoryBasis("dct", 10, 32, gamma=1.0).num_coefficients == 10  # K = min(K, L)


def test_past_windows_order_and_edge_padding():
    a = torch.arange(1, 6, dtype=torch.float32)[:, None]  # a_0..a_4 = 1..5
    w = past_windows(a, 3)[..., 0]
    # slot j at step t holds a_{t-1-j}; before the start: a_0
    assert w[0].tolist() == [1, 1, 1]
    assert w[1].tolist() == [1, 1, 1]
    assert w[2].tolist() == [2, 1, 1]
    assert w[4].tolist() == [4, 3, 2]


def test_consistency_is_zero_for_a_perfect_memory_and_not_for_a_shifted_one():
    torch.manual_seed(0)
    actions = torch.randn(2, 30, 2)
    perfect = torch.stack([past_windows(a, 10) for a in actions])  # (B, T, L, D)
    loss = consistency_loss(perfect, [1, 2, 4, 8])
    assert float(loss) == 0.0
    shifted = torch.stack([past_windows(a, 10) for a in actions.roll(1, dims=1)])
    shifted[:, ::2] = perfect[:, ::2]  # every other step remembers the wrong (shifted) past
    assert float(consistency_loss(shifted, [1, 2, 4, 8])) > 0.1
    # the mask excludes padded steps: garbage there is not counted
    mask = torch.ones(2, 30, dtype=torch.bool)
    mask[:, 25:] = False
    junk = perfect.clone()
    junk[:, 25:] = 100.0
    assert float(consistency_loss(junk, [1, 2, 4, 8], mask)) == 0.0


def test_reconstruction_loss_weights_and_mask():
    pred = torch.zeros(1, 2, 3, 1)
    target = torch.ones(1, 2, 3, 1)
    w = torch.tensor([1.0, 0.5, 0.25])
    assert float(reconstruction_loss(pred, target, w)) == pytest.approx(1.75)
    target[0, 1] = 10.0
    mask = torch.tensor([[True, False]])
    assert float(reconstruction_loss(pred, target, w, mask)) == pytest.approx(1.75)


def test_streaming_equals_full_sequence():
    torch.manual_seed(0)
    basis = TrajectoryBasis("dct", 20, 8, 1.0)
    mem = ActionMemory(5, 16, 2, basis, 2).eval()
    with torch.no_grad():
        mem.start_token.normal_()
    x = torch.randn(3, 20, 5)
    with torch.no_grad():
        full = mem(x)
        state = mem.initial_state(3)
        steps = []
        for t in range(20):
            inp = mem.start_token.expand(3, -1) if t == 0 else x[:, t - 1]
            h, state = mem.step(inp, state)
            steps.append(h)
    torch.testing.assert_close(torch.stack(steps, 1), full, atol=1e-6, rtol=1e-5)
    # h_t never sees x_t or later
    x2 = x.clone()
    x2[:, 10:] = 0
    with torch.no_grad():
        torch.testing.assert_close(mem(x2)[:, :11], full[:, :11])
        assert not torch.allclose(mem(x2)[:, 12:], full[:, 12:])


def test_reconstruction_loss_is_zero_only_for_the_true_coefficients():
    torch.manual_seed(0)
    target = torch.randn(2, 7, 4, 3)
    w = torch.tensor([1.0, 0.5, 0.25, 0.125])
    assert float(reconstruction_loss(target.clone(), target, w)) == 0.0
    # the sign matters: the negated coefficients cost 4x the squared norm, weighted
    expected = float(((2 * target) ** 2).sum(-1).mul(w).sum(-1).mean())
    assert float(reconstruction_loss(-target, target, w)) == pytest.approx(expected, rel=1e-5)
    # every step masked out: no loss (not a division by zero)
    none = torch.zeros(2, 7, dtype=torch.bool)
    assert float(reconstruction_loss(-target, target, w, none)) == 0.0


def test_consistency_skips_offsets_it_cannot_compare():
    torch.manual_seed(0)
    recon = torch.randn(2, 6, 4, 1)  # T = 6, L = 4
    for offsets in ([0], [-1], [4], [6, 9]):  # N <= 0, N >= L, N >= T
        loss = consistency_loss(recon, offsets)
        assert float(loss) == 0.0 and torch.isfinite(loss)
    assert float(consistency_loss(recon, [1])) > 0.0
    # only N = 3 counts among [3, 4]: the same as [3] alone
    torch.testing.assert_close(consistency_loss(recon, [3, 4]), consistency_loss(recon, [3]))
    # offset 1, by hand: slot j at t against slot j + 1 at t + 1
    by_hand = ((recon[:, :-1, :3] - recon[:, 1:, 1:]) ** 2).sum(-1).mean()
    torch.testing.assert_close(consistency_loss(recon, [1]), by_hand)
    # no valid pair: no loss
    mask = torch.zeros(2, 6, dtype=torch.bool)
    mask[:, 0] = True
    assert float(consistency_loss(recon, [1, 2], mask)) == 0.0


def test_two_coefficient_weights_and_the_initial_state():
    basis = TrajectoryBasis("dct", 10, 2, gamma=1.5)
    assert basis.weights.tolist() == pytest.approx([1.0, math.exp(-1.5)])
    dft = TrajectoryBasis("dft", 10, 3, gamma=1.0)
    assert dft.weights.tolist() == pytest.approx([1.0, math.exp(-0.5), math.exp(-0.5),
                                                  math.exp(-1.0), math.exp(-1.0)])
    mem = ActionMemory(5, 16, 2, basis, 3)
    h, c = mem.initial_state(4)
    assert h.shape == c.shape == (2, 4, 16) and not h.any() and not c.any()
    coef = mem.coefficients(torch.randn(4, 7, 16))
    assert coef.shape == (4, 7, 2, 3)


def test_losses_count_every_valid_pair_and_step_and_stay_float32():
    torch.manual_seed(1)
    recon = torch.randn(1, 6, 4, 2)
    # an offset it cannot compare does not end the loop: [4, 2] is [2] alone
    torch.testing.assert_close(consistency_loss(recon, [4, 2]), consistency_loss(recon, [2]))
    # exactly one valid pair (steps 2 and 3) still counts, and only it
    mask = torch.zeros(1, 6, dtype=torch.bool)
    mask[0, 2:4] = True
    one_pair = ((recon[0, 2, :3] - recon[0, 3, 1:]) ** 2).sum(-1).mean()
    torch.testing.assert_close(consistency_loss(recon, [1], mask), one_pair)
    # the masked reconstruction loss is the mean over the valid steps (three of five here)
    pred, target = torch.zeros(1, 5, 2, 1), torch.randn(1, 5, 2, 1)
    w = torch.tensor([1.0, 0.5])
    keep = torch.tensor([[True, False, True, True, False]])
    per_step = ((target ** 2).sum(-1) * w).sum(-1)[0]
    expected = per_step[[0, 2, 3]].mean()
    torch.testing.assert_close(reconstruction_loss(pred, target, w, keep), expected)
    # the buffers are float32 (a float64 weight vector would turn every loss into float64)
    for kind in ("dct", "dft", "raw"):
        basis = TrajectoryBasis(kind, 8, 3, gamma=1.0)
        assert basis.weights.dtype == basis.basis.dtype == torch.float32
        assert basis.weights.shape == (basis.num_coefficients,)
        coef = basis.coefficients(torch.randn(2, 8, 2))
        assert reconstruction_loss(coef, coef + 1, basis.weights).dtype == torch.float32


def test_dft_basis_clamps_k_to_half_the_length_and_refuses_bad_sizes():
    for length in (7, 8):  # odd and even: at most ceil(L / 2) frequencies
        top = (length + 1) // 2
        for k in (top, top + 1, 50):
            b, freqs = dft_basis(length, k)
            assert b.shape == (length, 2 * top - 1) and int(freqs.max()) == top - 1
            np.testing.assert_allclose(b.T @ b, np.eye(2 * top - 1), atol=1e-10)
    assert dft_basis(1, 3)[0].shape == (1, 1)  # a one-step window: the constant column alone
    assert dft_basis(6, 1)[0].shape == (6, 1)  # k = 1: the constant column alone
    for length, k in ((0, 3), (5, 0), (-1, 2)):
        with pytest.raises(ValueError, match="length >= 1 and k >= 1"):
            dft_basis(length, k)
    with pytest.raises(ValueError, match="recon_target must be one of"):
        TrajectoryBasis("wavelet", 8, 3, gamma=1.0)

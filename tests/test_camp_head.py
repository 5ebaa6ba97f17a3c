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


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
def test_head_overfits_a_tiny_dataset(prediction_type):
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
    head = DiffusionHead(adim, horizon, 4, down_dims=(32, 64), step_embed_dim=32,
                         prediction_type=prediction_type)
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


def test_a_sample_predicting_head_is_trained_on_the_chunk_and_samples_what_it_predicts():
    """``prediction_type="sample"``: the loss is the error against the clean chunk, and DDIM
    with a U-Net that always predicts a chunk ends exactly on it (whatever the noise)."""
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16,
                         prediction_type="sample")
    chunk = torch.linspace(-0.5, 0.5, 16).reshape(1, 8, 2)
    head.unet.forward = lambda x, k, cond: chunk.expand_as(x)
    assert float(head.loss(chunk.repeat(3, 1, 1), torch.zeros(3, 5))) == 0.0
    out = head.sample(torch.zeros(2, 5), torch.randn(2, 8, 2),
                      forward=lambda x, film: chunk.expand_as(x))
    torch.testing.assert_close(out, chunk.expand(2, 8, 2))
    with pytest.raises(ValueError, match="prediction_type must be 'epsilon' or 'sample'"):
        DiffusionHead(2, 8, 5, down_dims=(16, 32), prediction_type="v_prediction")


def test_traced_sampling_equals_eager_for_any_batch():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32, 64), step_embed_dim=16).eval()
    fast = head.traced_forward()
    for b in (1, 3):
        cond, noise = torch.randn(b, 5), torch.randn(b, 8, 2)
        torch.testing.assert_close(head.sample(cond, noise, fast), head.sample(cond, noise),
                                   atol=1e-5, rtol=1e-4)


def _point_mass_denoiser(head: DiffusionHead, x0: torch.Tensor):
    """The exact noise prediction for data that is always ``x0``: ``eps = (x_t - sqrt(abar_t) x0)
    / sqrt(1 - abar_t)``; called once per DDIM step, in the order of the sampler's timesteps."""
    abar = head.infer_scheduler.alphas_cumprod
    steps = iter(head.infer_scheduler.timesteps.tolist())

    def forward(x, _films):
        a = abar[next(steps)]
        return (x - a.sqrt() * x0) / (1 - a).sqrt()
    return forward


@pytest.mark.parametrize("spacing, first", [("leading", 90), ("trailing", 99)])
def test_ddim_with_an_exact_denoiser_returns_the_data_and_clips_to_the_action_range(spacing, first):
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16, num_inference_steps=16,
                         ddim_spacing=spacing).eval()
    ts = head.infer_scheduler.timesteps.tolist()
    assert len(ts) == 16 and ts[0] == first and ts == sorted(ts, reverse=True)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(3, 8, 2, generator=g) * 1.6 - 0.8
    noise = torch.randn(3, 8, 2, generator=g)
    out = head.sample(torch.zeros(3, 5), noise, _point_mass_denoiser(head, x0))
    # deterministic DDIM (eta = 0) ending at alpha_bar = 1 gives back the data itself
    torch.testing.assert_close(out, x0, atol=1e-4, rtol=0)
    far = torch.full((1, 8, 2), 3.0)  # outside [-1, 1]: the sample is clipped to the range
    out = head.sample(torch.zeros(1, 5), torch.randn(1, 8, 2, generator=g),
                      _point_mass_denoiser(head, far))
    assert float(out.abs().max()) <= 1.0 + 1e-6 and float(out.min()) > 0.9
    with pytest.raises(ValueError, match="ddim_spacing must be 'leading' or 'trailing'"):
        DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16, ddim_spacing="linspace")


def test_training_loss_is_the_noise_prediction_error_on_the_ddpm_schedule():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16, num_train_timesteps=100)
    actions, cond = torch.rand(4, 8, 2) * 2 - 1, torch.randn(4, 5)
    # the same draws the loss makes: noise, then the diffusion steps k in [0, 100)
    g = torch.Generator().manual_seed(3)
    noise = torch.randn(actions.shape, generator=g)
    k = torch.randint(0, 100, (4,), generator=g)
    abar = head.train_scheduler.alphas_cumprod[k][:, None, None]
    noisy = abar.sqrt() * actions + (1 - abar).sqrt() * noise
    with torch.no_grad():
        err = (head.unet(noisy, k, cond) - noise) ** 2  # (B, H, A)
        plain = head.loss(actions, cond, torch.Generator().manual_seed(3))
        w = torch.zeros(8)
        w[:3] = torch.tensor([1.0, 2.0, 1.0])
        weighted = head.loss(actions, cond, torch.Generator().manual_seed(3), weights=w)
    torch.testing.assert_close(plain, err.mean())
    by_hand = (err * w[None, :, None]).sum() / (w.sum() * 4 * 2)
    torch.testing.assert_close(weighted, by_hand)
    # the schedule is Diffusion Policy's: squared-cosine betas, noise almost pure at the end
    assert head.train_scheduler.config.beta_schedule == "squaredcos_cap_v2"
    assert head.num_train_timesteps == 100
    assert float(head.train_scheduler.alphas_cumprod[-1]) < 1e-3 < float(head.train_scheduler.alphas_cumprod[0])


def test_the_head_defaults_are_diffusion_policy_s_and_its_sizes_reach_the_unet():
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32))
    assert head.num_train_timesteps == head.train_scheduler.config.num_train_timesteps == 100
    assert len(head.infer_scheduler.timesteps) == 16
    assert head.unet.time_mlp[1].in_features == 128  # the diffusion-step embedding
    assert {m.num_groups for m in head.unet.modules() if isinstance(m, torch.nn.GroupNorm)} == {8}
    assert {m.kernel_size for m in head.unet.modules()
            if isinstance(m, torch.nn.Conv1d) and m.kernel_size != (1,) and m.stride == (1,)} == {(5,)}
    small = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=32, kernel_size=3,
                          n_groups=4, num_train_timesteps=50, num_inference_steps=10)
    assert {m.num_groups for m in small.unet.modules() if isinstance(m, torch.nn.GroupNorm)} == {4}
    assert small.unet.time_mlp[1].in_features == 32 and small.num_train_timesteps == 50
    assert len(small.infer_scheduler.timesteps) == 10 and int(small.infer_scheduler.timesteps.max()) < 50


def test_float64_slot_weights_give_the_float32_loss():
    torch.manual_seed(0)
    head = DiffusionHead(2, 8, 5, down_dims=(16, 32), step_embed_dim=16)
    actions, cond = torch.rand(3, 8, 2) * 2 - 1, torch.randn(3, 5)
    w32 = torch.linspace(0.5, 1.5, 8)
    a = head.loss(actions, cond, torch.Generator().manual_seed(0), weights=w32)
    b = head.loss(actions, cond, torch.Generator().manual_seed(0), weights=w32.double())
    assert a.dtype == b.dtype == torch.float32
    torch.testing.assert_close(a, b)


# --- obs_noise: training-time noise on named low-dim parts ------------------------------------
def _two_part_dataset():
    """The cue task with a second low-dim part, ``proprio``, that varies."""
    import numpy as np

    from camp.data import Dataset, Episode
    from camp.synthetic import cue_dataset

    eps = []
    for i, ep in enumerate(cue_dataset(8, length=12).episodes):
        t = len(ep.obs["state"])
        proprio = np.stack([np.linspace(0, 1, t), np.full(t, 0.1 * i), np.cos(np.arange(t))], 1)
        eps.append(Episode(obs={"state": ep.obs["state"], "proprio": proprio.astype(np.float32)},
                           actions=ep.actions, success=True))
    return Dataset(eps)


@pytest.mark.parametrize("method", ["dp", "camp"])
def test_obs_noise_reaches_only_the_named_part_of_what_the_head_sees(method):
    """With ``obs_noise={"proprio": s}`` the head's features differ from the clean ones by
    Gaussian noise of std ``s`` in the proprio columns and not at all elsewhere, also while
    CAMP's encoders are frozen (where clean features would come from a cache)."""
    from camp.policies import make_policy
    from camp.training import MetricLogger

    est = make_policy(method, preset="smoke", obs_noise={"proprio": 0.3}, seed=0)
    cfg, spec, _, net, data = est._prepare(_two_part_dataset())
    trainer = est._trainer(net, data, cfg, 0, MetricLogger(None, []), False)
    lo, hi = data.lowdim_columns["proprio"]
    assert (hi - lo) == 3 and data.lowdim_columns["state"] == (0, 2) and (lo, hi) == (2, 5)
    if method == "camp":  # the warm-up's cache of clean features must not be what the head sees
        trainer.feat_cache = net.obs_features(net.encode(data.lowdim, {})).detach()
    pos = torch.arange(data.n_steps).repeat(20)
    noisy = trainer._history_features(pos, frozen=True)[:, -1]
    clean = net.obs_features(net.encode(data.lowdim[data.history[pos][:, -1]], {})).detach()
    diff = noisy - clean
    assert diff.shape[1] == hi and diff[:, :lo].abs().max() == 0  # identity encoder: the columns
    assert diff[:, lo:hi].std().item() == pytest.approx(0.3, rel=0.1)
    assert diff[:, lo:hi].mean().abs().item() < 0.03


def test_obs_noise_off_is_the_clean_features_and_a_wrong_part_names_the_parts():
    from camp.policies import make_policy
    from camp.training import MetricLogger

    est = make_policy("dp", preset="smoke", seed=0)
    cfg, _, _, net, data = est._prepare(_two_part_dataset())
    trainer = est._trainer(net, data, cfg, 0, MetricLogger(None, []), False)
    assert trainer.obs_noise_std is None
    pos = torch.arange(data.n_steps)
    torch.testing.assert_close(trainer._history_features(pos, frozen=True)[:, -1],
                               net.obs_features(net.encode(data.lowdim[pos], {})))
    est = make_policy("dp", preset="smoke", obs_noise={"joints": 0.1}, seed=0)
    with pytest.raises(ValueError, match=r"'joints'.*\['proprio', 'state'\]"):
        est.fit(_two_part_dataset())


def test_obs_noise_on_a_slice_of_a_part_reaches_only_those_columns():
    """``"proprio[1:3]"`` noises the part's second and third columns alone; a slice outside
    the part is refused with the part's width."""
    from camp.data.flat import part_columns
    from camp.policies.dp.training import obs_noise_std
    from camp.policies import make_policy

    est = make_policy("dp", preset="smoke", seed=0)
    data = est._prepare(_two_part_dataset())[-1]
    std = obs_noise_std({"proprio[1:3]": 0.2, "state[:1]": 0.1}, data)
    assert std.tolist() == pytest.approx([0.1, 0, 0, 0.2, 0.2])
    assert part_columns("proprio[1:]", data.lowdim_columns, "obs_noise") == (3, 5)
    with pytest.raises(ValueError, match=r"'proprio' has 3 columns"):
        obs_noise_std({"proprio[2:4]": 0.1}, data)

"""The image path: ResNet encoder, fit/predict on camera observations, the memory's cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from camp import CAMP, DiffusionPolicy
from camp.nn.encoders import ResNet18Encoder, SpatialSoftmax
from camp.synthetic import cue_image_dataset

FAST = dict(preset="smoke", verbose=False, pretrain_steps=10, warmup_steps=6, finetune_steps=6,
            memory_batch_size=4, batch_size=16)


def test_resnet18_encoder_shapes_and_standard_size():
    enc = ResNet18Encoder(3, feature_dim=64, width=64, num_keypoints=32)
    n_params = sum(p.numel() for p in enc.parameters())
    assert 11.0e6 < n_params < 11.5e6  # ResNet-18's trunk (11.2M) + keypoint head
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in enc.modules())
    out = enc(torch.randint(0, 255, (2, 3, 96, 96), dtype=torch.uint8))
    assert out.shape == (2, 64)


def test_spatial_softmax_finds_the_bright_spot():
    ss = SpatialSoftmax(1, 1)
    with torch.no_grad():
        ss.proj.weight.fill_(50.0)
        ss.proj.bias.zero_()
    img = torch.zeros(1, 1, 9, 9)
    img[0, 0, 1, 7] = 1.0  # row 1 (near the top), column 7 (near the right)
    x, y = ss(img)[0].tolist()
    assert x > 0.4 and y < -0.4


def test_crop_is_random_in_training_and_central_at_inference():
    enc = ResNet18Encoder(3, 8, width=8, num_keypoints=4, crop=0.75)
    img = torch.randint(0, 255, (4, 3, 96, 96), dtype=torch.uint8)
    enc.eval()
    torch.testing.assert_close(enc(img), enc(img))
    enc.train()
    g = torch.Generator().manual_seed(0)
    assert not torch.allclose(enc(img, g), enc(img, g))


def test_resize_scales_the_recorded_frames_before_the_trunk(tmp_path):
    """``image_size`` resizes by area averaging first: a 96 px frame at size 48 encodes as its
    2x2-averaged 48 px copy does, and a policy trained that way keeps the size through save/load."""
    torch.manual_seed(0)
    enc = ResNet18Encoder(3, 8, width=8, num_keypoints=4, size=48).eval()
    img = torch.randint(0, 255, (2, 3, 96, 96), dtype=torch.uint8)
    halved = img.float().reshape(2, 3, 48, 2, 48, 2).mean((3, 5))
    torch.testing.assert_close(enc(img), enc(halved))
    assert enc.feature_map(img).shape[-1] == 2  # 48 / 32, rounded up by the strides
    with pytest.raises(ValueError, match="image_size must be at least 8"):
        ResNet18Encoder(3, 8, width=8, size=4)
    ds = cue_image_dataset(4, 8, 96)
    est = DiffusionPolicy(seed=0, image_size=48, **FAST).fit(ds)
    assert est.model_.image_encoder.size == 48
    loaded = DiffusionPolicy.load(est.save(tmp_path / "m"))
    assert loaded.model_.image_encoder.size == 48
    obs = {k: v[0] for k, v in ds[0].obs.items()}
    np.testing.assert_array_equal(loaded.predict(obs)[0], est.predict(obs)[0])


def test_fit_and_predict_on_pixels_agent_pos():
    ds = cue_image_dataset(6, 8, 96)
    est = CAMP(seed=0, **FAST).fit(ds)
    assert est.spec_["image_keys"] == ["pixels"] and est.spec_["memory_image_keys"] == ["pixels"]
    assert est.spec_["lowdim_keys"] == ["agent_pos"]
    obs = {k: v[0] for k, v in ds[0].obs.items()}
    assert obs["pixels"].shape == (96, 96, 3) and obs["pixels"].dtype == np.uint8
    pol = est.as_policy()
    acts = np.stack([pol.act({k: v[t] for k, v in ds[0].obs.items()}) for t in range(8)])
    assert acts.shape == (8, 2) and np.all(np.isfinite(acts))
    batch = {k: np.stack([v[0], v[0]]) for k, v in ds[0].obs.items()}
    a, state = est.predict(batch)
    assert a.shape == (2, 2)
    with pytest.raises(ValueError, match=r"expected \(96, 96, 3\)"):
        est.predict({"pixels": np.zeros((3, 96, 96), np.uint8), "agent_pos": np.zeros(2)})
    dp = DiffusionPolicy(seed=0, **FAST).fit(ds)
    assert np.all(np.isfinite(dp.predict(obs)[0]))


def test_memory_sees_the_third_person_view_only(tmp_path):
    ds = cue_image_dataset(4, 8, 96, wrist=True)
    est = CAMP(seed=0, **FAST).fit(ds)
    spec = est.spec_
    assert spec["image_keys"] == ["third_rgb", "wrist_rgb"]
    assert spec["memory_image_keys"] == ["third_rgb"]
    net = est.model_
    feat = est.config_["image_feature_dim"]
    assert net.memory.start_token.shape[0] == feat + 7 + 2  # f(third) + proprio + action
    assert net.obs_feature_dim == 2 * feat + 7  # the head sees both cameras

    def memory_obs_input(wrist_value, third_value):
        # the observation part of the memory's next input x_0 = (f(o_0), p_0, a_0); the action
        # part comes from the head, which does see the wrist camera
        obs = {k: v[0].copy() for k, v in ds[0].obs.items()}
        obs["wrist_rgb"][:] = wrist_value
        obs["third_rgb"][:] = third_value
        _, state = est.predict(obs)
        return state["pending"][:, :-2]

    base = memory_obs_input(0, 0)
    np.testing.assert_array_equal(memory_obs_input(200, 0), base)
    assert not np.allclose(memory_obs_input(0, 200), base)
    loaded = CAMP.load(est.save(tmp_path / "m"))
    obs = {k: v[0] for k, v in ds[0].obs.items()}
    np.testing.assert_array_equal(loaded.predict(obs)[0], est.predict(obs)[0])


def test_pusht_pixels_agent_pos_demonstrations(tmp_path):
    """A smoke fit on real Push-T image demonstrations and predict on the env's observations."""
    pytest.importorskip("pusht_tasks")
    from camp.evaluation.demos import collect_demonstrations
    from camp.envs import make_env

    out = tmp_path / "pusht.h5"
    collect_demonstrations("MemoryT/PushT-v0", 2, 0, out, obs_mode="pixels_agent_pos",
                           progress=False)
    # episodes are ~100-300 frames of 96x96: keep BPTT over them to a few steps
    est = CAMP(seed=0, **{**FAST, "pretrain_steps": 3, "warmup_steps": 2, "finetune_steps": 2,
                          "memory_batch_size": 2}).fit(str(out))
    assert est.spec_["image_keys"] == ["pixels"]
    env = make_env("MemoryT/PushT-v0", obs_mode="pixels_agent_pos")
    obs, _ = env.reset(seed=123)
    pol = est.as_policy()
    for _ in range(3):
        action = pol.act(obs)
        assert action.shape == env.action_space.shape
        obs, *_ = env.step(action)
    env.close()

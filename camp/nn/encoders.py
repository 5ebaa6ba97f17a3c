"""Observation encoders: a ResNet-18 with GroupNorm and spatial softmax, and the low-dim path.

The image encoder follows Diffusion Policy's choice (a ResNet-18 trunk whose BatchNorm layers
are GroupNorm, so that small batches and EMA behave, and whose global pooling is a spatial
softmax that returns 2D keypoints), written in plain torch because torchvision does not import
beside this project's torch. ``width`` scales every stage (64 is the standard ResNet-18); the
``cpu`` and ``smoke`` presets use narrower trunks.

Images enter as ``uint8`` ``(B, C, H, W)`` (the estimator converts HWC env images) and are
mapped to ``[-1, 1]``. An optional resize (``size``: the side images are scaled to by area
averaging, before anything else) lets a CPU train from the recorded 128 px frames at a quarter
of the cost at 64 px. An optional crop (a fraction of the side) is random in training and
central at inference, as Diffusion Policy's random-crop augmentation.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


def _groups(channels: int) -> int:
    # Diffusion Policy uses channels // 16 groups; narrow trunks need at least one group
    return max(1, channels // 16)


class _BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(_groups(cout), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(_groups(cout), cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False),
                                      nn.GroupNorm(_groups(cout), cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.norm1(self.conv1(x)))
        out = self.norm2(self.conv2(out))
        skip = x if self.down is None else self.down(x)
        return F.relu(out + skip)


class SpatialSoftmax(nn.Module):
    """Keypoints from a feature map: 1x1 conv to ``num_kp`` maps, softmax over space, expected
    ``(x, y)`` in ``[-1, 1]`` of each map. Output ``(B, 2 * num_kp)``."""

    def __init__(self, in_channels: int, num_kp: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_channels, num_kp, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.proj(x)
        b, k, h, w = maps.shape
        attn = maps.flatten(2).softmax(-1)  # (B, K, H*W)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        coords = torch.stack([grid_x.reshape(-1), grid_y.reshape(-1)], dim=1)  # (H*W, 2)
        return (attn @ coords).reshape(b, 2 * k)


class ResNet18Encoder(nn.Module):
    """ResNet-18 (GroupNorm) + spatial softmax + linear projection to ``feature_dim``.

    Parameters
    ----------
    in_channels
        Image channels (3 for RGB).
    feature_dim
        Output size.
    width
        Channels of the first stage (64 = ResNet-18).
    num_keypoints
        Spatial-softmax keypoints.
    crop
        Fraction of the image side kept by the crop (1.0 = no crop).
    keypoints
        False builds the trunk only, for :meth:`feature_map` (ACT's image tokens).
    size
        Side (pixels) the images are resized to first (area averaging); None keeps them.
    """

    def __init__(self, in_channels: int = 3, feature_dim: int = 64, width: int = 64,
                 num_keypoints: int = 32, crop: float = 1.0, keypoints: bool = True,
                 size: int | None = None) -> None:
        super().__init__()
        if size is not None and int(size) < 8:
            raise ValueError(f"image_size must be at least 8 pixels (or None to keep the "
                             f"recorded size), got {size}")
        self.size = None if size is None else int(size)
        self.crop = float(crop)
        w = width
        self.stem = nn.Sequential(nn.Conv2d(in_channels, w, 7, 2, 3, bias=False),
                                  nn.GroupNorm(_groups(w), w), nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        stages, cin = [], w
        for i, cout in enumerate((w, 2 * w, 4 * w, 8 * w)):
            stride = 1 if i == 0 else 2
            stages += [_BasicBlock(cin, cout, stride), _BasicBlock(cout, cout, 1)]
            cin = cout
        self.stages = nn.Sequential(*stages)
        self.out_channels = cin
        self.pool = self.out = None
        if keypoints:
            self.pool = SpatialSoftmax(cin, num_keypoints)
            self.out = nn.Linear(2 * num_keypoints, feature_dim)
        self.feature_dim = feature_dim

    def _crop(self, x: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        if self.crop >= 1.0:
            return x
        h, w = x.shape[-2:]
        ch, cw = max(1, round(h * self.crop)), max(1, round(w * self.crop))
        if self.training and generator is not None:
            # one random crop per image (Diffusion Policy's augmentation)
            n = x.shape[0]
            oy = torch.randint(0, h - ch + 1, (n,), generator=generator)
            ox = torch.randint(0, w - cw + 1, (n,), generator=generator)
            iy = (oy[:, None] + torch.arange(ch)[None]).to(x.device)
            ix = (ox[:, None] + torch.arange(cw)[None]).to(x.device)
            x = x[torch.arange(n, device=x.device)[:, None, None, None],
                  torch.arange(x.shape[1], device=x.device)[None, :, None, None],
                  iy[:, None, :, None], ix[:, None, None, :]]
            return x
        oy, ox = (h - ch) // 2, (w - cw) // 2
        return x[..., oy:oy + ch, ox:ox + cw]

    def feature_map(self, images: torch.Tensor, generator: torch.Generator | None = None
                    ) -> torch.Tensor:
        """``(B, C, H, W)`` uint8 (or float in ``[0, 255]``) -> the trunk's last feature map
        ``(B, out_channels, H / 32, W / 32)``."""
        x = images.float() * (2.0 / 255.0) - 1.0
        if self.size is not None and tuple(x.shape[-2:]) != (self.size, self.size):
            x = F.interpolate(x, size=(self.size, self.size), mode="area")
        x = self._crop(x, generator)
        return self.stages(self.stem(x))

    def forward(self, images: torch.Tensor, generator: torch.Generator | None = None
                ) -> torch.Tensor:
        """``(B, C, H, W)`` uint8 (or float in ``[0, 255]``) -> ``(B, feature_dim)``."""
        return self.out(self.pool(self.feature_map(images, generator)))


class LowDimEncoder(nn.Module):
    """The state/proprioception path: identity (Diffusion Policy's choice for state inputs) or a
    2-layer MLP. Input is the normalized concatenation of the low-dimensional parts.

    Parameters
    ----------
    input_dim
        Size of the concatenated low-dim vector (may be 0).
    kind
        ``"identity"`` or ``"mlp"``.
    feature_dim
        Output size of the MLP (ignored for identity).
    """

    def __init__(self, input_dim: int, kind: str = "identity", feature_dim: int = 64) -> None:
        super().__init__()
        if kind not in ("identity", "mlp"):
            raise ValueError(f"lowdim_encoder must be 'identity' or 'mlp', got {kind!r}")
        self.kind = kind
        if kind == "mlp" and input_dim > 0:
            self.net = nn.Sequential(nn.Linear(input_dim, feature_dim), nn.Mish(),
                                     nn.Linear(feature_dim, feature_dim))
            self.feature_dim = feature_dim
        else:
            self.net = nn.Identity()
            self.feature_dim = input_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def image_encoder_for(spec: dict[str, Any], cfg: dict[str, Any]) -> ResNet18Encoder | None:
    """The image encoder ``f_psi`` shared by every camera of ``spec`` (None without cameras).

    Parameters
    ----------
    spec
        ``image_keys`` and ``image_shapes`` (C, H, W per camera) of the data.
    cfg
        ``image_feature_dim``, ``encoder_width``, ``num_keypoints``, ``image_crop`` and
        ``image_size`` (absent in a configuration saved before it existed: no resize).
    """
    keys = list(spec["image_keys"])
    if not keys:
        return None
    channels = {spec["image_shapes"][k][0] for k in keys}
    if len(channels) != 1:
        raise ValueError(f"the shared image encoder needs the same number of channels in "
                         f"every camera, got {channels}")
    return ResNet18Encoder(channels.pop(), cfg["image_feature_dim"], cfg["encoder_width"],
                           cfg["num_keypoints"], cfg["image_crop"],
                           size=cfg.get("image_size"))

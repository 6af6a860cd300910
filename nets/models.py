"""The four networks of paper §3.4 (Fig. 2, Eq. 13–16) in torch.

- :class:`LightNet` (Eq. 13): a DeepLight-style encoder of stride-2
  convolution blocks on a fixed 128×128 view of ``B``, then fully connected
  layers to the 9 SH coefficients.
- :class:`RoughnessNet` (Eq. 15): a U-Net from ``B`` to latent features
  ``F`` at network resolution, and a small mask head ``F → M`` (sigmoid), so
  the mask can be trained alone on frozen features (paper §3.6).
- :class:`ShadowNet` (Eq. 14): a U-Net from ``B`` and the 9 diffuse shadow
  channels to ``S``.
- :class:`ReflectionNet` (Eq. 16): a U-Net from ``F`` and the glossy and
  specular reflection inputs to ``R'`` (``R = M∘R'`` is formed outside).

Tensors are NCHW float32.  The fully convolutional nets take any H, W: they
pad to a multiple of 2^depth internally (replicate) and crop back.  Input
scaling is part of each model (see ``nets.layout.NET_SPECS``), so the ONNX
files take raw linear layers.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .layout import DEFAULT_ARCH, FEATURE_CHANNELS, LIGHT_SIZE

_SLOPE = 0.1
_EPS = 1e-6
#: Factor on the shadow net's default head initialisation (:class:`ShadowNet`).
SHADOW_HEAD_INIT_SCALE = 0.01
#: Initial logit of the mask head: sigmoid(−0.4) ≈ 0.4, about the mean of the
#: training data's ``M`` (1 − roughness, roughness uniform in the generator).
MASK_INIT_LOGIT = -0.4


def _act(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, _SLOPE)


def _mean_scale(x: torch.Tensor) -> torch.Tensor:
    """Per-sample mean over channels and pixels, (N, 1, 1, 1), kept positive."""
    return x.mean(dim=(1, 2, 3), keepdim=True).abs() + _EPS


class UNet(nn.Module):
    """A small U-Net with one 3×3 convolution per level.

    Parameters
    ----------
    in_channels, out_channels : int
    encoder : sequence of int
        Channels per level, full resolution first; level k > 0 is reached by
        a stride-2 convolution, so the depth is ``len(encoder) - 1``.
    decoder : sequence of int
        Output channels of the decoder convolution at levels
        ``0 .. depth-1`` (``len(encoder) - 1`` values): each upsamples the
        level below bilinearly ×2, concatenates the encoder's skip and
        convolves.
    full_res_kernel : int
        Kernel size (1 or 3) of the two convolutions at full resolution: the
        stem and the last decoder convolution.  They cost most of the
        net's time on a CPU (their tensors do not fit the core's cache),
        and with 1 the spatial context comes from the levels below.

    ``forward(x)``: (N, in_channels, H, W) → (N, out_channels, H, W), any H, W.
    """

    def __init__(self, in_channels: int, out_channels: int, encoder, decoder, full_res_kernel: int = 3):
        super().__init__()
        encoder, decoder = list(encoder), list(decoder)
        if len(encoder) < 2 or len(decoder) != len(encoder) - 1:
            raise ValueError(f"U-Net needs >= 2 encoder levels and one decoder width fewer, "
                             f"got encoder {encoder}, decoder {decoder}")
        if full_res_kernel not in (1, 3):
            raise ValueError(f"U-Net full_res_kernel must be 1 or 3, got {full_res_kernel!r}")
        k = full_res_kernel
        self.multiple = 2 ** (len(encoder) - 1)
        self.stem = nn.Conv2d(in_channels, encoder[0], k, padding=k // 2)
        self.down = nn.ModuleList(nn.Conv2d(encoder[k - 1], encoder[k], 3, stride=2, padding=1)
                                  for k in range(1, len(encoder)))
        ups, below = [], encoder[-1]
        for level in range(len(encoder) - 2, -1, -1):
            size = k if level == 0 else 3
            ups.append(nn.Conv2d(below + encoder[level], decoder[level], size, padding=size // 2))
            below = decoder[level]
        self.up = nn.ModuleList(ups)
        self.head = nn.Conv2d(below, out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2], x.shape[-1]
        m = self.multiple
        x = F.pad(x, (0, (m - w % m) % m, 0, (m - h % m) % m), mode="replicate")
        a = _act(self.stem(x))
        skips = [a]
        for conv in self.down:
            a = _act(conv(a))
            skips.append(a)
        skips.pop()
        for conv in self.up:
            a = F.interpolate(a, scale_factor=2.0, mode="bilinear", align_corners=False)
            a = _act(conv(torch.cat([a, skips.pop()], dim=1)))
        return self.head(a)[:, :, :h, :w]


class LightNet(nn.Module):
    """Eq. 13: ``B`` (N, 3, 128, 128) → SH coefficients (N, 9).

    Each block is a stride-2 3×3 convolution and a 3×3 convolution
    (DeepLight's encoder pattern), 128 → 4 px over five blocks; then fully
    connected layers.  ``B`` is divided by its mean and the output multiplied
    by it: the estimate is exactly proportional to the photo's exposure.
    """

    def __init__(self, channels=(16, 32, 64, 128, 256), fc=(256,), input_size: int = LIGHT_SIZE):
        super().__init__()
        layers, prev = [], 3
        for ch in channels:
            layers += [nn.Conv2d(prev, ch, 3, stride=2, padding=1), nn.LeakyReLU(_SLOPE),
                       nn.Conv2d(ch, ch, 3, padding=1), nn.LeakyReLU(_SLOPE)]
            prev = ch
        self.encoder = nn.Sequential(*layers)
        side = input_size
        for _ in channels:
            side = (side + 1) // 2
        dims = [prev * side * side, *fc]
        mlp = []
        for a, b in zip(dims[:-1], dims[1:]):
            mlp += [nn.Linear(a, b), nn.LeakyReLU(_SLOPE)]
        mlp.append(nn.Linear(dims[-1], 9))
        self.mlp = nn.Sequential(*mlp)
        self.input_size = input_size

    def forward(self, b: torch.Tensor) -> torch.Tensor:
        s = _mean_scale(b)
        z = self.encoder(b / s)
        return self.mlp(torch.flatten(z, 1)) * s.flatten(1)


class RoughnessNet(nn.Module):
    """Eq. 15: ``B`` (N, 3, H, W) → mask ``M`` (N, 1, H, W), features ``F``
    (N, feature_channels, H, W).  ``features(B)`` and ``mask(F)`` are the two
    parts trained separately (paper §3.6)."""

    def __init__(self, encoder, decoder, feature_channels: int = FEATURE_CHANNELS):
        super().__init__()
        self.backbone = UNet(3, feature_channels, encoder, decoder)
        # The features are trained first, for the reflection alone, and come
        # out at whatever scale that left them (tens): normalising them per
        # sample (one group: relative channel levels and spatial structure
        # survive) keeps the sigmoid out of saturation, where the mask stage
        # could not move it.
        self.mask_head = nn.Sequential(nn.GroupNorm(1, feature_channels),
                                       nn.Conv2d(feature_channels, feature_channels, 3, padding=1),
                                       nn.LeakyReLU(_SLOPE), nn.Conv2d(feature_channels, 1, 1))
        with torch.no_grad():
            self.mask_head[-1].bias.fill_(MASK_INIT_LOGIT)

    def features(self, b: torch.Tensor) -> torch.Tensor:
        return self.backbone(b / _mean_scale(b))

    def mask(self, f: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.mask_head(f))

    def forward(self, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.features(b)
        return self.mask(f), f


class ShadowNet(nn.Module):
    """Eq. 14: ``B`` (N, 3, H, W), shadow inputs (N, 9, H, W) → ``S`` (N, 1, H, W).

    The output is the sum of the 9 inputs (the raw shadow ``S_diff``) plus
    the U-Net's correction: training starts from the raw shadow, and the
    network still does the combination the paper asks of it.  The
    correction's 1×1 head starts at :data:`SHADOW_HEAD_INIT_SCALE` of its
    default initialisation (and zero bias), so an untrained net is the raw
    shadow to within about a percent instead of the raw shadow plus the
    noise of a random head; gradients still reach every layer.
    """

    def __init__(self, encoder, decoder, full_res_kernel: int = 3):
        super().__init__()
        self.unet = UNet(12, 1, encoder, decoder, full_res_kernel)
        with torch.no_grad():
            self.unet.head.weight.mul_(SHADOW_HEAD_INIT_SCALE)
            self.unet.head.bias.zero_()

    def forward(self, b: torch.Tensor, shadow_inputs: torch.Tensor) -> torch.Tensor:
        x = torch.cat([b / _mean_scale(b), shadow_inputs], dim=1)
        return shadow_inputs.sum(dim=1, keepdim=True) + self.unet(x)


class ReflectionNet(nn.Module):
    """Eq. 16: ``F``, ``R_glossy − S_glossy∘B`` (3), ``R_spec − S_spec∘B`` (3) → ``R'`` (3).

    The two reflection inputs are divided by their joint RMS and ``R'`` is
    multiplied back by it, so ``R'`` is proportional to the lighting.
    """

    def __init__(self, encoder, decoder, feature_channels: int = FEATURE_CHANNELS, full_res_kernel: int = 3):
        super().__init__()
        self.unet = UNet(feature_channels + 6, 3, encoder, decoder, full_res_kernel)

    def forward(self, f: torch.Tensor, refl_glossy: torch.Tensor, refl_spec: torch.Tensor) -> torch.Tensor:
        refl = torch.cat([refl_glossy, refl_spec], dim=1)
        s = torch.sqrt((refl * refl).mean(dim=(1, 2, 3), keepdim=True)) + _EPS
        return self.unet(torch.cat([f, refl / s], dim=1)) * s


def build_nets(arch: dict | None = None) -> nn.ModuleDict:
    """The four networks of an architecture dict (``nets.layout.DEFAULT_ARCH``'s
    keys), as a ModuleDict with keys ``light roughness shadow reflection``."""
    a = DEFAULT_ARCH if arch is None else arch
    try:
        fc = int(a["feature_channels"])
        return nn.ModuleDict({
            "light": LightNet(a["light"]["channels"], a["light"]["fc"], int(a["light"]["input_size"])),
            "roughness": RoughnessNet(a["roughness"]["encoder"], a["roughness"]["decoder"], fc),
            "shadow": ShadowNet(a["shadow"]["encoder"], a["shadow"]["decoder"],
                                a["shadow"].get("full_res_kernel", 3)),
            "reflection": ReflectionNet(a["reflection"]["encoder"], a["reflection"]["decoder"], fc,
                                        a["reflection"].get("full_res_kernel", 3)),
        })
    except (KeyError, TypeError) as exc:
        raise ValueError(f"architecture dict is incomplete or malformed ({exc!r})") from None


def count_parameters(module: nn.Module) -> int:
    """Number of parameters of a module."""
    return sum(p.numel() for p in module.parameters())

"""What the four networks take and give: port names, channel counts and the
default architecture (paper §3.4, SPEC §2).  No torch here: the run-time
inference, the evaluation and the node types read these too.

All network tensors are float32, NCHW, linear light, row 0 at the top.  A
photo of W×H pixels is seen at *network resolution*: short side
:data:`NET_SHORT_SIDE` px, aspect kept (1280×720 → 228×128); the light net
sees a fixed :data:`LIGHT_SIZE`² centre square of the photo.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

# The network grid is the real-time renderer's (its shadow and reflection
# layers come at that size): short side NET_SHORT_SIDE px, halves rounded up.
from renderer.realtime_view import NET_SHORT_SIDE  # noqa: F401  (re-exported)
from renderer.realtime_view import net_size as network_size  # noqa: F401  (re-exported)
#: Side of the light net's square input, pixels.
LIGHT_SIZE = 128
#: Channels of the roughness net's latent features F.
FEATURE_CHANNELS = 8
#: The four networks, in training order.
NET_NAMES = ("light", "roughness", "shadow", "reflection")


@dataclass(frozen=True)
class TensorSpec:
    """One model input or output: ``(N, channels, H, W)``, or ``(N, channels)``
    when ``spatial`` is False; ``size`` fixes H = W when not None."""

    name: str
    channels: int
    meaning: str
    spatial: bool = True
    size: int | None = None

    def shape_text(self) -> str:
        if not self.spatial:
            return f"[N, {self.channels}]"
        if self.size is not None:
            return f"[N, {self.channels}, {self.size}, {self.size}]"
        return f"[N, {self.channels}, H, W]"


@dataclass(frozen=True)
class NetSpec:
    """Inputs and outputs of one network's ONNX file."""

    name: str
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]
    normalisation: str

    @property
    def file_name(self) -> str:
        return f"{self.name}.onnx"


NET_SPECS: dict[str, NetSpec] = {s.name: s for s in [
    NetSpec("light",
            (TensorSpec("B", 3, "background (photo), linear RGB, the centre square resampled", size=LIGHT_SIZE),),
            (TensorSpec("sh", 9, "monochrome SH lighting c, i = l(l+1)+m, world frame Z up", spatial=False),),
            "B is divided by its mean over pixels and channels inside the model and the coefficients are "
            "multiplied back by it, so the lighting scales with the photo's exposure"),
    NetSpec("roughness",
            (TensorSpec("B", 3, "background (photo), linear RGB, network resolution"),),
            (TensorSpec("M", 1, "reflection mask in [0, 1] (1 - floor roughness)"),
             TensorSpec("F", FEATURE_CHANNELS, "latent features for the reflection net")),
            "B is divided by its mean over pixels and channels inside the model (the outputs do not "
            "depend on exposure)"),
    NetSpec("shadow",
            (TensorSpec("B", 3, "background (photo), linear RGB, network resolution"),
             TensorSpec("shadow_inputs", 9, "c_i S_diff,n^i / sum_j c_j S_diff,d^j (Eq. 14)")),
            (TensorSpec("S", 1, "refined shadow S for Eq. 1"),),
            "B is divided by its mean inside the model; the shadow inputs are dimensionless; the output is "
            "their sum (the raw shadow S_diff) plus the network's correction"),
    NetSpec("reflection",
            (TensorSpec("F", FEATURE_CHANNELS, "roughness net features"),
             TensorSpec("refl_glossy", 3, "R_glossy - S_glossy B (Eq. 16)"),
             TensorSpec("refl_spec", 3, "R_spec - S_spec B (Eq. 16)")),
            (TensorSpec("R_prime", 3, "refined reflection R' (R = M R')"),),
            "refl_glossy and refl_spec are divided by their joint RMS over pixels and channels inside the "
            "model and R' is multiplied back by it, so R' scales with the lighting"),
]}

#: Default architecture of the four networks (one convolution per level, sized
#: for CPU inference: see ``neucomp bench nets``).  The per-frame shadow and
#: reflection U-Nets have 1x1 convolutions at full resolution
#: (``full_res_kernel``; the shipped models since run r9, ``nets/slim.py``);
#: an architecture dict without the key means 3x3 (runs r2-r8).
DEFAULT_ARCH: dict = {
    "feature_channels": FEATURE_CHANNELS,
    "light": {"input_size": LIGHT_SIZE, "channels": [16, 32, 64, 128, 256], "fc": [256]},
    "roughness": {"encoder": [16, 32, 64, 128, 128], "decoder": [16, 32, 64, 128]},
    "shadow": {"encoder": [16, 32, 64, 64, 64], "decoder": [8, 16, 32, 64], "full_res_kernel": 1},
    "reflection": {"encoder": [16, 32, 64, 64], "decoder": [8, 16, 32], "full_res_kernel": 1},
}


def default_arch() -> dict:
    """A fresh copy of :data:`DEFAULT_ARCH`."""
    return copy.deepcopy(DEFAULT_ARCH)

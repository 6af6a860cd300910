"""The differentiable pipeline of paper Fig. 2 in torch, for training.

From a batch of dataset layers (:meth:`nets.dataset.Dataset.batch` as
tensors: plain layers (N, C, H, W), per-basis layers (N, 9, C, H, W), ``sh``
(N, 9)) and a lighting ``c`` (ground truth or the light net's), everything
up to the composite ``I`` is the relighting of Eq. 10–12 and the blend of
Eq. 1 from :mod:`renderer.compositing` (the code the run-time path uses) and
the network inputs of :mod:`nets.net_inputs`, so the loss on ``I`` reaches
every network's parameters and ``c``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from renderer.compositing import blend, raw_diffuse_shadow, relight_batched

from .layout import LIGHT_SIZE
from .net_inputs import reflection_inputs, shadow_inputs

#: Choices of :func:`predict` for each part.
LIGHT_CHOICES = ("gt", "net")
SHADOW_CHOICES = ("net", "raw", "gt")
REFLECTION_CHOICES = ("net", "spec", "gt")


def light_view(b: torch.Tensor, size: int = LIGHT_SIZE) -> torch.Tensor:
    """The light net's input: the centre square of ``B`` (N, 3, H, W)
    resampled to ``size``² (area averaging when shrinking, bilinear when
    enlarging), as :func:`nets.inference.light_view` does at run time."""
    h, w = b.shape[-2:]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    sq = b[:, :, top:top + side, left:left + side]
    if side == size:
        return sq
    if side > size:
        return F.interpolate(sq, size=(size, size), mode="area")
    return F.interpolate(sq, size=(size, size), mode="bilinear", align_corners=False)


def raw_shadow(batch: dict, c: torch.Tensor) -> torch.Tensor:
    """``S_diff`` of Eq. 11, (N, 1, H, W), by :func:`renderer.compositing.raw_diffuse_shadow`."""
    # raw_diffuse_shadow sums over the leading axis: put the basis axis first,
    # and give each sample its own coefficients by broadcasting.
    return raw_diffuse_shadow(batch["Sdiffn"].transpose(0, 1), batch["Sdiffd"].transpose(0, 1),
                              c.transpose(0, 1)[:, :, None, None, None])


def predict(nets: nn.ModuleDict, batch: dict, *, light: str = "net", shadow: str = "net",
            reflection: str = "net", use_mask: bool = True) -> dict:
    """Composite a batch through the pipeline.

    Parameters
    ----------
    nets : ModuleDict
        ``light roughness shadow reflection`` (:func:`nets.models.build_nets`).
    batch : dict of tensors
        The layers the choices below need (``B A C I`` always; ``sh`` for
        ``light="gt"``; ``Sdiffn Sdiffd`` for a net or raw shadow, ``S`` for
        ``shadow="gt"``; ``Rglossy SglossyB Rspec SspecB`` for a net
        reflection, ``Rspec`` for ``"spec"``, ``R`` for ``"gt"``).
    light : ``"gt"`` (the scene's lighting) or ``"net"`` (Eq. 13).
    shadow : ``"net"`` (Eq. 14), ``"raw"`` (S_diff, Eq. 11) or ``"gt"``.
    reflection : ``"net"`` (Eq. 15–16), ``"spec"`` (R_spec, Eq. 10) or ``"gt"``.
    use_mask : bool
        ``R = M∘R'`` when True; ``R = R'`` (mask fixed to 1) when False.

    Returns
    -------
    dict with ``I`` (N, 3, H, W), ``c`` (N, 9), ``S`` (N, 1, H, W),
    ``R`` (N, 3, H, W), and ``M``, ``F`` when the roughness net ran.
    """
    if light not in LIGHT_CHOICES or shadow not in SHADOW_CHOICES or reflection not in REFLECTION_CHOICES:
        raise ValueError(f"predict: bad choice light={light!r} shadow={shadow!r} reflection={reflection!r}")
    b = batch["B"]
    c = batch["sh"] if light == "gt" else nets["light"](light_view(b, nets["light"].input_size))
    out = {"c": c}
    if shadow == "net":
        s = nets["shadow"](b, shadow_inputs(batch["Sdiffn"], batch["Sdiffd"], c))
    elif shadow == "raw":
        s = raw_shadow(batch, c)
    else:
        s = batch["S"]
    if reflection == "net":
        m, f = nets["roughness"](b)
        out["M"], out["F"] = m, f
        glossy, spec = reflection_inputs(batch["Rglossy"], batch["SglossyB"], batch["Rspec"], batch["SspecB"], c)
        r = nets["reflection"](f, glossy, spec)
        if use_mask:
            r = m * r
    elif reflection == "spec":
        r = relight_batched(batch["Rspec"], c)
    else:
        r = batch["R"]
    colour = relight_batched(batch["C"], c)
    out.update(S=s, R=r, I=blend(b, s, batch["A"], colour, r))
    return out

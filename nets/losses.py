"""Training losses (paper §3.6): Laplacian-pyramid L1 for images, L1 for
SH coefficients.

The Laplacian pyramid (Burt and Adelson) of an image ``x`` has band-pass
levels ``L_j = G_j − up(G_{j+1})`` for ``j < J − 1`` and the low-pass
residual ``L_{J−1} = G_{J−1}``, where ``G_0 = x`` and ``G_{j+1}`` is ``G_j``
blurred by the binomial kernel [1 4 6 4 1]/16 (reflect padding) and
subsampled by 2; ``up`` is bilinear resampling to the finer size.  The loss
is ``Σ_j mean|L_j(x) − L_j(y)|``: every level weighs the same per pixel,
which is Bojanowski et al.'s ``Σ_j 2^{2j} ‖L_j(x) − L_j(y)‖_1`` (sum norms)
divided by the pixel count.  Two consequences used by the tests: images that
differ by a constant δ give exactly |δ| (only the residual sees it); images
that differ by a ±δ checkerboard give exactly δ (the binomial kernel removes
the Nyquist frequency entirely, so only level 0 sees it).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

_BINOMIAL = torch.tensor([1.0, 4.0, 6.0, 4.0, 1.0]) / 16.0
#: Coarsest pyramid level's smaller side is kept at least this many pixels.
MIN_LEVEL_SIZE = 4


def pyramid_levels(height: int, width: int, levels: int = 5) -> int:
    """Levels used for an image of that size: ``levels``, fewer when the
    coarsest would be under :data:`MIN_LEVEL_SIZE` pixels (at least 1)."""
    n, side = 1, min(height, width)
    while n < levels and (side + 1) // 2 >= MIN_LEVEL_SIZE:
        side = (side + 1) // 2
        n += 1
    return n


def _blur(x: torch.Tensor) -> torch.Tensor:
    c = x.shape[1]
    k = _BINOMIAL.to(dtype=x.dtype, device=x.device)
    x = F.pad(x, (2, 2, 2, 2), mode="reflect")
    x = F.conv2d(x, k.view(1, 1, 1, 5).expand(c, 1, 1, 5), groups=c)
    return F.conv2d(x, k.view(1, 1, 5, 1).expand(c, 1, 5, 1), groups=c)


def laplacian_pyramid(x: torch.Tensor, levels: int = 5) -> list[torch.Tensor]:
    """Laplacian pyramid of (N, C, H, W) images, finest level first.

    Returns ``pyramid_levels(H, W, levels)`` tensors: the band-pass levels
    then the low-pass residual; summing them back (upsampling each coarser
    one) reconstructs ``x`` exactly.
    """
    n = pyramid_levels(x.shape[-2], x.shape[-1], levels)
    out, g = [], x
    for _ in range(n - 1):
        down = _blur(g)[:, :, ::2, ::2]
        up = F.interpolate(down, size=g.shape[-2:], mode="bilinear", align_corners=False)
        out.append(g - up)
        g = down
    out.append(g)
    return out


def laplacian_l1(x: torch.Tensor, y: torch.Tensor, levels: int = 5) -> torch.Tensor:
    """Laplacian-pyramid L1 loss ``Σ_j mean|L_j(x) − L_j(y)|`` (module docstring).

    Parameters
    ----------
    x, y : (N, C, H, W) tensors of the same shape.
    levels : int
        Pyramid levels (fewer for small images, :func:`pyramid_levels`).

    Returns
    -------
    0-dim tensor, differentiable in ``x`` (and ``y``).
    """
    if x.shape != y.shape:
        raise ValueError(f"laplacian_l1: shapes differ, {tuple(x.shape)} vs {tuple(y.shape)}")
    # The pyramid is linear: the pyramid of the difference is the difference of pyramids.
    return sum(level.abs().mean() for level in laplacian_pyramid(x - y, levels))


def coefficient_l1(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean absolute error of SH coefficients, (N, 9) against (N, 9)."""
    return (predicted - target).abs().mean()

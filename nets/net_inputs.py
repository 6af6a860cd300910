"""The network inputs of Eq. 14 and 16 from per-basis layers and a lighting.

Written with arithmetic operators and indexing only (like
:mod:`renderer.compositing`, whose relighting they call), so the same code
runs on numpy arrays (evaluation) and on torch tensors (training, where it
stays differentiable in the layers and in ``c``).

Layout: batched, channel first.  A per-basis layer is ``(N, 9, C, H, W)``;
a lighting is ``(N, 9)``; results are ``(N, C, H, W)``.
"""
from __future__ import annotations

from typing import TypeVar

from renderer.compositing import relight_batched

Array = TypeVar("Array")

#: Denominators at or below this count as "the floor gets no light" (as
#: :func:`renderer.compositing.raw_diffuse_shadow`).
DENOMINATOR_EPS = 1e-6


def shadow_inputs(sdiffn: Array, sdiffd: Array, c: Array, eps: float = DENOMINATOR_EPS) -> Array:
    """The 9 shadow-net channels of Eq. 14: ``c_i·S_diff,n^i / Σ_j c_j·S_diff,d^j``.

    Parameters
    ----------
    sdiffn, sdiffd : (N, 9, 1, H, W)
        Diffuse shadow numerator and denominator slices.
    c : (N, 9)
        Lighting per sample.

    Returns
    -------
    (N, 9, H, W): channel i is basis i's share; the channels sum to the raw
    shadow ``S_diff`` of Eq. 11.  0 where the denominator is ≤ ``eps``.
    """
    den = relight_batched(sdiffd, c)                      # (N, 1, H, W)
    lit = den > eps
    safe = den + (eps - den) * (den <= eps)  # written so numpy keeps float32
    return sdiffn[:, :, 0] * c[:, :, None, None] / safe * lit


def reflection_inputs(rglossy: Array, sglossyb: Array, rspec: Array, sspecb: Array, c: Array) -> tuple[Array, Array]:
    """The two reflection-net inputs of Eq. 16.

    Parameters
    ----------
    rglossy, rspec : (N, 9, 3, H, W)
        Glossy and specular floor reflections of the foreground per basis.
    sglossyb, sspecb : (N, 9, 1, H, W)
        Background radiance the foreground blocks from the glossy and the
        specular floor per basis (Eq. 12).
    c : (N, 9)

    Returns
    -------
    refl_glossy, refl_spec : (N, 3, H, W)
        ``R_glossy − S_glossy∘B`` and ``R_spec − S_spec∘B``.
    """
    glossy = relight_batched(rglossy, c) - relight_batched(sglossyb, c)
    spec = relight_batched(rspec, c) - relight_batched(sspecb, c)
    return glossy, spec

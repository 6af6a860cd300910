"""Eq. 1 and the PRT relighting sums (Eq. 10–12), written once for both the
run-time path (numpy) and training (torch): the functions use only
arithmetic operators and indexing, so they work on either kind of array and
stay differentiable under torch."""
from __future__ import annotations

from typing import TypeVar

from .sh import SH_COUNT

Array = TypeVar("Array")


def blend(background: Array, shadow: Array, alpha: Array, colour: Array, reflection: Array) -> Array:
    """The fixed composite of paper Eq. 1: ``I = B∘(1 − S)∘(1 − A) + C∘A + R``.

    Parameters
    ----------
    background : (..., H, W, 3)
        The photograph ``B``, linear.
    shadow : (..., H, W, 1)
        Shadow layer ``S`` (0 = unshadowed).
    alpha : (..., H, W, 1)
        Foreground alpha ``A``.
    colour : (..., H, W, 3)
        Foreground colour ``C`` (not premultiplied).
    reflection : (..., H, W, 3)
        Floor reflection ``R``, added.

    Any argument may be a broadcastable constant (a ``(1, 1, C)`` layer or a
    scalar).  Returns the composite ``I``, same kind of array as the inputs.
    """
    # (1 − S)(1 − A) first: it is one channel, so the RGB products are two, not three
    return background * ((1 - shadow) * (1 - alpha)) + colour * alpha + reflection


def relight(basis_layers: Array, coefficients: Array) -> Array:
    """``Σ_i c_i · X^i`` over the 9 SH bases (Eq. 10 and 12).

    Parameters
    ----------
    basis_layers : (9, ..., H, W, C) array
        One slice per SH basis function.
    coefficients : (9,) array
        Monochrome SH lighting ``c``.
    """
    total = basis_layers[0] * coefficients[0]
    for i in range(1, SH_COUNT):
        total = total + basis_layers[i] * coefficients[i]
    return total


def relight_batched(basis_layers: Array, coefficients: Array) -> Array:
    """Batched relighting for training.

    Parameters
    ----------
    basis_layers : (N, 9, C, H, W) array (torch layout)
    coefficients : (N, 9) array

    Returns
    -------
    (N, C, H, W) array: ``Σ_i c[n, i] · X[n, i]``.
    """
    total = basis_layers[:, 0] * coefficients[:, 0, None, None, None]
    for i in range(1, SH_COUNT):
        total = total + basis_layers[:, i] * coefficients[:, i, None, None, None]
    return total


def raw_diffuse_shadow(numerator_layers: Array, denominator_layers: Array, coefficients: Array,
                       eps: float = 1e-6) -> Array:
    """The raw diffuse shadow of Eq. 11: ``Σ c·S_n / Σ c·S_d``.

    ``numerator_layers``, ``denominator_layers``: (9, ..., H, W, 1); ``coefficients``: (9,).
    Where the denominator is not positive (a lighting that gives the floor
    no light) the result is 0 rather than a division by zero: ``eps`` guards it.
    """
    num = relight(numerator_layers, coefficients)
    den = relight(denominator_layers, coefficients)
    lit = den > eps
    # where the floor gets no light the divisor is 1 and the numerator 0; no
    # Python float enters, so float32 stays float32 (numpy and torch alike)
    return num * lit / (den * lit + (den <= eps))

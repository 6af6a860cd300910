"""Windowing of SH lightings (SPEC section 1): the weakest per-band attenuation
(Hanning family, Sloan's "Stupid SH tricks") that makes a lighting's radiance or
irradiance non-negative, without clamping it.  Part of :mod:`renderer.sh`, which
re-exports these names.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import InputError
from .sh import SH_BAND, SH_COUNT, _band_scale, _check_coeffs, convolve_cosine, fibonacci_sphere, sh_basis  # noqa: F401

# --------------------------------------------------------------------------
# Windowing (SPEC section 1)

#: Points of the Fibonacci grid on which windowed lightings are made non-negative.
WINDOW_GRID_SIZE = 4096


@dataclass(frozen=True)
class WindowInfo:
    """The window applied to a lighting by :func:`window_lighting`.

    Attributes
    ----------
    factors : (3,) float64 array
        Per-band factors w_0, w_1, w_2 (w_0 = 1).
    strength : float
        Window strength t in [0, 1] (0: no window), see :func:`window_factors`.
    min_before, min_after : float
        Minimum radiance on the grid before and after windowing (units of c).
    """

    factors: np.ndarray
    strength: float
    min_before: float
    min_after: float

    def as_dict(self) -> dict:
        """JSON-friendly record of the window (for file headers and manifests)."""
        return {"family": "hanning", "strength": float(self.strength),
                "factors": [float(f) for f in self.factors],
                "min_before": float(self.min_before), "min_after": float(self.min_after)}


def window_factors(strength: float) -> np.ndarray:
    """Per-band factors of the Hanning window of strength t.

    Sloan's Hanning window ("Stupid Spherical Harmonics Tricks", 2008) of
    width h is ``w_l = (1 + cos(π l / h))/2`` for l < h and 0 beyond; here
    ``t = 1/h``, i.e. ``w_l(t) = (1 + cos(π·min(l t, 1)))/2``.  Each factor
    decreases with t: t = 0 leaves the lighting unchanged (1, 1, 1),
    t = 1/2 gives (1, 1/2, 0) and t = 1 keeps only the mean (1, 0, 0).

    Parameters
    ----------
    strength : float or array
        t in [0, 1].

    Returns
    -------
    (..., 3) float64 array of factors for bands 0, 1, 2.
    """
    t = np.asarray(strength, dtype=np.float64)[..., None]
    if np.any(t < 0.0) or np.any(t > 1.0) or not np.all(np.isfinite(t)):
        raise ValueError(f"window strength must be in [0, 1], got {strength}")
    return 0.5 * (1.0 + np.cos(np.pi * np.minimum(t * np.arange(3), 1.0)))


def apply_window(c: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """Scale band l of ``c`` by ``factors[l]``.

    Parameters
    ----------
    c : (9,) or (9, C) float array
        SH coefficients (for instance the RGB lighting a monochrome window
        was found for).
    factors : (3,) float array
        Per-band factors, e.g. :attr:`WindowInfo.factors`.

    Returns
    -------
    float64 array of the shape of ``c``.
    """
    f = np.asarray(factors, dtype=np.float64)
    if f.shape != (3,):
        raise ValueError(f"factors must have shape (3,), got {f.shape}")
    return _band_scale(_check_coeffs(c), f)


@lru_cache(maxsize=1)
def _default_window_basis() -> np.ndarray:
    b = sh_basis(fibonacci_sphere(WINDOW_GRID_SIZE))
    b.setflags(write=False)
    return b


def window_lighting(c: np.ndarray, grid: np.ndarray | None = None) -> tuple[np.ndarray, WindowInfo]:
    """Window a lighting so that its radiance is non-negative (SPEC section 1).

    Radiance is never clamped and no lighting is rejected: the weakest window
    of the Hanning family of :func:`window_factors` that makes
    ``L(ω) ≥ 0`` at every grid direction is applied.  A scan over 256 steps
    of t finds the first non-negative step, then bisection narrows it to
    ~1e-14.  t = 1 leaves the constant ``c_0 Y_0 > 0``, so a window always
    exists.  A lighting already non-negative on the grid is returned
    unchanged with factors (1, 1, 1) and strength 0.

    Parameters
    ----------
    c : (9,) float array
        Monochrome SH lighting.
    grid : (N, 3) float array, optional
        Unit directions to test; default a Fibonacci sphere of
        :data:`WINDOW_GRID_SIZE` points.

    Returns
    -------
    c_windowed : (9,) float64 array
    info : WindowInfo

    Raises
    ------
    InputError
        If ``c_0 ≤ 0`` (no positive mean radiance) or ``c`` is not finite.
    """
    c = np.asarray(c, dtype=np.float64)
    if c.shape != (SH_COUNT,):
        raise ValueError(f"window_lighting needs monochrome coefficients (9,), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InputError(f"lighting coefficients are not finite: {c.tolist()}")
    if c[0] <= 0.0:
        raise InputError(f"lighting has no positive mean radiance (c[0] = {c[0]:g} <= 0); "
                         "no window can make it non-negative")
    if grid is None:
        basis = _default_window_basis()
    else:
        g = np.asarray(grid, dtype=np.float64)
        if g.ndim != 2 or g.shape[1] != 3 or len(g) == 0:
            raise ValueError(f"grid must have shape (N, 3), got {g.shape}")
        basis = sh_basis(g)
    # Radiance per band on the grid; windowed radiance is a0 + w1 a1 + w2 a2.
    bands = np.stack([basis[:, SH_BAND == l] @ c[SH_BAND == l] for l in range(3)])

    def min_radiance(t):
        return (window_factors(t) @ bands).min(axis=-1)

    min_before = float(bands.sum(axis=0).min())
    if min_before >= 0.0:
        return c.copy(), WindowInfo(np.ones(3), 0.0, min_before, min_before)
    ts = np.linspace(0.0, 1.0, 257)
    ok = min_radiance(ts) >= 0.0
    ok[-1] = True  # only the constant c0 Y0 > 0 is left
    j = int(np.argmax(ok))
    lo, hi = ts[j - 1], ts[j]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if min_radiance(mid) >= 0.0:
            hi = mid
        else:
            lo = mid
    factors = window_factors(hi)
    info = WindowInfo(factors, float(hi), min_before, float(min_radiance(hi)))
    return apply_window(c, factors), info


#: What a run-time window keeps non-negative (:func:`window_for`).
WINDOW_TARGETS = ("irradiance", "radiance")


def window_for(c: np.ndarray, target: str = "irradiance") -> tuple[np.ndarray, WindowInfo]:
    """Window a lighting so that the quantity ``target`` is non-negative.

    ``"radiance"`` is :func:`window_lighting` (what the dataset's path tracer
    needs: its environment *is* the SH radiance).  ``"irradiance"`` finds the
    weakest window of the same family for which the cosine-convolved lighting
    (:func:`convolve_cosine`: the irradiance / π of a Lambertian surface of
    every normal) is non-negative, and applies it to ``c``.  Every layer the
    real-time renderer draws is a cosine-weighted integral of the radiance,
    and the irradiance of an order-3 projection of a real panorama is
    accurate where its radiance rings below zero: on the library's 30 real
    scenes the radiance window changed the irradiance by 16 % (median RMS,
    up to 56 % with a sun), while 24 of them need no irradiance window at
    all (docs/spec.md §1).

    Parameters
    ----------
    c : (9,) float array, monochrome SH lighting
    target : "irradiance" or "radiance"

    Returns
    -------
    c_windowed : (9,) float64 array
    info : WindowInfo (``min_before`` / ``min_after`` of the target quantity)
    """
    if target == "radiance":
        return window_lighting(c)
    if target != "irradiance":
        raise ValueError(f"window target must be one of {WINDOW_TARGETS}, got {target!r}")
    _, info = window_lighting(convolve_cosine(np.asarray(c, dtype=np.float64)))
    return apply_window(c, info.factors), info

"""The star-shaped random object of the paper's training scenes (Eq. 17).

An object is the point set ``{ max(0, sum_{l<5} x_lm Y_lm(w)) w }`` over unit
directions w, with coefficients ``x_lm ~ U(-1, 1)`` and the 25 real spherical
harmonics of bands l = 0..4: a spherical height map.  Directions come from an
icosphere, so the mesh's faces are the icosphere's.  Where the sum is negative
the radius is clamped to zero and those vertices collapse to the centre: that
is the paper's definition and is kept, although it makes degenerate faces.

Real SH here use the same convention as :mod:`renderer.sh` (index
``l*(l+1) + m``, orthonormal on the sphere, no Condon-Shortley phase, so
``Y_{1,1} = +0.488603 x``); they agree with ``sh_basis`` on the first 9.
The dataset generator uses :func:`star_shape_mesh` too: given the state of
``rng`` it is deterministic.
"""
from __future__ import annotations

import numpy as np
import scipy.special
import trimesh

from renderer.errors import InputError

#: Bands of the star shape's height map (l = 0 .. STAR_BANDS-1).
STAR_BANDS = 5
#: Number of coefficients x_lm drawn per object.
STAR_SH_COUNT = STAR_BANDS * STAR_BANDS


def real_sh_basis(dirs, bands: int = STAR_BANDS) -> np.ndarray:
    """Orthonormal real spherical harmonics of bands l = 0 .. bands-1.

    Parameters
    ----------
    dirs : (..., 3) float
        Unit directions (x, y, z), world frame (Z up).
    bands : int
        Number of bands; the result has ``bands**2`` functions.

    Returns
    -------
    (..., bands**2) float64, function ``l*(l+1) + m`` in slot ``l*(l+1) + m``.
    For m > 0 it is ``sqrt(2) (-1)^m Re Y_l^m``, for m < 0
    ``sqrt(2) (-1)^m Im Y_l^|m|``, for m = 0 ``Y_l^0``, with scipy's complex
    ``Y_l^m`` (which carries the Condon-Shortley phase that ``(-1)^m`` undoes).
    """
    d = np.asarray(dirs, dtype=np.float64)
    theta = np.arccos(np.clip(d[..., 2], -1.0, 1.0))
    phi = np.arctan2(d[..., 1], d[..., 0])
    out = np.empty(d.shape[:-1] + (bands * bands,))
    for l in range(bands):
        out[..., l * (l + 1)] = scipy.special.sph_harm_y(l, 0, theta, phi).real
        for m in range(1, l + 1):
            y = scipy.special.sph_harm_y(l, m, theta, phi)
            sign = -1.0 if m % 2 else 1.0
            out[..., l * (l + 1) + m] = np.sqrt(2.0) * sign * y.real
            out[..., l * (l + 1) - m] = np.sqrt(2.0) * sign * y.imag
    return out


def star_shape_radii(coefficients, dirs) -> np.ndarray:
    """Radius ``max(0, sum_i x_i Y_i(w))`` of Eq. 17.

    Parameters
    ----------
    coefficients : (25,) float
        ``x_lm`` in index order ``l*(l+1) + m``.
    dirs : (..., 3) float
        Unit directions.

    Returns
    -------
    (...,) float64 radii (in the units of the coefficients; the paper states
    millimetres).
    """
    x = np.asarray(coefficients, dtype=np.float64)
    if x.shape != (STAR_SH_COUNT,):
        raise ValueError(f"star_shape_radii: need {STAR_SH_COUNT} coefficients, got shape {x.shape}")
    return np.maximum(0.0, real_sh_basis(dirs) @ x)


def star_shape_mesh(rng: np.random.Generator, *, subdivisions: int = 4,
                    size_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One random star-shaped object (Eq. 17), centred on its SH origin.

    Draws ``x = rng.uniform(-1, 1, size=25)`` (index order ``l*(l+1) + m``)
    and places each icosphere vertex w at ``max(0, sum x Y(w)) w``.  If every
    radius is zero (the sum is negative everywhere) the draw is repeated from
    the same ``rng``, so the result is still a function of the generator state.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the coefficients; advanced by 25 draws per attempt.
    subdivisions : int
        Icosphere subdivisions (4 gives 2562 vertices, 5120 faces).
    size_mm : float or None
        If given, scale uniformly so the largest bounding-box extent is
        ``size_mm`` millimetres; None keeps Eq. 17's raw radii (order 1).

    Returns
    -------
    vertices : (N, 3) float64, object frame (the SH origin at 0), mm.
    faces : (F, 3) int64, counter-clockwise seen from outside.
    """
    if size_mm is not None and not (np.isfinite(size_mm) and size_mm > 0):
        raise InputError(f"star shape size_mm: must be a positive number of millimetres, got {size_mm!r}")
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    dirs = np.asarray(sphere.vertices, dtype=np.float64)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    basis = real_sh_basis(dirs)
    while True:
        x = rng.uniform(-1.0, 1.0, size=STAR_SH_COUNT)
        radii = np.maximum(0.0, basis @ x)
        if radii.max() > 0.0:
            break
    vertices = radii[:, None] * dirs
    if size_mm is not None:
        vertices *= size_mm / np.ptp(vertices, axis=0).max()
    return vertices, np.asarray(sphere.faces, dtype=np.int64)

"""Order-3 real spherical harmonics (9 coefficients), as SPEC section 1.

Index ``i = l*(l+1) + m`` for l = 0..2; world directions are unit vectors
``(x, y, z)`` in the Z-up world frame; Sloan's normalisation.  Lighting is
monochrome: a lighting is a float array of shape ``(9,)``; radiance from a
direction ω is ``L(ω) = Σ c[i] Y_i(ω)``.  Functions that also accept
``(9, C)`` coefficients treat each column as one colour channel.

Also here: rotation of coefficients, cosine-lobe convolution and evaluation,
and Rec. 709 luminance.  The projection of panoramas and cube maps
(:mod:`renderer.sh_projection`) and the windowing that makes a lighting
non-negative without clamping it (:mod:`renderer.sh_window`) have their own
modules; their names are importable from here too.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError

SH_COUNT = 9
#: Band l of each coefficient index.
SH_BAND = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
#: Cosine-lobe convolution factors per band (irradiance / π of a Lambertian surface).
COSINE_LOBE = np.array([1.0, 2.0 / 3.0, 0.25])
#: ``d_i = ∫_{z>0} Y_i(ω) cosθ/π dω``: the unoccluded floor's diffuse denominator.
FLOOR_DENOMINATOR = np.array([0.282095, 0.0, 0.325735, 0.0, 0.0, 0.0, 0.157696, 0.0, 0.0])


def sh_basis(dirs: np.ndarray) -> np.ndarray:
    """Evaluate the 9 real SH basis functions.

    Parameters
    ----------
    dirs : (..., 3) float array
        Unit directions (x, y, z) in the world frame (Z up).  Not normalised
        here: pass unit vectors.

    Returns
    -------
    (..., 9) float array, same dtype as ``dirs`` (float64 for integer input).
    """
    x, y, z = _components(dirs)
    out = np.empty(x.shape + (SH_COUNT,), dtype=x.dtype)
    fill_basis(np.moveaxis(out, -1, 0), x, y, z)
    return out


def sh_basis_planar(dirs: np.ndarray) -> np.ndarray:
    """:func:`sh_basis` with the basis index first: (9, ...) for ``dirs`` (..., 3).

    The same values (the same operations), each basis function one
    contiguous plane: what a caller that works channel by channel wants.
    """
    x, y, z = _components(dirs)
    out = np.empty((SH_COUNT,) + x.shape, dtype=x.dtype)
    fill_basis(out, x, y, z)
    return out


def _components(dirs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.asarray(dirs)
    if not np.issubdtype(d.dtype, np.floating):
        d = d.astype(np.float64)
    return d[..., 0], d[..., 1], d[..., 2]


def fill_basis(out, x, y, z) -> None:
    """Write Y_0..Y_8 at the directions' components into ``out[0] .. out[8]``.

    Plain arithmetic on arrays or scalars: the path tracer's kernels compile
    this same function for one direction at a time (``datagen.kernels``).
    """
    out[0] = 0.282095
    out[1] = 0.488603 * y
    out[2] = 0.488603 * z
    out[3] = 0.488603 * x
    out[4] = 1.092548 * x * y
    out[5] = 1.092548 * y * z
    out[6] = 0.315392 * (3.0 * z * z - 1.0)
    out[7] = 1.092548 * x * z
    out[8] = 0.546274 * (x * x - y * y)


# --------------------------------------------------------------------------
# Shape helpers


def _check_coeffs(c: np.ndarray, name: str = "c") -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    if c.ndim not in (1, 2) or c.shape[0] != SH_COUNT:
        raise ValueError(f"{name} must have shape (9,) or (9, C), got {c.shape}")
    return c


def _band_scale(c: np.ndarray, per_band: np.ndarray) -> np.ndarray:
    """Multiply coefficient i of ``c`` ((9,) or (9, C)) by ``per_band[SH_BAND[i]]``."""
    s = np.asarray(per_band, dtype=np.float64)[SH_BAND]
    return c * (s if c.ndim == 1 else s[:, None])


# --------------------------------------------------------------------------
# Sphere sampling


def fibonacci_sphere(n: int) -> np.ndarray:
    """Nearly uniform points on the unit sphere (golden-angle spiral).

    Point k has ``z = 1 − (2k + 1)/n`` and azimuth ``k · π(3 − √5)``, so every
    point stands for the same solid angle 4π/n.

    Parameters
    ----------
    n : int
        Number of points, ≥ 1.

    Returns
    -------
    (n, 3) float64 array of unit directions (x, y, z), world frame (Z up).
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"fibonacci_sphere needs n >= 1, got {n}")
    k = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * k + 1.0) / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = k * (np.pi * (3.0 - np.sqrt(5.0)))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


# --------------------------------------------------------------------------
# Rotation

#: Directions the rotation matrices are fitted on (64 ≫ 9, well spread).
_ROTATION_FIT_DIRS = fibonacci_sphere(64)
_ROTATION_FIT_PINV = np.linalg.pinv(sh_basis(_ROTATION_FIT_DIRS))
_SAME_BAND = SH_BAND[:, None] == SH_BAND[None, :]


def sh_rotation_matrix(R: np.ndarray) -> np.ndarray:
    """The (9, 9) matrix that rotates SH lighting coefficients.

    If the lighting is rotated by ``R`` (world → world), i.e.
    ``L'(ω) = L(Rᵀ ω)``, then ``c' = M @ c``.  ``M`` is fitted by least squares
    on 64 well-spread directions: ``Y(D) M = Y(Rᵀ D)``.  The fit is exact
    (to rounding) because each band is closed under rotation; ``M`` is block
    diagonal per band (entries between different bands are set to 0) and
    ``M(R1 R2) = M(R1) M(R2)``.

    Parameters
    ----------
    R : (3, 3) float array
        A rotation matrix (orthonormal, det = +1, tolerance 1e-5).

    Returns
    -------
    (9, 9) float64 array.

    Raises
    ------
    ValueError
        If ``R`` is not a rotation.
    """
    r = np.asarray(R, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"R must be a finite 3x3 rotation matrix, got shape {r.shape}")
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-5) or np.linalg.det(r) <= 0.0:
        raise ValueError("R is not a rotation matrix (needs RᵀR = I and det R = +1)")
    # Row vectors d: Rᵀ d for each row is d @ R.
    m = _ROTATION_FIT_PINV @ sh_basis(_ROTATION_FIT_DIRS @ r)
    return np.where(_SAME_BAND, m, 0.0)


def rotate_sh(c: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Coefficients of the lighting rotated by ``R``: ``L'(ω) = L(Rᵀ ω)``.

    Parameters
    ----------
    c : (9,) or (9, C) float array
        SH coefficients (monochrome, or one column per colour channel).
    R : (3, 3) float array
        Rotation matrix, world → world.

    Returns
    -------
    float64 array of the shape of ``c``.
    """
    return sh_rotation_matrix(R) @ _check_coeffs(c)


def l1_azimuth(c: np.ndarray, min_share: float = 1e-6) -> float | None:
    """Azimuth of the dominant direction (the L1 band) of SH lighting ``c`` (9,), world frame:
    degrees counter-clockwise from +X seen from above, in (−180, 180]; None when the band's
    horizontal part, ``hypot(c_3, c_1)`` (its x and y), is at most ``min_share · |c_0|``."""
    c = np.asarray(c, dtype=np.float64)
    if math.hypot(c[3], c[1]) <= min_share * abs(c[0]):
        return None
    return math.degrees(math.atan2(c[1], c[3]))


def rotate_about_z(c: np.ndarray, yaw_deg: float) -> np.ndarray:
    """:func:`rotate_sh` by ``yaw_deg`` degrees about +Z (counter-clockwise seen from above).

    ``c`` is (9,) or (9, C); returns float64 of its shape (a copy even for 0°).
    """
    t = np.radians(float(yaw_deg))
    rz = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
    return rotate_sh(c, rz)


# --------------------------------------------------------------------------
# Evaluation


def convolve_cosine(c: np.ndarray) -> np.ndarray:
    """Convolve SH lighting with the clamped cosine lobe divided by π.

    Band l is multiplied by :data:`COSINE_LOBE` ``[l]`` (1, 2/3, 1/4).

    Parameters
    ----------
    c : (9,) or (9, C) float array
        SH coefficients of radiance.

    Returns
    -------
    float64 array of the shape of ``c``: SH coefficients of irradiance / π.
    """
    return _band_scale(_check_coeffs(c), COSINE_LOBE)


def eval_radiance(c: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Radiance ``L(ω) = Σ c_i Y_i(ω)`` of SH lighting.

    Parameters
    ----------
    c : (9,) or (9, C) float array
        SH coefficients.
    dirs : (..., 3) float array
        Unit directions, world frame (Z up).

    Returns
    -------
    (...,) float64 array for (9,) coefficients, (..., C) for (9, C).
    """
    return sh_basis(np.asarray(dirs, dtype=np.float64)) @ _check_coeffs(c)


def eval_irradiance(c: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Irradiance / π at surfaces with the given normals.

    ``E(n)/π = (1/π) ∫ L(ω) max(0, n·ω) dω = Σ A_l c_i Y_i(n)``: the outgoing
    radiance of a white Lambertian surface (albedo 1), unoccluded.

    Parameters
    ----------
    c : (9,) or (9, C) float array
        SH coefficients of radiance.
    normals : (..., 3) float array
        Unit surface normals, world frame (Z up).

    Returns
    -------
    (...,) float64 array for (9,) coefficients, (..., C) for (9, C).
    """
    return eval_radiance(convolve_cosine(c), normals)


# --------------------------------------------------------------------------
# Colour

#: Rec. 709 luma weights for linear R, G, B (they sum to 1).
RGB_TO_LUMA = np.array([0.2126, 0.7152, 0.0722])
RGB_TO_LUMA.setflags(write=False)


def luminance(rgb_coeffs: np.ndarray) -> np.ndarray:
    """Monochrome lighting from RGB SH coefficients.

    ``c_i = 0.2126 c_i^R + 0.7152 c_i^G + 0.0722 c_i^B`` (Rec. 709 luma
    weights, :data:`RGB_TO_LUMA`, applied to linear values).  Projection is
    linear, so this equals the projection of the panorama's luminance.  A grey
    lighting (equal channels) keeps its coefficients.

    Parameters
    ----------
    rgb_coeffs : (9, 3) float array
        SH coefficients per linear R, G, B channel.

    Returns
    -------
    (9,) float64 array.
    """
    c = np.asarray(rgb_coeffs, dtype=np.float64)
    if c.shape != (SH_COUNT, 3):
        raise ValueError(f"rgb_coeffs must have shape (9, 3), got {c.shape}")
    return c @ RGB_TO_LUMA


# The projections and the windows, importable from here as before (imported last:
# they use the basis above).
from .sh_projection import (CUBE_FACES, GL_TO_WORLD, cubemap_directions, cubemap_solid_angles,  # noqa: E402,F401
                            equirect_directions, equirect_solid_angles, project_cubemap, project_equirect)
from .sh_window import (WINDOW_GRID_SIZE, WINDOW_TARGETS, WindowInfo, apply_window, window_factors,  # noqa: E402,F401
                        window_for, window_lighting)

"""Order-3 real spherical harmonics (9 coefficients), as SPEC section 1.

Index ``i = l*(l+1) + m`` for l = 0..2; world directions are unit vectors
``(x, y, z)`` in the Z-up world frame; Sloan's normalisation.  Lighting is
monochrome: a lighting is a float array of shape ``(9,)``; radiance from a
direction ω is ``L(ω) = Σ c[i] Y_i(ω)``.  Functions that also accept
``(9, C)`` coefficients treat each column as one colour channel.

Also here: projection of equirectangular panoramas (Blender's convention) and
OpenGL cube maps, rotation of coefficients, cosine-lobe convolution and
evaluation, Rec. 709 luminance, and the windowing that makes a lighting
non-negative without clamping it (SPEC section 1).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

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
# Equirectangular panoramas


def _equirect_elevations(rows: np.ndarray, height: int) -> np.ndarray:
    return (0.5 - (rows + 0.5) / height) * np.pi


def _equirect_azimuths(width: int) -> np.ndarray:
    u = (np.arange(width, dtype=np.float64) + 0.5) / width
    return (0.5 - u) * (2.0 * np.pi)


def _equirect_rows(row0: int, row1: int, height: int, width: int) -> np.ndarray:
    e = _equirect_elevations(np.arange(row0, row1, dtype=np.float64), height)[:, None]
    phi = _equirect_azimuths(width)[None, :]
    ce = np.cos(e)
    return np.stack(np.broadcast_arrays(np.cos(phi) * ce, np.sin(phi) * ce, np.sin(e)), axis=-1)


def _check_size(height: int, width: int) -> tuple[int, int]:
    h, w = int(height), int(width)
    if h < 1 or w < 1:
        raise ValueError(f"panorama size must be positive, got {height} x {width}")
    return h, w


def equirect_directions(height: int, width: int) -> np.ndarray:
    """World directions of the pixel centres of an equirectangular panorama.

    Blender's convention: row 0 is the top (zenith, +Z).  Pixel (row, col)
    has ``u = (col + 0.5)/W``, azimuth ``φ = (0.5 − u)·2π`` and elevation
    ``e = (0.5 − (row + 0.5)/H)·π`` and looks along
    ``(cos φ cos e, sin φ cos e, sin e)``.  The image centre looks along +X;
    moving right (u increasing) turns towards −Y; the left and right edges
    meet at −X.

    Parameters
    ----------
    height, width : int
        Panorama size H, W in pixels (usually W = 2H).

    Returns
    -------
    (H, W, 3) float64 array of unit directions, world frame (Z up).
    """
    h, w = _check_size(height, width)
    return _equirect_rows(0, h, h, w)


def equirect_solid_angles(height: int, width: int) -> np.ndarray:
    """Exact solid angle of each pixel of an equirectangular panorama.

    A pixel spans ``Δφ = 2π/W`` in azimuth and the elevation band
    ``[e_bottom, e_top]``; its solid angle is ``Δφ·(sin e_top − sin e_bottom)``.
    The values sum to 4π.

    Parameters
    ----------
    height, width : int
        Panorama size H, W in pixels.

    Returns
    -------
    (H, W) float64 array in steradians (constant along each row).
    """
    h, w = _check_size(height, width)
    edges = (0.5 - np.arange(h + 1, dtype=np.float64) / h) * np.pi
    band = np.sin(edges[:-1]) - np.sin(edges[1:])
    return np.repeat((band * (2.0 * np.pi / w))[:, None], w, axis=1)


def _as_image(image: np.ndarray, what: str) -> tuple[np.ndarray, bool]:
    """Return ``image`` as (H, W, C) float and whether it had no channel axis."""
    a = np.asarray(image)
    if a.ndim not in (2, 3):
        raise ValueError(f"{what} must have shape (H, W) or (H, W, C), got {a.shape}")
    if not np.issubdtype(a.dtype, np.floating) and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{what} must be numeric, got dtype {a.dtype}")
    mono = a.ndim == 2
    return (a[..., None] if mono else a), mono


def _check_finite(a: np.ndarray, what: str) -> None:
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise InputError(f"{what} has {bad} non-finite (NaN or infinite) values")


#: Pixels per chunk when projecting, to bound memory (the basis is 9 float64 per pixel).
_CHUNK_PIXELS = 1 << 19


def project_equirect(image: np.ndarray) -> np.ndarray:
    """Project an equirectangular panorama onto the 9 SH basis functions.

    ``c_i = Σ_pixels L(ω_p) Y_i(ω_p) ΔΩ_p`` with the pixel-centre directions of
    :func:`equirect_directions` (Blender's convention) and the exact solid
    angles of :func:`equirect_solid_angles`.

    Parameters
    ----------
    image : (H, W) or (H, W, C) float array
        Linear radiance, row 0 at the top (zenith).

    Returns
    -------
    (9,) float64 array for (H, W) input, (9, C) for (H, W, C).

    Raises
    ------
    InputError
        If the panorama has NaN or infinite values.
    """
    img, mono = _as_image(image, "panorama")
    _check_finite(img, "panorama")
    h, w, nc = img.shape
    weights = equirect_solid_angles(h, w)[:, 0]
    out = np.zeros((SH_COUNT, nc))
    step = max(1, _CHUNK_PIXELS // w)
    for r0 in range(0, h, step):
        r1 = min(h, r0 + step)
        basis = sh_basis(_equirect_rows(r0, r1, h, w))
        vals = img[r0:r1].astype(np.float64) * weights[r0:r1, None, None]
        out += np.einsum("hwi,hwc->ic", basis, vals)
    return out[:, 0] if mono else out


# --------------------------------------------------------------------------
# Cube maps

#: Face names of a cube map, in GL order (GL_TEXTURE_CUBE_MAP_POSITIVE_X + k).
CUBE_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

#: Default GL-frame → world-frame matrix: ``world = GL_TO_WORLD @ gl``.
#: Its columns are the world images of GL +X, +Y, +Z: GL +X → world +X,
#: GL +Y → world +Z, GL +Z → world −Y (so GL −Z → world +Y).  It is the
#: rotation by +90° about X (det = +1), so right-handed to right-handed, and
#: matches the camera convention: a GL camera looking down −Z with +Y up,
#: placed with an identity rotation, looks along world +Y with +Z up.
GL_TO_WORLD = np.array([[1.0, 0.0, 0.0],
                        [0.0, 0.0, -1.0],
                        [0.0, 1.0, 0.0]])
GL_TO_WORLD.setflags(write=False)


def _check_frame(gl_to_world: np.ndarray) -> np.ndarray:
    m = np.asarray(gl_to_world, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"gl_to_world must be a finite 3x3 matrix, got shape {m.shape}")
    if not np.allclose(m.T @ m, np.eye(3), atol=1e-6):
        raise ValueError("gl_to_world must be orthogonal (a rotation, or a rotation "
                         "times a mirror for a mirrored convention)")
    return m


def _face_gl_directions(face: str, sc: np.ndarray, tc: np.ndarray) -> np.ndarray:
    """Unnormalised GL-frame direction of face coordinates (sc, tc) ∈ [−1, 1]²,
    the inverse of the table of the OpenGL spec (section "Cube Map Texture
    Selection"): face +X has ma = rx, sc = −rz, tc = −ry, and so on."""
    one = np.ones_like(sc)
    table = {
        "+X": (one, -tc, -sc),
        "-X": (-one, -tc, sc),
        "+Y": (sc, one, tc),
        "-Y": (sc, -one, -tc),
        "+Z": (sc, -tc, one),
        "-Z": (-sc, -tc, -one),
    }
    return np.stack(table[face], axis=-1)


def _face_coords(n: int) -> tuple[np.ndarray, np.ndarray]:
    centres = 2.0 * (np.arange(n, dtype=np.float64) + 0.5) / n - 1.0
    tc, sc = np.meshgrid(centres, centres, indexing="ij")
    return sc, tc


def cubemap_directions(n: int, gl_to_world: np.ndarray = GL_TO_WORLD) -> dict[str, np.ndarray]:
    """World directions of the texel centres of an OpenGL cube map.

    Face arrays are indexed ``face[row, col]`` with texture coordinates
    ``s = (col + 0.5)/N`` and ``t = (row + 0.5)/N``: row 0 is t = 0, the first
    row of texels handed to ``glTexImage2D`` (the top row of a face image
    stored top-down, as face images on disk are).  With ``sc = 2s − 1`` and
    ``tc = 2t − 1`` the GL-frame direction (Y up) is, from the OpenGL table:

    ====  ==================  =================================
    face  GL direction        world direction (default frame)
    ====  ==================  =================================
    +X    ( 1, −tc, −sc)      ( 1,  sc, −tc)   top row up
    −X    (−1, −tc,  sc)      (−1, −sc, −tc)
    +Y    ( sc,  1,  tc)      ( sc, −tc,  1)   zenith
    −Y    ( sc, −1, −tc)      ( sc,  tc, −1)   nadir
    +Z    ( sc, −tc,  1)      ( sc, −1, −tc)
    −Z    (−sc, −tc, −1)      (−sc,  1, −tc)   looks along world +Y
    ====  ==================  =================================

    normalised, then mapped to the world (Z up) by ``gl_to_world``.

    Parameters
    ----------
    n : int
        Face size N in texels.
    gl_to_world : (3, 3) float array, optional
        Orthogonal matrix with ``world = gl_to_world @ gl``; default
        :data:`GL_TO_WORLD` (GL +X → +X, GL +Y → +Z, GL −Z → +Y).

    Returns
    -------
    dict mapping each name of :data:`CUBE_FACES` to an (N, N, 3) float64
    array of unit world directions.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"cube face size must be positive, got {n}")
    m = _check_frame(gl_to_world)
    sc, tc = _face_coords(n)
    out = {}
    for face in CUBE_FACES:
        d = _face_gl_directions(face, sc, tc)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        out[face] = d @ m.T
    return out


def cubemap_solid_angles(n: int) -> np.ndarray:
    """Exact solid angle of each texel of one cube-map face (the same for all six).

    On the face plane at distance 1 the area element subtends
    ``dΩ = da db / (1 + a² + b²)^{3/2}``, whose integral over
    ``[0, a] × [0, b]`` is ``F(a, b) = atan2(a b, √(1 + a² + b²))``; a texel
    ``[a0, a1] × [b0, b1]`` gets ``F(a1,b1) − F(a0,b1) − F(a1,b0) + F(a0,b0)``.
    The six faces sum to 4π.

    Parameters
    ----------
    n : int
        Face size N in texels.

    Returns
    -------
    (N, N) float64 array in steradians.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"cube face size must be positive, got {n}")
    edges = 2.0 * np.arange(n + 1, dtype=np.float64) / n - 1.0
    a, b = np.meshgrid(edges, edges, indexing="ij")
    f = np.arctan2(a * b, np.sqrt(1.0 + a * a + b * b))
    return f[1:, 1:] - f[:-1, 1:] - f[1:, :-1] + f[:-1, :-1]


def project_cubemap(faces: dict[str, np.ndarray],
                    gl_to_world: np.ndarray = GL_TO_WORLD) -> np.ndarray:
    """Project an OpenGL cube map onto the 9 SH basis functions.

    ``c_i = Σ_texels L(ω) Y_i(ω) ΔΩ`` with the texel-centre directions of
    :func:`cubemap_directions` and the exact solid angles of
    :func:`cubemap_solid_angles`.

    Parameters
    ----------
    faces : dict
        Exactly the keys ``'+X', '-X', '+Y', '-Y', '+Z', '-Z'`` (GL face
        names, GL frame), each an (N, N) or (N, N, C) float array of linear
        radiance indexed ``[row, col]`` as described in
        :func:`cubemap_directions`; all faces the same shape.
    gl_to_world : (3, 3) float array, optional
        Orthogonal matrix with ``world = gl_to_world @ gl``; default
        :data:`GL_TO_WORLD`.

    Returns
    -------
    (9,) float64 array for (N, N) faces, (9, C) for (N, N, C).

    Raises
    ------
    InputError
        If a face has NaN or infinite values.
    """
    if not isinstance(faces, dict) or set(faces) != set(CUBE_FACES):
        got = sorted(faces) if isinstance(faces, dict) else type(faces).__name__
        raise ValueError(f"faces must be a dict with keys {list(CUBE_FACES)}, got {got}")
    imgs = {}
    for face in CUBE_FACES:
        img, mono = _as_image(faces[face], f"cube face {face}")
        if img.shape[0] != img.shape[1]:
            raise ValueError(f"cube face {face} must be square, got {img.shape[:2]}")
        _check_finite(img, f"cube face {face}")
        imgs[face] = img
    shapes = {np.asarray(faces[f]).shape for f in CUBE_FACES}
    if len(shapes) != 1:
        raise ValueError(f"cube faces must all have the same shape, got {sorted(shapes)}")
    m = _check_frame(gl_to_world)
    n, _, nc = imgs["+X"].shape
    weights = cubemap_solid_angles(n)
    sc, tc = _face_coords(n)
    out = np.zeros((SH_COUNT, nc))
    step = max(1, _CHUNK_PIXELS // n)
    for face in CUBE_FACES:
        for r0 in range(0, n, step):
            r1 = min(n, r0 + step)
            d = _face_gl_directions(face, sc[r0:r1], tc[r0:r1])
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            basis = sh_basis(d @ m.T)
            vals = imgs[face][r0:r1].astype(np.float64) * weights[r0:r1, :, None]
            out += np.einsum("hwi,hwc->ic", basis, vals)
    return out[:, 0] if mono else out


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

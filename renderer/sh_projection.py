"""Projection of environment images onto the 9 SH basis functions (SPEC section 1):
equirectangular panoramas (Blender's convention) and OpenGL cube maps, with each
texel's exact solid angle.  Part of :mod:`renderer.sh`, which re-exports these names.
"""
from __future__ import annotations


import numpy as np

from .errors import InputError
from .sh import SH_COUNT, fill_basis, sh_basis  # noqa: F401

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

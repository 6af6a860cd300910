"""Environment-map formats of the panorama library (:mod:`datagen.light_library`):
equirect resampling, OpenGL cube maps to equirect (with their seam check), and DDS cube
maps.  Their names are importable from :mod:`datagen.light_library` too.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from renderer.cube_faces import FACE_STEMS
from renderer.errors import InputError
from renderer.panorama import sample_equirect
from renderer.sh import CUBE_FACES, GL_TO_WORLD, equirect_directions

#: The library's panorama size (equirect, 2:1).
PANORAMA_HEIGHT, PANORAMA_WIDTH = 512, 1024
#: Face-file stems of ``hdr-cube-6`` entries, in GL order (:data:`renderer.sh.CUBE_FACES`).
CUBE_FILE_STEMS = tuple(FACE_STEMS)          # one list of stems: renderer.cube_faces


# -------------------------------------------------------------- resampling ----

def resample_equirect(pano: np.ndarray, height: int = PANORAMA_HEIGHT, width: int = PANORAMA_WIDTH) -> np.ndarray:
    """Resample an equirect panorama (any 2:1 size) to ``height`` x ``width``.

    Whole-number reductions are exact box filters (each output pixel is the
    mean of the input pixels it covers, so the radiance integral is kept up
    to the cosine variation inside a pixel); other reductions use OpenCV's
    area filter; enlargements are bilinear, wrapping in azimuth.

    Parameters
    ----------
    pano : (H, W, C) float array
        Linear radiance, equirect (row 0 the zenith), any convention (the
        resampling keeps it).
    height, width : int
        Output size.

    Returns
    -------
    (height, width, C) float32 array.
    """
    p = np.asarray(pano, dtype=np.float32)
    h, w = p.shape[:2]
    if (h, w) == (height, width):
        return p.copy()
    if h % height == 0 and w % width == 0 and h // height == w // width:
        k = h // height
        return p.reshape(height, k, width, k, -1).mean(axis=(1, 3), dtype=np.float64).astype(np.float32)
    if h >= height and w >= width:
        import cv2
        out = cv2.resize(p, (width, height), interpolation=cv2.INTER_AREA)
        return out.reshape(height, width, -1).astype(np.float32)
    rows = (np.arange(height) + 0.5) * h / height - 0.5
    cols = (np.arange(width) + 0.5) * w / width - 0.5
    return sample_equirect(p, cols[None, :].repeat(height, 0), rows[:, None].repeat(width, 1))


# --------------------------------------------------------------- cube maps ----

def _gl_face_table(face: str, sc: np.ndarray, tc: np.ndarray) -> np.ndarray:
    """GL direction of face coordinates (sc, tc), the OpenGL cube-map table
    (as :func:`renderer.sh.cubemap_directions`); valid beyond [−1, 1] too."""
    one = np.ones_like(sc)
    table = {"+X": (one, -tc, -sc), "-X": (-one, -tc, sc), "+Y": (sc, one, tc),
             "-Y": (sc, -one, -tc), "+Z": (sc, -tc, one), "-Z": (-sc, -tc, -one)}
    return np.stack(table[face], axis=-1)


def _gl_face_coords(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face index (into CUBE_FACES), s and t in [0, 1] of GL directions (..., 3)."""
    x, y, z = g[..., 0], g[..., 1], g[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    xmaj = (ax >= ay) & (ax >= az)
    ymaj = ~xmaj & (ay >= az)
    face = np.where(xmaj, np.where(x >= 0, 0, 1), np.where(ymaj, np.where(y >= 0, 2, 3), np.where(z >= 0, 4, 5)))
    conds = [face == k for k in range(6)]
    sc = np.select(conds, [-z, z, x, x, x, -x])
    tc = np.select(conds, [-y, -y, z, -z, -y, -y])
    ma = np.maximum(np.select(conds, [ax, ax, ay, ay, az, az]), 1e-300)
    return face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)


def _stack_faces(faces: dict[str, np.ndarray]) -> np.ndarray:
    if not isinstance(faces, dict) or set(faces) != set(CUBE_FACES):
        raise InputError(f"cube map: expected the faces {', '.join(CUBE_FACES)}")
    arrs = [np.asarray(faces[f], dtype=np.float32) for f in CUBE_FACES]
    arrs = [a[..., None] if a.ndim == 2 else a for a in arrs]
    shapes = {a.shape for a in arrs}
    if len(shapes) != 1 or arrs[0].ndim != 3 or arrs[0].shape[0] != arrs[0].shape[1]:
        raise InputError(f"cube map: faces must be square and of one shape, got {sorted(shapes)}")
    return np.stack(arrs)


def _padded_faces(stack: np.ndarray) -> np.ndarray:
    """(6, N+2, N+2, C): each face with a one-texel border taken (nearest) from its neighbours."""
    n = stack.shape[1]
    out = np.zeros((6, n + 2, n + 2, stack.shape[3]), np.float32)
    out[:, 1:-1, 1:-1] = stack
    centres = 2.0 * (np.arange(-1, n + 1, dtype=np.float64) + 0.5) / n - 1.0
    tc, sc = np.meshgrid(centres, centres, indexing="ij")
    ring = np.ones((n + 2, n + 2), bool)
    ring[1:-1, 1:-1] = False
    for k, face in enumerate(CUBE_FACES):
        g = _gl_face_table(face, sc[ring], tc[ring])
        f2, s2, t2 = _gl_face_coords(g)
        c = np.clip(np.floor(s2 * n).astype(np.int64), 0, n - 1)
        r = np.clip(np.floor(t2 * n).astype(np.int64), 0, n - 1)
        out[k][ring] = stack[f2, r, c]
    return out


def sample_cubemap(faces: dict[str, np.ndarray], dirs: np.ndarray,
                   gl_to_world: np.ndarray = GL_TO_WORLD) -> np.ndarray:
    """Bilinear lookup of world directions in an OpenGL cube map.

    Parameters
    ----------
    faces : dict
        The six faces (keys :data:`renderer.sh.CUBE_FACES`), each (N, N, C)
        or (N, N) float, linear radiance, indexed ``[row, col]`` as
        :func:`renderer.sh.cubemap_directions` describes.
    dirs : (..., 3) float array
        Directions in the world frame (Z up); need not be unit length.
    gl_to_world : (3, 3) float array
        Orthogonal matrix, ``world = gl_to_world @ gl``.

    Returns
    -------
    (..., C) float32 array.  Texels are blended across face edges (each face
    is padded with one texel of its neighbours).
    """
    stack = _stack_faces(faces)
    padded = _padded_faces(stack)
    n = stack.shape[1]
    m = np.asarray(gl_to_world, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    g = d @ m  # gl = mᵀ world, as row vectors
    face, s, t = _gl_face_coords(g)
    col = s * n + 0.5  # padded index: texel centre k sits at k + 1
    row = t * n + 0.5
    c0 = np.clip(np.floor(col), 0, n).astype(np.int64)
    r0 = np.clip(np.floor(row), 0, n).astype(np.int64)
    fc = np.clip(col - c0, 0.0, 1.0)[..., None].astype(np.float32)
    fr = np.clip(row - r0, 0.0, 1.0)[..., None].astype(np.float32)
    top = padded[face, r0, c0] * (1 - fc) + padded[face, r0, c0 + 1] * fc
    bottom = padded[face, r0 + 1, c0] * (1 - fc) + padded[face, r0 + 1, c0 + 1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float32)


def cube_to_equirect(faces: dict[str, np.ndarray], height: int = PANORAMA_HEIGHT, width: int = PANORAMA_WIDTH,
                     gl_to_world: np.ndarray = GL_TO_WORLD) -> np.ndarray:
    """Convert an OpenGL cube map to an equirect panorama (Blender's convention).

    Each panorama pixel takes the bilinear cube lookup (:func:`sample_cubemap`)
    of its centre direction (:func:`renderer.sh.equirect_directions`).

    Parameters
    ----------
    faces : dict
        Six (N, N, C) float faces, GL face names and indexing.
    height, width : int
        Panorama size.
    gl_to_world : (3, 3) float array
        ``world = gl_to_world @ gl``; :data:`renderer.sh.GL_TO_WORLD` by default.

    Returns
    -------
    (height, width, C) float32 array.
    """
    return sample_cubemap(faces, equirect_directions(height, width), gl_to_world)


def cube_seam_ratio(faces: dict[str, np.ndarray]) -> float:
    """How well the faces of a cube map join, as the OpenGL table places them.

    The mean absolute difference of log luminance between each face's edge
    texels and the neighbouring face's texels just across the edge, divided by
    the same difference between the edge texels and the texels one row
    inside.  About 1 for a cube map whose faces are oriented as the table
    says; well above 1 (typically 2–10) when a face is flipped, rotated or
    swapped.

    Parameters
    ----------
    faces : dict
        Six (N, N, C) float faces (GL names and indexing).

    Returns
    -------
    float, dimensionless.
    """
    stack = _stack_faces(faces)
    lum = np.log(np.maximum(stack.mean(axis=3, keepdims=True), 1e-6)).astype(np.float32)
    padded = _padded_faces(lum)[..., 0]
    inner = lum[..., 0]
    across = np.concatenate([np.abs(padded[:, 0, 1:-1] - inner[:, 0]).ravel(),
                             np.abs(padded[:, -1, 1:-1] - inner[:, -1]).ravel(),
                             np.abs(padded[:, 1:-1, 0] - inner[:, :, 0]).ravel(),
                             np.abs(padded[:, 1:-1, -1] - inner[:, :, -1]).ravel()])
    within = np.concatenate([np.abs(inner[:, 1] - inner[:, 0]).ravel(), np.abs(inner[:, -2] - inner[:, -1]).ravel(),
                             np.abs(inner[:, :, 1] - inner[:, :, 0]).ravel(),
                             np.abs(inner[:, :, -2] - inner[:, :, -1]).ravel()])
    return float(across.mean() / max(float(within.mean()), 1e-9))


# --------------------------------------------------------------------- DDS ----

_DXGI_FORMATS = {2: ("<f4", 4), 6: ("<f4", 3), 10: ("<f2", 4)}
_D3D_FOURCC = {113: ("<f2", 4), 116: ("<f4", 4)}  # D3DFMT_A16B16G16R16F, D3DFMT_A32B32G32R32F
_DDSCAPS2_CUBEMAP, _DDSCAPS2_ALL_FACES = 0x200, 0xFC00
_DDSD_MIPMAPCOUNT = 0x20000


def read_dds_cubemap(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read mip level 0 of a DirectDraw Surface cube map with float texels.

    Supported: the DX10 header with ``DXGI_FORMAT_R16G16B16A16_FLOAT``,
    ``R32G32B32A32_FLOAT`` or ``R32G32B32_FLOAT``, and the legacy FourCC codes
    113 / 116 (16- / 32-bit float RGBA).  The six faces are stored in the
    order +X, −X, +Y, −Y, +Z, −Z, each followed by its mip chain; face rows
    top-down (row 0 is v = 0, which is t = 0 of the OpenGL table, so the
    faces index like :func:`renderer.sh.cubemap_directions`).

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    dict of GL face name → (N, N, 3) float32 linear RGB (alpha dropped).

    Raises
    ------
    InputError
        Not a DDS file, not a complete cube map, an unsupported pixel format,
        truncated, or non-finite texels; the message names the file.
    """
    name = os.fspath(path)
    try:
        data = Path(name).read_bytes()
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if len(data) < 128 or data[:4] != b"DDS " or struct.unpack_from("<I", data, 4)[0] != 124:
        raise InputError(f"{name} is not a DDS file")
    flags, height, width = struct.unpack_from("<3I", data, 8)
    mips = struct.unpack_from("<I", data, 28)[0] if flags & _DDSD_MIPMAPCOUNT else 1
    pf_flags, fourcc = struct.unpack_from("<2I", data, 80)
    caps2 = struct.unpack_from("<I", data, 112)[0]
    pos = 128
    if fourcc == struct.unpack("<I", b"DX10")[0]:
        if len(data) < 148:
            raise InputError(f"{name} is truncated (DX10 header)")
        dxgi, _dim, misc, array_size = struct.unpack_from("<4I", data, 128)
        pos = 148
        cube = bool(misc & 0x4) and array_size == 1
        fmt = _DXGI_FORMATS.get(dxgi)
        what = f"DXGI format {dxgi}"
    else:
        cube = bool(caps2 & _DDSCAPS2_CUBEMAP) and (caps2 & _DDSCAPS2_ALL_FACES) == _DDSCAPS2_ALL_FACES
        fmt = _D3D_FOURCC.get(fourcc) if pf_flags & 0x4 else None
        what = f"FourCC {fourcc:#x}, pixel-format flags {pf_flags:#x}"
    if not cube or width != height or width < 1:
        raise InputError(f"{name} is not a complete cube map ({width} x {height}, caps2 {caps2:#x})")
    if fmt is None:
        raise InputError(f"{name}: unsupported DDS pixel format ({what}); only float RGBA is read")
    dtype, channels = fmt
    texel = np.dtype(dtype).itemsize * channels
    sizes = [max(1, width >> k) for k in range(max(1, mips))]
    chain = sum(s * s * texel for s in sizes)
    if pos + 6 * chain > len(data):
        raise InputError(f"{name} is truncated ({len(data)} bytes, {pos + 6 * chain} expected)")
    n = width
    out = {}
    for k, face in enumerate(CUBE_FACES):
        start = pos + k * chain
        arr = np.frombuffer(data, dtype=dtype, count=n * n * channels, offset=start).reshape(n, n, channels)
        rgb = arr[..., :3].astype(np.float32)
        if not np.all(np.isfinite(rgb)):
            raise InputError(f"{name}: face {face} has non-finite texels")
        out[face] = np.ascontiguousarray(rgb)
    return out

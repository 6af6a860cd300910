"""Reading KTX 1 cube maps (the sky boxes open3d ships, written by Filament).

KTX 1 (Khronos): a 12-byte identifier, thirteen 32-bit header fields
(endianness, glType, glTypeSize, glFormat, glInternalFormat,
glBaseInternalFormat, width, height, depth, array elements, faces, mip
levels, key/value bytes), the key/value data, then per mip level a 32-bit
``imageSize`` (for a non-array cube map: the bytes of one face) and the
faces in GL order +X, −X, +Y, −Y, +Z, −Z, each padded to 4 bytes.

Decoded formats: ``GL_R11F_G11F_B10F`` (packed unsigned floats, what
Filament's ``cmgen`` writes), and uncompressed ``GL_RGB``/``GL_RGBA`` with
``GL_FLOAT``, ``GL_HALF_FLOAT`` or ``GL_UNSIGNED_BYTE`` (the latter taken as
sRGB and decoded to linear).  Compressed textures (glType 0) are refused with
a message: there is no decoder here.  Only the first mip level is read.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from renderer.colour import srgb_to_linear
from renderer.errors import InputError
from renderer.sh import CUBE_FACES

KTX1_IDENTIFIER = b"\xabKTX 11\xbb\r\n\x1a\n"
GL_UNSIGNED_BYTE = 0x1401
GL_FLOAT = 0x1406
GL_HALF_FLOAT = 0x140B
GL_RGB = 0x1907
GL_RGBA = 0x1908
GL_R11F_G11F_B10F = 0x8C3A
GL_UNSIGNED_INT_10F_11F_11F_REV = 0x8C3B


def _unpack_small_float(bits: np.ndarray, mantissa_bits: int) -> np.ndarray:
    """Unsigned 11- or 10-bit floats (5-bit exponent, bias 15) to float32."""
    m = (bits & ((1 << mantissa_bits) - 1)).astype(np.float32)
    e = (bits >> mantissa_bits) & 0x1F
    scale = float(1 << mantissa_bits)
    normal = np.ldexp(1.0 + m / scale, e.astype(np.int32) - 15)
    sub = np.ldexp(m / scale, -14)
    out = np.where(e == 0, sub, normal).astype(np.float32)
    out[e == 31] = np.inf  # inf/NaN: caught by the finiteness check of the caller
    return out


def decode_r11g11b10f(packed: np.ndarray) -> np.ndarray:
    """Decode ``GL_R11F_G11F_B10F`` texels.

    Parameters
    ----------
    packed : (...,) uint32
        R in bits 0–10, G in bits 11–21, B in bits 22–31 (the layout of
        ``GL_UNSIGNED_INT_10F_11F_11F_REV``).

    Returns
    -------
    (..., 3) float32 linear RGB.
    """
    p = np.asarray(packed, dtype=np.uint32)
    return np.stack([_unpack_small_float(p & 0x7FF, 6),
                     _unpack_small_float((p >> 11) & 0x7FF, 6),
                     _unpack_small_float((p >> 22) & 0x3FF, 5)], axis=-1)


def read_ktx_cubemap(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read the first mip level of a KTX 1 cube map.

    Parameters
    ----------
    path : str or PathLike
        The ``.ktx`` file.

    Returns
    -------
    dict mapping each GL face name of :data:`renderer.sh.CUBE_FACES` to an
    (N, N, 3) float32 array of linear radiance, rows as stored (row 0 is
    the first row of the face, t = 0 in GL terms), ready for
    :func:`renderer.sh.project_cubemap`.

    Raises
    ------
    InputError
        Not a KTX 1 file, truncated, not a cube map, a compressed or
        unsupported pixel format, or non-finite texels; the message names
        the file.
    """
    name = os.fspath(path)
    try:
        data = Path(name).read_bytes()
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if not data.startswith(KTX1_IDENTIFIER) or len(data) < 64:
        raise InputError(f"{name} is not a KTX 1 file")
    endian = struct.unpack_from("<I", data, 12)[0]
    order = "<" if endian == 0x04030201 else ">" if endian == 0x01020304 else None
    if order is None:
        raise InputError(f"{name} is a corrupt KTX file (bad endianness field 0x{endian:08x})")
    (gl_type, _type_size, gl_format, internal, _base, width, height, depth,
     arrays, faces, _mips, kv_bytes) = struct.unpack_from(order + "12I", data, 16)
    if faces != 6 or width != height or depth > 1 or arrays > 1:
        raise InputError(f"{name} is not a cube map (faces {faces}, {width} x {height}, "
                         f"depth {depth}, array elements {arrays})")
    if gl_type == 0:
        raise InputError(f"{name} holds a compressed texture (glInternalFormat 0x{internal:04x}); "
                         "compressed KTX cannot be decoded here")
    n = width
    if internal == GL_R11F_G11F_B10F or gl_type == GL_UNSIGNED_INT_10F_11F_11F_REV:
        texel_bytes, decode = 4, "r11g11b10f"
    elif gl_format in (GL_RGB, GL_RGBA) and gl_type in (GL_FLOAT, GL_HALF_FLOAT, GL_UNSIGNED_BYTE):
        channels = 3 if gl_format == GL_RGB else 4
        size = {GL_FLOAT: 4, GL_HALF_FLOAT: 2, GL_UNSIGNED_BYTE: 1}[gl_type]
        texel_bytes, decode = channels * size, (gl_type, channels)
    else:
        raise InputError(f"{name}: unsupported KTX pixel format (glType 0x{gl_type:04x}, glFormat "
                         f"0x{gl_format:04x}, glInternalFormat 0x{internal:04x})")
    row_bytes = n * texel_bytes
    face_bytes = row_bytes * n  # rows are 4-byte aligned; every supported row length already is
    if row_bytes % 4:
        face_bytes = ((row_bytes + 3) // 4 * 4) * n
    pos = 64 + kv_bytes
    if pos + 4 > len(data):
        raise InputError(f"{name} is truncated (no image data)")
    image_size = struct.unpack_from(order + "I", data, pos)[0]
    pos += 4
    if image_size < face_bytes:
        raise InputError(f"{name} is corrupt: a face holds {image_size} bytes, {face_bytes} expected")
    stride = (image_size + 3) // 4 * 4
    if pos + 5 * stride + face_bytes > len(data):
        raise InputError(f"{name} is truncated ({len(data)} bytes)")
    out = {}
    for k, face in enumerate(CUBE_FACES):
        raw = data[pos + k * stride: pos + k * stride + face_bytes]
        if decode == "r11g11b10f":
            texels = np.frombuffer(raw, dtype=order + "u4").reshape(n, n)
            rgb = decode_r11g11b10f(texels)
        else:
            gl_t, channels = decode
            dt = {GL_FLOAT: order + "f4", GL_HALF_FLOAT: order + "f2", GL_UNSIGNED_BYTE: "u1"}[gl_t]
            arr = np.frombuffer(raw, dtype=dt).reshape(n, n, channels)[..., :3]
            rgb = (srgb_to_linear(arr.astype(np.float32) / 255.0) if gl_t == GL_UNSIGNED_BYTE
                   else arr.astype(np.float32))
        if not np.all(np.isfinite(rgb)):
            raise InputError(f"{name}: face {face} has non-finite texels")
        out[face] = np.ascontiguousarray(rgb, dtype=np.float32)
    return out

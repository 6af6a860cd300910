"""Reading and writing single images (photos, backgrounds, panoramas, results).

In memory an image is linear-light float32 (SPEC section 1): 8/16-bit files
(PNG, JPEG, TIFF) are decoded from sRGB, OpenEXR, Radiance HDR and float TIFF
are taken as linear.  Every failure a user's file can cause is an
:class:`~renderer.errors.InputError` with one message naming the file; no
OpenCV or OpenEXR exception reaches the caller.  Colour profiles (ICC) are
ignored: 8/16-bit files are taken to be sRGB.
"""
from __future__ import annotations

import contextlib
import io
import math
import os
import re
import struct
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import cv2  # renderer/__init__ has enabled OpenCV's EXR codec before this import
import OpenEXR

from .atomic import atomic_path
from .colour import linear_to_srgb, srgb_to_linear
from .errors import InputError
from .user_files import open_user_file

#: Largest image read without downscaling: 64 Mi pixels (8192 x 8192 fits).
DEFAULT_MAX_PIXELS = 64 * 1024 * 1024
#: With downscaling, images up to this many pixels (or the pixel limit, if
#: larger) are decoded and then reduced; larger ones are refused before decoding.
DOWNSCALE_MAX_PIXELS = 4 * DEFAULT_MAX_PIXELS
#: Decoding an OpenEXR file reads all its channels: at most this many bytes
#: per allowed pixel (RGBA float32 twice over) are decoded.
EXR_BYTES_PER_PIXEL = 32
#: Bytes a file may hold besides its pixels (EXIF, ICC profiles, text) before
#: it is refused as too large for its dimensions.
METADATA_BYTES = 64 * 1024 * 1024

#: Extensions :func:`read_image` accepts (lower case) and the format each names.
READ_EXTENSIONS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF",
                   ".exr": "OpenEXR", ".hdr": "Radiance HDR"}
#: Bit depths :func:`write_image` accepts per extension; the first is the default.
WRITE_BIT_DEPTHS = {".png": (8, 16), ".jpg": (8,), ".jpeg": (8,), ".tif": (16, 8), ".tiff": (16, 8),
                    ".exr": (32, 16), ".hdr": (32,)}
JPEG_QUALITY = 95
HALF_MAX = 65504.0

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (C4 = DHT, C8 = JPG extension, CC = DAC are not frames).
_JPEG_SOF = {m for m in range(0xC0, 0xD0) if m not in (0xC4, 0xC8, 0xCC)}
_HDR_RESOLUTION = re.compile(rb"([-+])([XY]) +(\d+) +([-+])([XY]) +(\d+)")


@dataclass
class Image:
    """A decoded image.

    Attributes
    ----------
    rgb : np.ndarray, (H, W, 3) float32
        Linear-light colour, row 0 at the top.  Greyscale files give three
        equal channels.  Colour is as stored in the file: straight (not
        premultiplied) for PNG/TIFF, premultiplied by alpha for OpenEXR (the
        EXR convention).
    alpha : np.ndarray, (H, W) float32 in [0, 1], or None
        Coverage, never sRGB-decoded; None when the file has no alpha.
    path : str
        The file it was read from.
    source_bits : int
        Bits per sample in the file: 8 or 16 for integer formats, 16 for
        half-float EXR, 32 for float EXR/TIFF and Radiance HDR.
    """

    rgb: np.ndarray
    alpha: np.ndarray | None
    path: str
    source_bits: int

    @property
    def height(self) -> int:
        """Rows of the image (pixels)."""
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        """Columns of the image (pixels)."""
        return int(self.rgb.shape[1])


# --------------------------------------------------------------------------- reading

def read_image(path: str | os.PathLike, *, max_pixels: int = DEFAULT_MAX_PIXELS,
               downscale: bool = False, max_aspect: float | None = None) -> Image:
    """Read a PNG, JPEG, TIFF, OpenEXR or Radiance HDR file as linear float32.

    The format is taken from the file's content (a JPEG named ``.png`` reads
    as JPEG); the extension must be one of :data:`READ_EXTENSIONS`.

    - PNG, TIFF (8/16-bit): sRGB-decoded; greyscale is expanded to three
      channels; an alpha channel is returned separately and only rescaled to
      [0, 1].  Float TIFF is taken as linear.
    - JPEG: sRGB-decoded, EXIF orientation applied (the image is returned
      upright), greyscale expanded.
    - OpenEXR: the first part only.  Its unprefixed ``R G B`` (and ``A``)
      channels, or unprefixed ``Y`` (greyscale); if there are no unprefixed
      colour channels, the first layer (in the header's alphabetical channel
      order) that has ``<layer>.R``, ``.G`` and ``.B``, with ``<layer>.A`` as
      alpha.  Half channels are widened to float32.  The data window is read;
      the display window is ignored.
    - Radiance HDR: linear.

    Only a regular file is opened (a named pipe or a device is refused before
    it is opened).  The header is read first, alone: the format, the width and
    height and (EXR) the channels come from it, and the size limits, the
    aspect ratio and the file size are checked before the rest of the file is
    read or anything is decoded.  The whole file is then checked for
    truncation (PNG chunks up to IEND, the JPEG end-of-image marker, the TIFF
    directory, OpenEXR's own reader) before decoding.

    Parameters
    ----------
    path : str or PathLike
        The file.
    max_pixels : int
        Largest width x height accepted.
    downscale : bool
        If True, an image over ``max_pixels`` (up to
        :data:`DOWNSCALE_MAX_PIXELS`) is decoded and then reduced
        (area averaging in linear light, colour premultiplied by alpha while
        averaging) to the largest size with the same aspect ratio that fits;
        if False it is refused.
    max_aspect : float, optional
        Largest ratio of the long side to the short side accepted (None: any).

    Returns
    -------
    Image

    Raises
    ------
    InputError
        The file does not exist, is a folder, a named pipe or a device, is
        empty, has an unsupported extension or content, is truncated or
        corrupt, has zero width or height, is over ``max_pixels`` (and
        ``downscale`` is False, or it is over the downscaling limit), is more
        elongated than ``max_aspect``, is much larger in bytes than its
        dimensions allow, (OpenEXR) has channels that would take more than
        :data:`EXR_BYTES_PER_PIXEL` bytes per allowed pixel to decode, or
        (float formats) holds NaN or infinite values.  The message names the
        file.
    """
    name = os.fspath(path)
    if isinstance(max_pixels, bool) or not isinstance(max_pixels, (int, np.integer)) or max_pixels < 1:
        raise InputError(f"cannot read {name}: max_pixels must be a positive whole number, not {max_pixels!r}")
    info, data = _read_checked(name, max_pixels, downscale, max_aspect)
    kind = info.kind
    size = _HEADER_SIZE[kind](data, name)   # the structure of the whole file: truncation
    if size is not None and tuple(size) != (info.width, info.height):
        raise _corrupt(name, f"its header says {info.width} x {info.height} pixels, its frame {size[0]} x {size[1]}")

    try:
        if kind == "exr":
            rgb, alpha, bits = _decode_exr(data, name)
        else:
            rgb, alpha, bits = _decode_cv2(data, kind, name)
    except MemoryError:
        raise InputError(f"{name} ({info.width} x {info.height} pixels) could not be decoded: out of memory") \
            from None
    del data
    if bits == 32 or kind == "exr":
        _check_finite(name, rgb, alpha)

    height, width = rgb.shape[:2]
    _check_size(name, width, height, max_pixels, downscale)
    if width * height > max_pixels:
        rgb, alpha = _downscale(rgb, alpha, max_pixels, premultiplied=kind == "exr")
    return Image(rgb=rgb, alpha=alpha, path=name, source_bits=bits)


@dataclass
class ImageInfo:
    """What the header of an image file says, read without decoding it.

    Attributes
    ----------
    kind : str
        ``png``, ``jpeg``, ``tiff``, ``exr`` or ``hdr``.
    width, height : int
        Pixels (the data window for OpenEXR; as stored, before any EXIF
        rotation, for JPEG).
    file_size : int
        Bytes.
    max_file_size : int
        The largest size in bytes a genuine file of these dimensions (and
        channels) can have; a larger file is refused.
    decoded_bytes : int
        Bytes per pixel of the decoded samples the reader holds at once
        (every channel of an OpenEXR file).
    """

    kind: str
    width: int
    height: int
    file_size: int
    max_file_size: int
    decoded_bytes: int


def probe_image(path: str | os.PathLike) -> ImageInfo:
    """Format, dimensions and size of an image file from its header alone.

    Reads at most a few kilobytes (the header) of a regular file; nothing is
    decoded, so a file that claims huge dimensions costs nothing.

    Parameters
    ----------
    path : str or PathLike
        The file.

    Returns
    -------
    ImageInfo

    Raises
    ------
    InputError
        Naming the file: it is missing, not a regular file, empty, has an
        unsupported extension or content, or its header is broken.
    """
    name = os.fspath(path)
    handle, file_size = _open_image_file(name)
    with handle:
        return _probe(handle, file_size, name)


def _open_image_file(name: str):
    p = Path(name)
    if p.suffix.lower() not in READ_EXTENSIONS and p.exists() and not p.is_dir():
        known = ", ".join(sorted(READ_EXTENSIONS))
        raise InputError(f"{name} has an unsupported extension '{p.suffix}' (supported: {known})")
    return open_user_file(name, "an image file")


def _read_checked(name: str, max_pixels: int, downscale: bool,
                  max_aspect: float | None) -> tuple[ImageInfo, bytes]:
    """The header's facts and the whole file, after every check that the
    header allows (size, aspect ratio, file size, EXR decoding memory)."""
    handle, file_size = _open_image_file(name)
    with handle:
        info = _probe(handle, file_size, name)
        _check_size(name, info.width, info.height, max_pixels, downscale)
        decode_limit = max(max_pixels, DOWNSCALE_MAX_PIXELS) if downscale else max_pixels
        if info.width * info.height > decode_limit:
            raise InputError(f"{name} is {info.width} x {info.height} = {info.width * info.height:,} pixels, more "
                             f"than {decode_limit:,} pixels, too large to decode and downscale; it was not loaded")
        if max_aspect is not None:
            check_aspect(name, info.width, info.height, max_aspect)
        if info.file_size > info.max_file_size:
            raise InputError(f"{name} is {info.file_size:,} bytes, more than any {info.width} x {info.height} "
                             f"{_FORMAT_NAMES[info.kind]} image can be ({info.max_file_size:,} bytes at most); "
                             f"it was not loaded (the file is corrupt)")
        if info.kind == "exr":
            need = info.decoded_bytes * info.width * info.height
            budget = EXR_BYTES_PER_PIXEL * max(max_pixels, min(info.width * info.height, decode_limit))
            if need > budget:
                raise InputError(f"{name} has {info.decoded_bytes} bytes of channels per pixel; decoding its "
                                 f"{info.width} x {info.height} pixels would take {need / 2**30:.1f} GiB, more "
                                 f"than the limit of {budget / 2**30:.1f} GiB; it was not loaded")
        try:
            handle.seek(0)
            data = handle.read()
        except OSError as exc:
            raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
        except MemoryError:
            raise InputError(f"{name} ({info.file_size:,} bytes) could not be read: out of memory") from None
    if len(data) != info.file_size:
        raise InputError(f"{name} changed while it was read ({info.file_size:,} bytes, then {len(data):,})")
    return info, data


def check_aspect(name: str, width: int, height: int, max_aspect: float) -> None:
    """Refuse an image more elongated than ``max_aspect`` : 1.

    Parameters
    ----------
    name : str
        The file, for the message.
    width, height : int
        Its pixels (positive).
    max_aspect : float
        Largest ratio of the long side to the short side.

    Raises
    ------
    InputError
        Naming the file, its size and the limit.
    """
    long_side, short_side = max(width, height), min(width, height)
    if long_side > max_aspect * short_side:
        ratio = f"{long_side / short_side:,.1f}".rstrip("0").rstrip(".")
        raise InputError(f"{name} is {width} x {height} pixels, an aspect ratio of "
                         f"{ratio}:1, more elongated than the limit of {max_aspect:g}:1; "
                         f"it was not loaded (crop it first)")


class _Head:
    """Random access to a few bytes of an open file (reads never past its end)."""

    def __init__(self, handle, size: int):
        self.handle, self.size = handle, size

    def read(self, offset: int, count: int) -> bytes:
        if offset >= self.size or count <= 0:
            return b""
        self.handle.seek(offset)
        return self.handle.read(min(count, self.size - offset))


def _probe(handle, file_size: int, name: str) -> ImageInfo:
    head = _Head(handle, file_size)
    try:
        start = head.read(0, 16)
        kind = _sniff(start)
        if kind is None:
            expected = READ_EXTENSIONS.get(Path(name).suffix.lower(), "image")
            raise InputError(f"{name} is not a valid {expected} file: its content is not a PNG, JPEG, TIFF, "
                             f"OpenEXR or Radiance HDR image (the file is corrupt or has the wrong extension)")
        width, height, sample_bytes, decoded = _HEADER_PROBE[kind](head, name)
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if width <= 0 or height <= 0:
        raise InputError(f"{name} has zero width or height ({width} x {height} pixels)")
    # A genuine file holds at most its raw samples twice over (no compression
    # at all, with every format's framing), plus metadata (EXIF, ICC, text).
    limit = 2 * width * height * sample_bytes + 2 * height * 8 + METADATA_BYTES
    return ImageInfo(kind=kind, width=width, height=height, file_size=file_size,
                     max_file_size=limit, decoded_bytes=decoded)


def _probe_png(head: _Head, name: str) -> tuple[int, int, int, int]:
    data = head.read(0, 33)
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise _corrupt(name, "the PNG header chunk IHDR is missing")
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(colour)
    if channels is None or depth not in (1, 2, 4, 8, 16):
        raise _corrupt(name, f"the PNG header has colour type {colour} with bit depth {depth}")
    return width, height, max(1, channels * depth // 8) + 1, 16


def _probe_jpeg(head: _Head, name: str) -> tuple[int, int, int, int]:
    pos = 2
    while True:
        chunk = head.read(pos, 2)
        while len(chunk) == 2 and chunk[0] == 0xFF and chunk[1] == 0xFF:   # fill bytes
            pos += 1
            chunk = head.read(pos, 2)
        if len(chunk) < 2:
            raise _corrupt(name, "the JPEG data ends before its frame header")
        if chunk[0] != 0xFF:
            raise _corrupt(name, f"no JPEG marker at byte {pos}")
        marker = chunk[1]
        pos += 2
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:
            continue
        if marker in (0xD9, 0xDA):
            raise _corrupt(name, "the JPEG file has no frame header")
        seg = head.read(pos, 8)
        if len(seg) < 2:
            raise _corrupt(name, "the JPEG data ends inside a segment header")
        seglen = struct.unpack(">H", seg[:2])[0]
        if seglen < 2 or pos + seglen > head.size:
            raise _corrupt(name, "a JPEG segment runs past the end of the file")
        if marker in _JPEG_SOF:
            if seglen < 8 or len(seg) < 8:
                raise _corrupt(name, "the JPEG frame header is too short")
            precision = seg[2]
            height, width = struct.unpack(">HH", seg[3:7])
            components = max(1, seg[7])
            return width, height, components * (2 if precision > 8 else 1) * 2, 16
        pos += seglen


def _probe_tiff(head: _Head, name: str) -> tuple[int, int, int, int]:
    """Size and sample bytes from the first image directory (classic or
    BigTIFF); refuses a file whose strips or tiles run past its end (a
    truncated file)."""
    start = head.read(0, 16)
    order = "<" if start[:2] == b"II" else ">"
    if len(start) < 8:
        raise _corrupt(name, "the TIFF header is incomplete")
    big = struct.unpack(order + "H", start[2:4])[0] == 43
    if big:
        if len(start) < 16:
            raise _corrupt(name, "the BigTIFF header is incomplete")
        ifd = struct.unpack(order + "Q", start[8:16])[0]
        count_fmt, count_size, entry_size, value_size, offset_fmt = "Q", 8, 20, 8, "Q"
    else:
        ifd = struct.unpack(order + "I", start[4:8])[0]
        count_fmt, count_size, entry_size, value_size, offset_fmt = "H", 2, 12, 4, "I"
    raw = head.read(ifd, count_size)
    if len(raw) < count_size:
        raise _corrupt(name, "the TIFF image directory lies past the end of the file")
    count = struct.unpack(order + count_fmt, raw)[0]
    if count > 4096:
        raise _corrupt(name, f"the TIFF image directory claims {count} entries")
    entries = head.read(ifd + count_size, entry_size * count)
    if len(entries) < entry_size * count:
        raise _corrupt(name, "the TIFF image directory runs past the end of the file")
    scalar = {3: ("H", 2), 4: ("I", 4), 16: ("Q", 8)}
    values: dict[int, list[int]] = {}
    for k in range(count):
        entry = entries[entry_size * k:entry_size * (k + 1)]
        tag, typ = struct.unpack(order + "HH", entry[:4])
        if tag not in (256, 257, 258, 273, 277, 279, 324, 325) or typ not in scalar:
            continue
        fmt, size = scalar[typ]
        n = struct.unpack(order + offset_fmt, entry[4:4 + value_size])[0]
        if n < 1 or n > 1 << 24:
            raise _corrupt(name, f"the TIFF tag {tag} has {n} values")
        blob = entry[4 + value_size:4 + 2 * value_size]
        if n * size > value_size:      # stored elsewhere
            where = struct.unpack(order + offset_fmt, blob)[0]
            blob = head.read(where, n * size)
            if len(blob) < n * size:
                raise _corrupt(name, f"the values of TIFF tag {tag} lie past the end of the file")
        values[tag] = list(struct.unpack(order + fmt * n, blob[:n * size]))
    if 256 not in values or 257 not in values:
        raise _corrupt(name, "the TIFF image directory has no image width or length")
    for offsets_tag, counts_tag in ((273, 279), (324, 325)):
        offsets, counts = values.get(offsets_tag), values.get(counts_tag)
        if offsets and counts:
            end = max(o + c for o, c in zip(offsets, counts))
            if end > head.size:
                raise _corrupt(name, f"the TIFF image data runs to byte {end:,}, past the end of the file "
                                     f"({head.size:,} bytes)")
    samples = max(1, values.get(277, [1])[0])
    bits = max(1, values.get(258, [8])[0])
    return values[256][0], values[257][0], max(1, samples * -(-bits // 8)), 16


def _probe_hdr(head: _Head, name: str) -> tuple[int, int, int, int]:
    width, height = _hdr_size(head.read(0, 65536 + 64), name)
    return width, height, 5, 16


def _probe_exr(head: _Head, name: str) -> tuple[int, int, int, int]:
    """The data window and channel list of the first part, parsed from the
    attribute list (OpenEXR file layout), reading only the header."""
    version = head.read(4, 4)
    if len(version) < 4:
        raise _corrupt(name, "the OpenEXR header is incomplete")
    flags = struct.unpack("<I", version)[0]
    if flags & 0xFF != 2:
        raise _corrupt(name, f"OpenEXR version {flags & 0xFF} is not supported")
    pos, window, sample_bytes = 8, None, None
    for _ in range(10000):
        block = head.read(pos, 1024)
        if not block:
            raise _corrupt(name, "the OpenEXR header ends early")
        if block[0] == 0:
            break
        end_name = block.find(b"\0")
        end_type = block.find(b"\0", end_name + 1)
        if end_name < 0 or end_type < 0 or end_type + 5 > len(block):
            raise _corrupt(name, "an OpenEXR header attribute is malformed")
        attr, typ = block[:end_name], block[end_name + 1:end_type]
        size = struct.unpack("<i", block[end_type + 1:end_type + 5])[0]
        value_at = pos + end_type + 5
        if size < 0 or value_at + size > head.size:
            raise _corrupt(name, f"the OpenEXR header attribute {attr.decode('latin-1')!r} runs past the end")
        if attr == b"dataWindow" and typ == b"box2i" and size == 16:
            window = struct.unpack("<4i", head.read(value_at, 16))
        elif attr == b"channels" and typ == b"chlist":
            if size > 1 << 20:
                raise _corrupt(name, "the OpenEXR channel list is too long")
            sample_bytes = _exr_channel_bytes(head.read(value_at, size), name)
        pos = value_at + size
    else:
        raise _corrupt(name, "the OpenEXR header has too many attributes")
    if window is None or sample_bytes is None:
        raise _corrupt(name, "the OpenEXR header has no data window or channel list")
    xmin, ymin, xmax, ymax = window
    width, height = xmax - xmin + 1, ymax - ymin + 1
    # Tiled files with mip or rip maps hold up to four times the pixels.
    stored = sample_bytes * (4 if flags & 0x200 else 1)
    return width, height, max(1, stored), max(1, sample_bytes)


def _exr_channel_bytes(blob: bytes, name: str) -> int:
    """Bytes per pixel of all channels of an OpenEXR ``chlist`` value."""
    total, pos = 0, 0
    while pos < len(blob) and blob[pos] != 0:
        end = blob.find(b"\0", pos)
        if end < 0 or end + 17 > len(blob):
            raise _corrupt(name, "the OpenEXR channel list is malformed")
        pixel_type = struct.unpack("<i", blob[end + 1:end + 5])[0]
        total += 2 if pixel_type == 1 else 4
        pos = end + 17
    return total


_HEADER_PROBE = {"png": _probe_png, "jpeg": _probe_jpeg, "tiff": _probe_tiff, "hdr": _probe_hdr,
                 "exr": _probe_exr}
_FORMAT_NAMES = {"png": "PNG", "jpeg": "JPEG", "tiff": "TIFF", "exr": "OpenEXR", "hdr": "Radiance HDR"}


def _sniff(data: bytes) -> str | None:
    """Format of ``data`` from its signature bytes."""
    if data.startswith(_PNG_MAGIC):
        return "png"
    if data.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if data[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if data.startswith(_EXR_MAGIC):
        return "exr"
    if data.startswith(b"#?"):
        return "hdr"
    return None


def _corrupt(name: str, why: str) -> InputError:
    return InputError(f"{name} is truncated or corrupt ({why})")


def _png_size(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) from IHDR; also walks the chunks to IEND so a
    truncated file is refused before decoding."""
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise _corrupt(name, "the PNG header chunk IHDR is missing")
    width, height = struct.unpack(">II", data[16:24])
    pos = 8
    while True:
        if pos + 12 > len(data):
            raise _corrupt(name, "the PNG data ends before the IEND chunk")
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        pos += 12 + length
        if pos > len(data):
            raise _corrupt(name, f"the PNG chunk {ctype.decode('latin-1')!r} runs past the end of the file")
        if ctype == b"IEND":
            return width, height


def _jpeg_size(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) from the start-of-frame segment; refuses a file whose
    marker structure is broken or that has no end-of-image marker after the
    scan data (a truncated file)."""
    n = len(data)
    pos = 2
    size = None
    while True:
        if pos >= n:
            raise _corrupt(name, "the JPEG data ends before the image data")
        if data[pos] != 0xFF:
            raise _corrupt(name, f"no JPEG marker at byte {pos}")
        while pos < n and data[pos] == 0xFF:
            pos += 1
        if pos >= n:
            raise _corrupt(name, "the JPEG data ends inside a marker")
        marker = data[pos]
        pos += 1
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:
            continue
        if marker == 0xD9:
            raise _corrupt(name, "the JPEG file ends before its image data")
        if pos + 2 > n:
            raise _corrupt(name, "the JPEG data ends inside a segment header")
        seglen = struct.unpack(">H", data[pos:pos + 2])[0]
        if seglen < 2 or pos + seglen > n:
            raise _corrupt(name, "a JPEG segment runs past the end of the file")
        if marker in _JPEG_SOF and size is None:
            if seglen < 8:
                raise _corrupt(name, "the JPEG frame header is too short")
            height, width = struct.unpack(">HH", data[pos + 3:pos + 7])
            size = (width, height)
        if marker == 0xDA:
            if size is None:
                raise _corrupt(name, "the JPEG file has no frame header")
            # 0xFF is byte-stuffed inside scan data, so FF D9 there is the EOI marker.
            if data.rfind(b"\xff\xd9") < pos + seglen:
                raise _corrupt(name, "the JPEG image data has no end marker")
            return size
        pos += seglen


def _tiff_size(data: bytes, name: str) -> tuple[int, int] | None:
    """(width, height) from the first image directory of a classic TIFF;
    None for BigTIFF (checked after decoding)."""
    order = "<" if data[:2] == b"II" else ">"
    if len(data) < 8:
        raise _corrupt(name, "the TIFF header is incomplete")
    if struct.unpack(order + "H", data[2:4])[0] == 43:
        return None
    ifd = struct.unpack(order + "I", data[4:8])[0]
    if ifd + 2 > len(data):
        raise _corrupt(name, "the TIFF image directory lies past the end of the file")
    count = struct.unpack(order + "H", data[ifd:ifd + 2])[0]
    if ifd + 2 + 12 * count > len(data):
        raise _corrupt(name, "the TIFF image directory runs past the end of the file")
    dims: dict[int, int] = {}
    for k in range(count):
        entry = ifd + 2 + 12 * k
        tag, typ = struct.unpack(order + "HH", data[entry:entry + 4])
        if tag in (256, 257):
            if typ == 3:
                dims[tag] = struct.unpack(order + "H", data[entry + 8:entry + 10])[0]
            elif typ == 4:
                dims[tag] = struct.unpack(order + "I", data[entry + 8:entry + 12])[0]
    if 256 not in dims or 257 not in dims:
        raise _corrupt(name, "the TIFF image directory has no image width or length")
    return dims[256], dims[257]


def _hdr_size(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) from the resolution line after the blank line that
    ends a Radiance header."""
    end = data.find(b"\n\n", 0, 65536)
    match = _HDR_RESOLUTION.match(data, end + 2) if end >= 0 else None
    if match is None:
        raise _corrupt(name, "no Radiance HDR resolution line")
    first, second = (match.group(2), int(match.group(3))), (match.group(5), int(match.group(6)))
    dims = dict([first, second])
    if set(dims) != {b"X", b"Y"}:
        raise _corrupt(name, "the Radiance HDR resolution line is malformed")
    return dims[b"X"], dims[b"Y"]


def _exr_size(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) of the data window of the first part."""
    header = exr_header(data, name)
    lo, hi = header["dataWindow"]
    return int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1


_HEADER_SIZE = {"png": _png_size, "jpeg": _jpeg_size, "tiff": _tiff_size, "hdr": _hdr_size, "exr": _exr_size}


def exr_header(data: bytes, name: str) -> dict:
    """Header of the first part of an EXR file held in ``data``.

    Parameters
    ----------
    data : bytes
        The whole file.
    name : str
        File name for messages.

    Returns
    -------
    dict
        OpenEXR's header dictionary (``channels``, ``dataWindow``, ...).

    Raises
    ------
    InputError
        The bytes are not a readable OpenEXR file.
    """
    try:
        exr = OpenEXR.File(io.BytesIO(data), header_only=True)
        if not exr.parts:
            raise ValueError("no readable part")
        return exr.header(0)
    except Exception as exc:  # OpenEXR raises RuntimeError, ValueError, ...
        raise _corrupt(name, f"OpenEXR cannot read its header: {exc}") from None


def read_exr_channels(data: bytes, name: str) -> tuple[dict, dict[str, np.ndarray], int]:
    """Header and channels of the first part of an EXR file held in ``data``.

    Returns
    -------
    header : dict
        OpenEXR's header dictionary.
    channels : dict of str to np.ndarray
        Each channel as stored, (H, W) float16, float32 or uint32.
    part_count : int
        Number of parts in the file (only the first is read).

    Raises
    ------
    InputError
        The file is truncated or corrupt, or has subsampled channels.
    """
    try:
        exr = OpenEXR.File(io.BytesIO(data), separate_channels=True)
        if not exr.parts:
            raise ValueError("no readable part")
        header = exr.header(0)
        channels = exr.channels(0)
        part_count = len(exr.parts)
    except Exception as exc:
        raise _corrupt(name, f"OpenEXR cannot read its pixels: {exc}") from None
    out = {}
    for cname, channel in channels.items():
        if channel.pixels is None:
            raise _corrupt(name, f"the pixels of channel {cname!r} could not be read")
        if channel.xSampling != 1 or channel.ySampling != 1:
            raise InputError(f"{name} has a subsampled channel {cname!r}, which is not supported")
        out[cname] = channel.pixels
    return header, out, part_count


def _check_size(name: str, width: int, height: int, max_pixels: int, downscale: bool) -> None:
    if width <= 0 or height <= 0:
        raise InputError(f"{name} has zero width or height ({width} x {height} pixels)")
    if width * height > max_pixels and not downscale:
        raise InputError(f"{name} is {width} x {height} = {width * height:,} pixels, more than the limit of "
                         f"{max_pixels:,} pixels; it was not loaded (enable downscaling to load it reduced)")


def _check_finite(name: str, rgb: np.ndarray, alpha: np.ndarray | None) -> None:
    bad = ~np.isfinite(rgb).all(axis=-1)
    if alpha is not None:
        bad |= ~np.isfinite(alpha)
    count = int(np.count_nonzero(bad))
    if count:
        raise InputError(f"{name} has {count:,} pixels with NaN or infinite values; it was not loaded")


@lru_cache(maxsize=2)
def _srgb_lut(bits: int) -> np.ndarray:
    top = (1 << bits) - 1
    return srgb_to_linear(np.arange(top + 1, dtype=np.float64) / top)


def _to_linear(samples: np.ndarray, name: str) -> tuple[np.ndarray, int]:
    """Colour samples as linear float32 and the source bit depth."""
    if samples.dtype == np.uint8:
        return _srgb_lut(8)[samples], 8
    if samples.dtype == np.uint16:
        return _srgb_lut(16)[samples], 16
    if samples.dtype in (np.float32, np.float64):
        return samples.astype(np.float32), 32
    raise InputError(f"{name} has {samples.dtype} samples, which are not supported")


def _to_unit(samples: np.ndarray) -> np.ndarray:
    """Alpha samples rescaled to [0, 1] (no transfer curve)."""
    if samples.dtype == np.uint8:
        return samples.astype(np.float32) / np.float32(255)
    if samples.dtype == np.uint16:
        return samples.astype(np.float32) / np.float32(65535)
    return samples.astype(np.float32)


_QUIET_LOCK = threading.Lock()
_quiet_state = {"depth": 0, "level": None}


@contextlib.contextmanager
def _quiet_opencv():
    """OpenCV's log silenced for the block (where this build allows it);
    safe when several threads decode at once."""
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    if log is None or not hasattr(log, "setLogLevel"):
        yield
        return
    with _QUIET_LOCK:
        if _quiet_state["depth"] == 0:
            _quiet_state["level"] = log.getLogLevel()
            log.setLogLevel(log.LOG_LEVEL_SILENT)
        _quiet_state["depth"] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _quiet_state["depth"] -= 1
            if _quiet_state["depth"] == 0:
                log.setLogLevel(_quiet_state["level"])


def _decode_cv2(data: bytes, kind: str, name: str) -> tuple[np.ndarray, np.ndarray | None, int]:
    # JPEG is read as colour so that OpenCV applies the EXIF orientation
    # (IMREAD_UNCHANGED skips it); greyscale and CMYK JPEGs become BGR.
    flags = cv2.IMREAD_COLOR if kind == "jpeg" else cv2.IMREAD_UNCHANGED
    try:
        with _quiet_opencv():   # its decoders log to stderr; the InputError says it once
            arr = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as exc:
        raise _corrupt(name, f"OpenCV cannot decode it: {str(exc).strip().splitlines()[-1]}") from None
    if arr is None or arr.size == 0:
        raise _corrupt(name, "OpenCV cannot decode it")
    if arr.ndim == 2:
        arr = arr[:, :, None]
    channels = arr.shape[2]
    alpha = None
    if channels == 1:
        colour = np.repeat(arr, 3, axis=2)
    elif channels == 2:
        colour, alpha = np.repeat(arr[:, :, :1], 3, axis=2), arr[:, :, 1]
    elif channels == 3:
        colour = arr[:, :, ::-1]
    elif channels == 4:
        colour, alpha = arr[:, :, 2::-1], arr[:, :, 3]
    else:
        raise InputError(f"{name} has {channels} channels; only grey, grey+alpha, RGB and RGBA are supported")
    rgb, bits = _to_linear(np.ascontiguousarray(colour), name)
    return rgb, (None if alpha is None else _to_unit(alpha)), bits


def _decode_exr(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray | None, int]:
    _, channels, _ = read_exr_channels(data, name)
    names = set(channels)
    if {"R", "G", "B"} <= names:
        prefix, colour_names = "", ["R", "G", "B"]
    elif "Y" in names:
        if {"RY", "BY"} & names:
            raise InputError(f"{name} stores luminance/chroma (Y, RY, BY) channels, which are not supported")
        prefix, colour_names = "", ["Y", "Y", "Y"]
    else:
        prefix = next((c[:-1] for c in sorted(names)
                       if c.endswith(".R") and {c[:-1] + "G", c[:-1] + "B"} <= names), None)
        if prefix is None:
            listed = ", ".join(sorted(names)[:12]) + (" ..." if len(names) > 12 else "")
            raise InputError(f"{name} has no RGB or Y channels to show as an image (channels: {listed})")
        colour_names = ["R", "G", "B"]
    used = [prefix + c for c in colour_names]
    rgb = np.stack([channels[c].astype(np.float32) for c in used], axis=-1)
    alpha = channels.get(prefix + "A")
    if alpha is not None:
        used.append(prefix + "A")
        alpha = alpha.astype(np.float32)
    bits = 16 if all(channels[c].dtype == np.float16 for c in used) else 32
    return rgb, alpha, bits


def _downscale(rgb: np.ndarray, alpha: np.ndarray | None, max_pixels: int,
               premultiplied: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Area-average to the largest size of the same aspect ratio that has at
    most ``max_pixels`` pixels."""
    height, width = rgb.shape[:2]
    scale = math.sqrt(max_pixels / (height * width))
    new_h = max(1, int(height * scale))
    new_w = max(1, min(int(width * scale), max_pixels // new_h))
    size = (new_w, new_h)
    if alpha is None:
        return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), None
    small_alpha = cv2.resize(alpha, size, interpolation=cv2.INTER_AREA)
    if premultiplied:
        return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), small_alpha
    # Straight colour is averaged premultiplied, so fully transparent pixels
    # do not bleed their (meaningless) colour into the edges.
    small = cv2.resize(rgb * alpha[:, :, None], size, interpolation=cv2.INTER_AREA)
    covered = small_alpha > 0
    small[covered] /= small_alpha[covered][:, None]
    small[~covered] = 0.0
    return small, small_alpha


# --------------------------------------------------------------------------- writing

def write_image(path: str | os.PathLike, rgb: np.ndarray, alpha: np.ndarray | None = None, *,
                bit_depth: int | None = None) -> None:
    """Write a linear-light image atomically (temporary name, then rename).

    - ``.png``: 8 (default) or 16 bit, sRGB-encoded, clipped to [0, 1].
    - ``.jpg`` / ``.jpeg``: 8 bit, sRGB-encoded, clipped, quality 95, 4:4:4
      chroma; no alpha.
    - ``.tif`` / ``.tiff``: 16 (default) or 8 bit, sRGB-encoded, clipped.
    - ``.exr``: linear, float32 (``bit_depth=32``, default) or half (16),
      channels ``R G B`` (``Y`` for greyscale) and ``A``, ZIP compression.
      Colour is written as given (EXR's convention is premultiplied colour).
    - ``.hdr``: Radiance RGBE, linear; negative values become 0; no alpha.

    Parameters
    ----------
    path : str or PathLike
        Destination; its folder must exist.  The extension picks the format.
    rgb : np.ndarray, (H, W, 3), (H, W, 1) or (H, W), float
        Linear-light colour; one channel is written as a greyscale image.
    alpha : np.ndarray, (H, W) or (H, W, 1), float in [0, 1], optional
        Coverage, written without a transfer curve.
    bit_depth : int, optional
        Bits per sample, one of :data:`WRITE_BIT_DEPTHS` for the extension;
        None picks the format's default.

    Raises
    ------
    InputError
        Unknown extension, missing folder, unsupported bit depth, alpha for a
        format without alpha, wrong shapes, NaN or infinite values, values
        over the half-float range for a half EXR, or the write failed.  The
        message names the file; a failed write leaves no file under ``path``
        and an existing file there untouched.
    """
    name = os.fspath(path)
    p = Path(name)
    ext = p.suffix.lower()
    if ext not in WRITE_BIT_DEPTHS:
        known = ", ".join(sorted(WRITE_BIT_DEPTHS))
        raise InputError(f"cannot write {name}: unsupported extension '{p.suffix}' (supported: {known})")
    check_output_path(p, name)
    depths = WRITE_BIT_DEPTHS[ext]
    depth = depths[0] if bit_depth is None else bit_depth
    if depth not in depths:
        raise InputError(f"cannot write {name}: {ext} files can be written with bit depth "
                         f"{' or '.join(map(str, depths))}, not {bit_depth}")
    colour, alpha = _check_pixels(name, rgb, alpha)
    if alpha is not None and ext in (".jpg", ".jpeg", ".hdr"):
        raise InputError(f"cannot write {name}: {READ_EXTENSIONS[ext]} files have no alpha channel "
                         f"(write PNG, TIFF or EXR to keep it)")
    try:
        with atomic_path(p) as tmp:
            if ext == ".exr":
                _write_exr(tmp, colour, alpha, depth, name)
            else:
                tmp.write_bytes(_encode_cv2(ext, colour, alpha, depth, name))
    except InputError:
        raise
    except Exception as exc:  # OSError, cv2.error, OpenEXR's RuntimeError
        raise InputError(f"could not write {name}: {exc}") from None


def check_output_path(p: Path, name: str) -> None:
    """Refuse an output path whose folder is missing or that is a folder.

    Parameters
    ----------
    p : Path
        The output path.
    name : str
        How to name it in the message.

    Raises
    ------
    InputError
        Naming ``name``.
    """
    folder = p.parent
    if not folder.is_dir():
        raise InputError(f"cannot write {name}: the folder {folder} does not exist")
    if p.is_dir():
        raise InputError(f"cannot write {name}: it is a folder")


def _check_pixels(name: str, rgb, alpha) -> tuple[np.ndarray, np.ndarray | None]:
    """(H, W, C) float32 colour with C in (1, 3) and (H, W) float32 alpha."""
    rgb = np.asarray(rgb)
    if not np.issubdtype(rgb.dtype, np.floating):
        raise InputError(f"cannot write {name}: colour must be linear float values, not {rgb.dtype}")
    if rgb.ndim == 2:
        rgb = rgb[:, :, None]
    if rgb.ndim != 3 or rgb.shape[2] not in (1, 3) or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise InputError(f"cannot write {name}: colour has shape {rgb.shape}, expected (H, W, 3) or (H, W)")
    rgb = rgb.astype(np.float32)
    count = int(np.count_nonzero(~np.isfinite(rgb)))
    if alpha is not None:
        alpha = np.asarray(alpha)
        if not np.issubdtype(alpha.dtype, np.floating):
            raise InputError(f"cannot write {name}: alpha must be float values in [0, 1], not {alpha.dtype}")
        if alpha.ndim == 3 and alpha.shape[2] == 1:
            alpha = alpha[:, :, 0]
        if alpha.shape != rgb.shape[:2]:
            raise InputError(f"cannot write {name}: alpha has shape {alpha.shape}, colour {rgb.shape}")
        alpha = alpha.astype(np.float32)
        count += int(np.count_nonzero(~np.isfinite(alpha)))
    if count:
        raise InputError(f"cannot write {name}: the image has {count:,} NaN or infinite values")
    return rgb, alpha


def _quantise(unit: np.ndarray, depth: int) -> np.ndarray:
    top = (1 << depth) - 1
    return np.rint(np.clip(unit, 0.0, 1.0) * top).astype(np.uint8 if depth == 8 else np.uint16)


def _encode_cv2(ext: str, colour: np.ndarray, alpha: np.ndarray | None, depth: int, name: str) -> bytes:
    if ext == ".hdr":
        img = np.repeat(colour, 3, axis=2) if colour.shape[2] == 1 else colour
        img = np.ascontiguousarray(np.maximum(img, 0.0)[:, :, ::-1])
        params: list[int] = []
    else:
        q = _quantise(linear_to_srgb(colour), depth)
        if alpha is not None:
            bgr = np.repeat(q, 3, axis=2) if q.shape[2] == 1 else q[:, :, ::-1]
            img = np.dstack([bgr, _quantise(alpha, depth)])
        else:
            img = q[:, :, 0] if q.shape[2] == 1 else np.ascontiguousarray(q[:, :, ::-1])
        # Full-resolution chroma (4:4:4): a composite's colour edges survive.
        params = ([cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY,
                   cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
                  if ext in (".jpg", ".jpeg") else [])
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise InputError(f"could not write {name}: OpenCV could not encode the image")
    return buf.tobytes()


#: Primaries and white point of the working space (linear Rec. 709 / sRGB, D65) as the EXR
#: ``chromaticities`` attribute: red x, y, green x, y, blue x, y, white x, y.
REC709_CHROMATICITIES = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)


def _write_exr(tmp: Path, colour: np.ndarray, alpha: np.ndarray | None, depth: int, name: str) -> None:
    dtype = np.float16 if depth == 16 else np.float32
    planes = {"Y": colour[:, :, 0]} if colour.shape[2] == 1 else {c: colour[:, :, k] for k, c in enumerate("RGB")}
    if alpha is not None:
        planes["A"] = alpha
    if dtype == np.float16:
        peak = max(float(np.abs(v).max()) for v in planes.values())
        if peak > HALF_MAX:
            raise InputError(f"cannot write {name} as half float: it has values up to {peak:g}, "
                             f"over the half-float limit {HALF_MAX:g}")
    channels = {c: np.ascontiguousarray(v, dtype=dtype) for c, v in planes.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "chromaticities": REC709_CHROMATICITIES}
    OpenEXR.File(header, channels).write(str(tmp))


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear colour as 8-bit sRGB for display.

    Parameters
    ----------
    rgb : np.ndarray, (H, W, 3) float (any shape works)
        Linear light; clipped to [0, 1] after encoding, NaN and negative
        values show as 0.

    Returns
    -------
    np.ndarray, same shape, uint8
    """
    return _quantise(linear_to_srgb(rgb), 8)

"""What an image file is, from its header alone (:func:`probe_image`): format,
dimensions, channels and the memory decoding it would take, checked before a byte of
pixels is decoded; and the OpenEXR header and channel readers (:mod:`renderer.image_io`
re-exports these names).

Size: one header probe per format (PNG, JPEG, TIFF, HEIF, HDR, OpenEXR), each short, that share the limits.
"""

import io
import os
import re
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import OpenEXR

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
                   ".heic": "HEIF", ".heif": "HEIF", ".hif": "HEIF", ".exr": "OpenEXR", ".hdr": "Radiance HDR"}
#: Major brands (the ``ftyp`` box) of HEIF still images and sequences, ISO/IEC 23008-12
#: (HEVC-coded; AV1-coded AVIF is not among them: this pillow-heif build has no AV1 decoder).
HEIF_BRANDS = frozenset({b"heic", b"heix", b"heim", b"heis", b"hevc", b"hevx", b"hevm", b"hevs",
                         b"mif1", b"msf1"})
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

def _open_image_file(name: str):
    p = Path(name)
    if p.suffix.lower() not in READ_EXTENSIONS and p.exists() and not p.is_dir():
        known = ", ".join(sorted(READ_EXTENSIONS))
        raise InputError(f"{name} has an unsupported extension '{p.suffix}' (supported: {known})")
    return open_user_file(name, "an image file")


@dataclass
class ImageInfo:
    """What the header of an image file says, read without decoding it.

    Attributes
    ----------
    kind : str
        ``png``, ``jpeg``, ``tiff``, ``heif``, ``exr`` or ``hdr``.
    width, height : int
        Pixels (the data window for OpenEXR; as stored, before any EXIF
        rotation, for JPEG; for HEIF the largest image extent, ``ispe``,
        before the crop and rotation the file asks for).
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
                             f"HEIF, OpenEXR or Radiance HDR image (the file is corrupt or has the wrong extension)")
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


def _probe_heif(head: _Head, name: str) -> tuple[int, int, int, int]:
    """The largest image extent (``ispe``) in the ``meta`` box of a HEIF file
    (ISO base media file format boxes); refuses a file whose top-level boxes
    run past its end (a truncated file) or that has no ``meta`` box."""
    pos, meta = 0, None
    for _ in range(4096):
        if pos >= head.size:
            break
        box = head.read(pos, 16)
        if len(box) < 8:
            raise _corrupt(name, f"a HEIF box header at byte {pos:,} is incomplete")
        size, kind = struct.unpack(">I4s", box[:8])
        start = 8
        if size == 1:
            if len(box) < 16:
                raise _corrupt(name, f"a HEIF box header at byte {pos:,} is incomplete")
            size, start = struct.unpack(">Q", box[8:16])[0], 16
        elif size == 0:                      # to the end of the file
            size = head.size - pos
        if size < start or pos + size > head.size:
            raise _corrupt(name, f"the HEIF box {kind.decode('latin-1')!r} runs past the end of the file "
                                 f"({head.size:,} bytes)")
        if kind == b"meta" and meta is None:
            if size > METADATA_BYTES:
                raise _corrupt(name, f"its HEIF meta box is {size:,} bytes")
            meta = head.read(pos + start, size - start)
        pos += size
    else:
        raise _corrupt(name, "the HEIF file has too many boxes")
    if meta is None:
        raise _corrupt(name, "the HEIF file has no meta box")
    extents = list(_heif_extents(meta[4:], name))        # meta is a full box: version and flags first
    if not extents:
        raise _corrupt(name, "the HEIF file gives no image size (no ispe property)")
    width, height = max(extents, key=lambda e: e[0] * e[1])
    # decoded to 8-bit RGB(A), up to 16-bit samples coded
    return width, height, 8, 16


def _heif_extents(blob: bytes, name: str, depth: int = 0):
    """Every ``ispe`` (width, height) under the boxes in ``blob`` (``iprp``, ``ipco``)."""
    pos = 0
    while pos + 8 <= len(blob):
        size, kind = struct.unpack(">I4s", blob[pos:pos + 8])
        if size < 8 or pos + size > len(blob):
            raise _corrupt(name, f"the HEIF box {kind.decode('latin-1')!r} in its meta box is malformed")
        if kind == b"ispe" and size >= 20:
            yield struct.unpack(">II", blob[pos + 12:pos + 20])
        elif kind in (b"iprp", b"ipco") and depth < 4:
            yield from _heif_extents(blob[pos + 8:pos + size], name, depth + 1)
        pos += size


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


_HEADER_PROBE = {"png": _probe_png, "jpeg": _probe_jpeg, "tiff": _probe_tiff, "heif": _probe_heif,
                 "hdr": _probe_hdr, "exr": _probe_exr}
_FORMAT_NAMES = {"png": "PNG", "jpeg": "JPEG", "tiff": "TIFF", "heif": "HEIF", "exr": "OpenEXR",
                 "hdr": "Radiance HDR"}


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
    if data[4:8] == b"ftyp" and data[8:12] in HEIF_BRANDS:
        return "heif"
    return None


def is_heif(path: str | os.PathLike) -> bool:
    """True when the file's first bytes are a HEIF ``ftyp`` box (:data:`HEIF_BRANDS`); False
    for any other content or a file that cannot be read."""
    try:
        with open(path, "rb") as f:
            return _sniff(f.read(16)) == "heif"
    except OSError:
        return False


@lru_cache(maxsize=None)
def register_heif_opener() -> None:
    """Let Pillow open HEIF files (pillow-heif's plugin, registered once per process).

    pillow-heif decodes with libheif, which applies the file's crop and its
    ``irot`` / ``imir`` transforms (the orientation); the plugin then sets the
    EXIF orientation it hands to Pillow to 1 (the original is in
    ``info["original_orientation"]``), so an ``ImageOps.exif_transpose``
    afterwards does not turn the picture twice.
    """
    import pillow_heif
    pillow_heif.register_heif_opener()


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


_HEADER_SIZE = {"png": _png_size, "jpeg": _jpeg_size, "tiff": _tiff_size, "hdr": _hdr_size, "exr": _exr_size,
                "heif": lambda data, name: None}     # _probe_heif walked the boxes; libheif checks the rest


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

"""Reading and writing single images (photos, backgrounds, panoramas, results).

In memory an image is linear-light float32 (SPEC section 1): 8/16-bit files
(PNG, JPEG, TIFF, HEIF) are decoded from sRGB, OpenEXR, Radiance HDR and float TIFF
are taken as linear.  Every failure a user's file can cause is an
:class:`~renderer.errors.InputError` with one message naming the file; no
OpenCV or OpenEXR exception reaches the caller.  Colour profiles (ICC) are
ignored: 8/16-bit files are taken to be sRGB (Load Image's ``colourspace``
says otherwise, :mod:`renderer.colour_management`).

This module decodes; the header probes that run first are
:mod:`renderer.image_probe`, the writers :mod:`renderer.image_write`.  Their
names are importable from here.
"""
from __future__ import annotations

import contextlib
import io
import math
import os
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

import cv2  # renderer/__init__ has enabled OpenCV's EXR codec before this import

from .colour import srgb_to_linear
from .errors import InputError

# The formats and limits (image_probe.py), importable from here as before.
from .image_probe import (DEFAULT_MAX_PIXELS, DOWNSCALE_MAX_PIXELS, EXR_BYTES_PER_PIXEL, HALF_MAX,  # noqa: F401
                          JPEG_QUALITY, METADATA_BYTES, READ_EXTENSIONS, WRITE_BIT_DEPTHS, _EXR_MAGIC,
                          _HDR_RESOLUTION, _JPEG_SOF, _PNG_MAGIC, _open_image_file)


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
    """Read a PNG, JPEG, TIFF, HEIF, OpenEXR or Radiance HDR file as linear float32.

    The format is taken from the file's content (a JPEG named ``.png`` reads
    as JPEG); the extension must be one of :data:`READ_EXTENSIONS`.

    - PNG, TIFF (8/16-bit): sRGB-decoded; greyscale is expanded to three
      channels; an alpha channel is returned separately and only rescaled to
      [0, 1].  Float TIFF is taken as linear.
    - JPEG: sRGB-decoded, EXIF orientation applied (the image is returned
      upright), greyscale expanded.  PNG (its eXIf chunk) and TIFF: EXIF
      orientation applied too.
    - HEIF (``.heic``, ``.heif``, ``.hif``; HEVC-coded, decoded by libheif
      through pillow-heif): the primary image, cropped and turned upright
      by the file's own transforms (``clap``, ``irot``, ``imir``, which is
      how HEIF stores the orientation; its EXIF orientation is not applied
      again), decoded to 8 bits per sample (a 10- or 12-bit file is
      reduced) and sRGB-decoded; alpha as for PNG.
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
        elif kind == "heif":
            rgb, alpha, bits = _decode_heif(data, name)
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


#: The EXIF orientations (tag 0x0112) as the operations that make an (H, W, C) array upright.
_ORIENTATIONS = {1: lambda a: a, 2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
                 5: lambda a: a.transpose(1, 0, 2), 6: lambda a: np.rot90(a, -1),
                 7: lambda a: np.rot90(a, -1)[::-1], 8: lambda a: np.rot90(a, 1)}


def _exif_orientation(data: bytes) -> int:
    """The EXIF orientation of a PNG file (its eXIf chunk), read with Pillow; 1 (upright)
    when there is none or Pillow cannot read the file's tags."""
    try:
        from PIL import Image
        with Image.open(io.BytesIO(data)) as im:
            value = int(im.getexif().get(0x0112, 1))
    except Exception:  # noqa: BLE001  (an unreadable tag block leaves the image as stored)
        return 1
    return value if value in _ORIENTATIONS else 1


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
    if kind == "png":     # OpenCV turns JPEGs (IMREAD_COLOR) and TIFFs upright itself, not a PNG's eXIf
        arr = np.ascontiguousarray(_ORIENTATIONS.get(_exif_orientation(data), _ORIENTATIONS[1])(arr))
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


def _decode_heif(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray | None, int]:
    """A HEIF file's primary image, upright (libheif applies ``irot`` / ``imir``), as linear float32."""
    from PIL import Image as PILImage

    from .image_probe import register_heif_opener
    register_heif_opener()
    try:
        with PILImage.open(io.BytesIO(data), formats=["HEIF"]) as im:
            im.load()
            if im.mode not in ("L", "LA", "RGB", "RGBA"):
                im = im.convert("RGBA" if "A" in im.getbands() else "RGB")
            arr = np.array(im)
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001  (libheif's errors come as ValueError, OSError, RuntimeError ...)
        why = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise _corrupt(name, f"libheif cannot decode it: {why}") from None
    if arr.ndim == 2:
        arr = arr[:, :, None]
    channels = arr.shape[2]
    alpha = None
    if channels in (1, 2):
        colour = np.repeat(arr[:, :, :1], 3, axis=2)
        alpha = arr[:, :, 1] if channels == 2 else None
    else:
        colour, alpha = arr[:, :, :3], (arr[:, :, 3] if channels == 4 else None)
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


# The header probes and the writers live in their own modules; importable from here.
from .image_probe import (_FORMAT_NAMES, _HEADER_SIZE, ImageInfo, _Head, _corrupt,  # noqa: E402,F401
                          _exr_channel_bytes, _probe, _sniff, exr_header, probe_image, read_exr_channels)
from .image_write import (REC709_CHROMATICITIES, _encode_cv2, _write_exr, check_output_path,  # noqa: E402,F401
                          to_srgb8, write_image)

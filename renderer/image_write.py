"""Writing single images (:func:`write_image`): PNG, JPEG, TIFF (8/16-bit, sRGB-encoded)
and OpenEXR (half or float, linear, with the working space's chromaticities); every
write goes to a temporary name and is renamed (:mod:`renderer.image_io` re-exports
these names).
"""

import os
from pathlib import Path

import numpy as np

import cv2  # renderer/__init__ has enabled OpenCV's EXR codec before this import
import OpenEXR

from .atomic import atomic_path
from .colour import linear_to_srgb
from .errors import InputError
from .image_probe import HALF_MAX, JPEG_QUALITY, READ_EXTENSIONS, WRITE_BIT_DEPTHS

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

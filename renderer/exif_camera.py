"""The field of view a photo's EXIF records (read with Pillow, never by hand).

Two routes, the first that the file supports wins:

1. ``FocalLengthIn35mmFilm`` (tag 0xA405): the focal length a 36 x 24 mm
   frame would need for the same *diagonal* angle of view (CIPA DC-008), so
   the photo's height corresponds to ``43.267 mm * H / hypot(W, H)``.
2. ``FocalLength`` (0x920A) with ``FocalPlaneXResolution`` /
   ``FocalPlaneYResolution`` (0xA20E / 0xA20F, pixels per
   ``FocalPlaneResolutionUnit`` 0xA210) and the sensor image size
   ``ExifImageWidth`` / ``ExifImageHeight`` (0xA002 / 0xA003; else the stored
   pixel size): the sensor's size in millimetres.

Sizes are taken as stored (before the EXIF ``Orientation``, tag 0x0112) and
turned by it: orientations 5 to 8 swap width and height, as the decoder
(:func:`renderer.image_io.read_image`) turns the pixels.  The result is the
vertical field of view of the photo as displayed; a photo cropped after it
was taken has a narrower field than its EXIF says (nothing in the file can
tell).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

#: diagonal of a 36 x 24 mm frame
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
#: millimetres per FocalPlaneResolutionUnit (1 none, 2 inch, 3 cm, 4 mm, 5 um)
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}

_EXIF_IFD = 0x8769
_ORIENTATION = 0x0112
_FOCAL_35 = 0xA405
_FOCAL = 0x920A
_FP_XRES, _FP_YRES, _FP_UNIT = 0xA20E, 0xA20F, 0xA210
_EXIF_W, _EXIF_H = 0xA002, 0xA003


@dataclass(frozen=True)
class ExifFov:
    """The EXIF reading of one photo.

    Attributes
    ----------
    fov_y_deg : float or None
        Vertical field of view of the displayed photo in degrees; None when
        the file does not record enough (``reason`` says why).
    route : str
        ``"35mm"``, ``"focal_plane"`` or ``""``.
    reason : str
        Why ``fov_y_deg`` is None (empty otherwise).
    orientation : int
        EXIF orientation 1..8 (1 when absent).
    focal_mm, focal_35mm : float or None
        The recorded focal lengths.
    """

    fov_y_deg: float | None
    route: str = ""
    reason: str = ""
    orientation: int = 1
    focal_mm: float | None = None
    focal_35mm: float | None = None

    def to_dict(self) -> dict:
        return {"fov_y_deg": self.fov_y_deg, "route": self.route, "reason": self.reason,
                "orientation": self.orientation, "focal_mm": self.focal_mm, "focal_35mm": self.focal_35mm}


def _number(value) -> float | None:
    """A positive finite float from an EXIF rational / int, else None."""
    try:
        v = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if math.isfinite(v) and v > 0.0 else None


def read_exif_fov(path: str | os.PathLike) -> ExifFov:
    """Read the vertical field of view a photo's EXIF gives.

    Parameters
    ----------
    path : the photo (JPEG, TIFF, PNG with an eXIf chunk, HEIF, ...).

    Returns
    -------
    ExifFov; never raises for a file Pillow cannot read or one without EXIF
    (``fov_y_deg`` is None and ``reason`` says why).  A HEIF file is read
    through pillow-heif, which gives the size of the picture as libheif turns
    it upright (its ``irot`` / ``imir``) and the EXIF orientation as 1, so
    the FOV is that of the picture :func:`renderer.image_io.read_image`
    returns, and ``orientation`` is 1.
    """
    from PIL import Image, UnidentifiedImageError

    from .image_probe import is_heif, register_heif_opener
    if is_heif(path):
        register_heif_opener()
    try:
        with Image.open(path) as im:
            size = im.size
            exif = im.getexif()
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, RuntimeError) as exc:
        return ExifFov(None, reason=f"no EXIF could be read ({type(exc).__name__})")
    return fov_from_exif(exif, size)


def fov_from_exif(exif, stored_size: tuple[int, int]) -> ExifFov:
    """The field of view from a Pillow ``Image.Exif`` and the stored pixel size (width, height)."""
    try:
        sub = exif.get_ifd(_EXIF_IFD)
    except (KeyError, ValueError, TypeError, OSError):
        sub = {}
    orientation = exif.get(_ORIENTATION, 1)
    orientation = orientation if isinstance(orientation, int) and 1 <= orientation <= 8 else 1
    f35 = _number(sub.get(_FOCAL_35))
    f = _number(sub.get(_FOCAL))
    w, h = stored_size
    turned = orientation >= 5
    dw, dh = (h, w) if turned else (w, h)
    common = {"orientation": orientation, "focal_mm": f, "focal_35mm": f35}
    if f35 is not None and w > 0 and h > 0:
        half_h = 0.5 * FULL_FRAME_DIAGONAL_MM * dh / math.hypot(dw, dh)
        return ExifFov(math.degrees(2.0 * math.atan(half_h / f35)), route="35mm", **common)
    xres, yres = _number(sub.get(_FP_XRES)), _number(sub.get(_FP_YRES))
    unit = sub.get(_FP_UNIT, 2)
    if f is not None and xres and yres and unit in _UNIT_MM:
        ew = _number(sub.get(_EXIF_W)) or float(w)
        eh = _number(sub.get(_EXIF_H)) or float(h)
        sensor_w, sensor_h = ew / xres * _UNIT_MM[unit], eh / yres * _UNIT_MM[unit]
        # the recorded sensor size may describe a differently scaled image: keep its aspect
        # and take the height of the displayed photo
        sh = sensor_w if turned else sensor_h
        return ExifFov(math.degrees(2.0 * math.atan(0.5 * sh / f)), route="focal_plane", **common)
    if f is None and f35 is None:
        reason = "the EXIF records no focal length"
    else:
        reason = "the EXIF records a focal length but neither a 35 mm equivalent nor the focal-plane resolution"
    return ExifFov(None, reason=reason if len(exif) or sub else "the file has no EXIF", **common)

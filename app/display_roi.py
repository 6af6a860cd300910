"""The viewer's region of interest in numbers (no Qt: plain numpy).

Which pixels of a layer a region of interest in photo pixels covers
(:func:`roi_box`; layers smaller than the photo map by their own scale),
the statistics of the linear values there (:func:`roi_statistics`), and the
picture with only those pixels converted for display (:func:`to_rgb8_roi`)
over the last frame at half brightness (:func:`dimmed`).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .display import to_rgb8

@dataclasses.dataclass(frozen=True)
class RoiStatistics:
    """Statistics of a layer's linear values inside a region of interest.

    ``box`` is ``(x0, y0, x1, y1)`` in the layer's own pixels (half-open);
    ``count`` the pixels in it; ``min``, ``max``, ``mean`` are ``(C,)``
    float64, one value per channel of the layer (NaN ignored; a channel
    that is all NaN gives NaN).
    """
    box: tuple[int, int, int, int]
    count: int
    min: np.ndarray
    max: np.ndarray
    mean: np.ndarray


def roi_box(roi, photo_size: tuple[int, int] | None, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
    """The pixels of a layer that a region of interest covers.

    Parameters
    ----------
    roi : (x0, y0, x1, y1) float
        The region in photo pixels, half-open (``x1``, ``y1`` excluded).
    photo_size : (W, H) int or None
        The photo's size; None: the layer's own size.
    shape : tuple
        The layer's shape ``(h, w, ...)``: a layer at any resolution that
        spans the whole photo (a proxy frame, a network-resolution layer; a
        1×1 constant covers everything).

    Returns
    -------
    (x0, y0, x1, y1) int, or None
        Layer pixels, half-open: every pixel the region touches, clipped to
        the layer; None when the region misses it or is empty.
    """
    h, w = int(shape[0]), int(shape[1])
    pw, ph = photo_size or (w, h)
    if pw <= 0 or ph <= 0 or w <= 0 or h <= 0:
        return None
    x0 = max(0, math.floor(float(roi[0]) * w / pw + 1e-9))
    y0 = max(0, math.floor(float(roi[1]) * h / ph + 1e-9))
    x1 = min(w, math.ceil(float(roi[2]) * w / pw - 1e-9))
    y1 = min(h, math.ceil(float(roi[3]) * h / ph - 1e-9))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def roi_statistics(array: np.ndarray, roi, photo_size: tuple[int, int] | None = None) -> RoiStatistics | None:
    """Min, max and mean per channel of a layer's linear values in a region.

    Parameters
    ----------
    array : (H, W, C) float32
        Linear values (SPEC section 1), any resolution spanning the photo.
    roi : (x0, y0, x1, y1) float
        The region in photo pixels, half-open.
    photo_size : (W, H) int or None
        The photo's size (None: the array's); see :func:`roi_box`.

    Returns
    -------
    RoiStatistics or None
        None when the region covers none of the array's pixels.
    """
    box = roi_box(roi, photo_size, array.shape)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    crop = np.asarray(array[y0:y1, x0:x1], dtype=np.float64).reshape(-1, array.shape[2])
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # an all-NaN channel: NaN
        return RoiStatistics(box, crop.shape[0], np.nanmin(crop, axis=0), np.nanmax(crop, axis=0),
                             np.nanmean(crop, axis=0))


def format_roi_statistics(stats: RoiStatistics | None, channels: int = 4) -> str:
    """One line for the viewer's readout: ``ROI 120×80 px  min … max … mean …``
    (the first ``channels`` channels, ``…`` after them when there are more)."""
    if stats is None:
        return "ROI: outside the picture"
    x0, y0, x1, y1 = stats.box
    more = " …" if stats.min.shape[0] > channels else ""

    def row(v: np.ndarray) -> str:
        return " ".join(f"{float(x):.4g}" for x in v[:channels]) + more
    return (f"ROI {x1 - x0}×{y1 - y0} px  min [{row(stats.min)}]  max [{row(stats.max)}]  "
            f"mean [{row(stats.mean)}]")


def dimmed(rgb8: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 at half brightness (``rgb8 >> 1``): the viewer's
    picture outside the region of interest."""
    return np.ascontiguousarray(np.right_shift(rgb8, 1))


def to_rgb8_roi(array: np.ndarray, box: tuple[int, int, int, int], outside: np.ndarray | None = None,
                **kwargs) -> np.ndarray:
    """:func:`to_rgb8` of the pixels in ``box`` only, over ``outside``.

    Parameters
    ----------
    array : (H, W, C) float
        Linear values.
    box : (x0, y0, x1, y1) int
        Array pixels, half-open (:func:`roi_box`): only these go through the
        display conversion (false colour scales by the box's values).
    outside : (H, W, 3) uint8 or None
        The picture around the box (the last frame, :func:`dimmed`); black
        when None or of another size.
    **kwargs
        :func:`to_rgb8`'s settings (channel, exposure, display, view, …).

    Returns
    -------
    (H, W, 3) uint8, C-contiguous: ``outside`` with the box converted.
    """
    h, w = array.shape[:2]
    out = outside.copy() if outside is not None and outside.shape == (h, w, 3) else np.zeros((h, w, 3), np.uint8)
    x0, y0, x1, y1 = box
    out[y0:y1, x0:x1] = to_rgb8(array[y0:y1, x0:x1], **kwargs)
    return out

"""A large frame reduced to the size the viewer shows it, then encoded, redone only where it changed
(no Qt: plain numpy and a compiled loop).

A 1080p or 4K composite in a fitted viewer is shown at about half its size.  Encoding all its
pixels and then scaling the 8-bit picture down costs the GUI thread 8–10 ms a frame of a drag at
1080p; reducing the linear values first and encoding only the shown pixels costs less, and a drag's
frame differs from the last one only in the Blend's box around the object
(:func:`renderer.layer_support.known_photo_box`), so only the shown pixels that read that box are
reduced and encoded again (:class:`ReducedFrames`).

The reduction (:func:`reduce_rect`) is an integer area step (the mean of each ``k × k`` block, as
``cv2.INTER_AREA`` at an integer ratio) and then OpenCV's bilinear mapping (pixel centres:
``x_src = (x + 0.5) · scale − 0.5``, clamped at the edges), computed for any rectangle of the
output alone, so that a rectangle is bit for bit the same pixels as the whole reduction.
"""
from __future__ import annotations

import functools
import weakref

import numpy as np

from renderer.numba_cache import compiled_at_first_call

from .display import LastPicture, to_rgb8

#: :class:`ReducedFrames` redoes only the changed rectangle when it is at most this share of the
#: shown picture (else the whole picture: a copy of the last one would cost more than it saves).
INCREMENTAL_MAX_SHARE = 0.6


def area_factor(size: tuple[int, int], width: int, height: int) -> int:
    """The integer area step ``k`` before the bilinear one: ``(W, H)`` → ``(W//k, H//k)``, the
    largest ``k`` keeping both sides at least the shown size (1: bilinear alone)."""
    w, h = size
    return max(1, min(w // max(1, int(width)), h // max(1, int(height))))


@functools.lru_cache(maxsize=16)
def _bilinear_taps(dst: int, src: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each of ``dst`` output pixels along an axis of ``src`` input pixels: the first tap
    ``i0`` (int64), the second ``i1`` and the second's weight ``t`` (float32), as OpenCV's
    ``INTER_LINEAR`` resize maps them; read-only, memoised (a drag's frames all ask for the same
    sizes, four times each)."""
    scale = src / dst
    f = (np.arange(dst, dtype=np.float64) + 0.5) * scale - 0.5
    i0 = np.floor(f).astype(np.int64)
    t = (f - i0).astype(np.float32)
    low, high = i0 < 0, i0 >= src - 1
    i0[low], t[low] = 0, 0.0
    i0[high], t[high] = src - 1, 0.0
    taps = (i0, np.minimum(i0 + 1, src - 1), t)
    for a in taps:
        a.setflags(write=False)
    return taps


def affected_rect(box: tuple[int, int, int, int], size: tuple[int, int], width: int,
                  height: int) -> tuple[int, int, int, int]:
    """The shown pixels whose reduction reads a box of the frame.

    Parameters
    ----------
    box : (y0, y1, x0, x1) int
        Frame pixels, half-open (the order of :func:`renderer.layer_support.known_photo_box`).
    size : (W, H) int
        The frame's size.
    width, height : int
        The shown size.

    Returns
    -------
    (y0, y1, x0, x1) int
        Shown pixels, half-open; ``(0, 0, 0, 0)`` when none reads the box.
    """
    k = area_factor(size, width, height)
    y0, y1, x0, x1 = box
    if y1 <= y0 or x1 <= x0:
        return (0, 0, 0, 0)
    spans = []
    for lo, hi, full, shown in ((y0, y1, size[1], height), (x0, x1, size[0], width)):
        i0, i1, _ = _bilinear_taps(shown, full // k)
        reads = np.flatnonzero((i1 >= lo // k) & (i0 <= (hi - 1) // k))
        if reads.size == 0:
            return (0, 0, 0, 0)
        spans += [int(reads[0]), int(reads[-1]) + 1]
    return tuple(spans)


def reduce_rect(array: np.ndarray, width: int, height: int,
                rect: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """A rectangle of ``array`` reduced to ``width`` × ``height`` (module docstring).

    Parameters
    ----------
    array : (H, W, C) float32
        Linear values; ``width <= W`` and ``height <= H``.
    width, height : int
        The shown size, pixels.
    rect : (y0, y1, x0, x1) int or None
        The shown pixels to compute, half-open; None: all of them.

    Returns
    -------
    (y1 - y0, x1 - x0, C) float32, C-contiguous: those pixels of the whole reduction, bit for bit.
    """
    import cv2
    h, w, c = array.shape
    k = area_factor((w, h), width, height)
    ry0, ry1, rx0, rx1 = rect or (0, int(height), 0, int(width))
    rows, cols = _bilinear_taps(int(height), h // k), _bilinear_taps(int(width), w // k)
    # the area-reduced pixels the rectangle reads, from the frame's k-aligned blocks
    sy0, sy1 = int(rows[0][ry0]), int(rows[1][ry1 - 1]) + 1
    sx0, sx1 = int(cols[0][rx0]), int(cols[1][rx1 - 1]) + 1
    crop = array[sy0 * k:sy1 * k, sx0 * k:sx1 * k]
    if k > 1:
        # at exactly half size OpenCV's bilinear taps are each 2 × 2 block's four pixels, weighted
        # 1/4: the block mean, in a third of INTER_AREA's time (OpenCV reads the strided view itself)
        crop = cv2.resize(np.asarray(crop, np.float32), (sx1 - sx0, sy1 - sy0),
                          interpolation=cv2.INTER_LINEAR if k == 2 else cv2.INTER_AREA)
        crop = crop.reshape(sy1 - sy0, sx1 - sx0, c)
    crop = np.asarray(crop, np.float32)
    crop = crop.reshape(crop.shape[0], -1)           # (rows, columns · C): a view (rows stay strided)
    lanes = np.arange(c)
    out = np.empty((ry1 - ry0, (rx1 - rx0) * c), np.float32)
    _bilinear(crop, rows[0][ry0:ry1] - sy0, rows[1][ry0:ry1] - sy0, rows[2][ry0:ry1],
              ((cols[0][rx0:rx1] - sx0)[:, None] * c + lanes).ravel(),
              ((cols[1][rx0:rx1] - sx0)[:, None] * c + lanes).ravel(), np.repeat(cols[2][rx0:rx1], c), out)
    return out.reshape(ry1 - ry0, rx1 - rx0, c)


@compiled_at_first_call
def _bilinear(src, r0, r1, ty, c0, c1, tx, out):  # pragma: no cover - compiled
    """``out[j, m] = lerp(lerp(src[r0, c0], src[r0, c1], tx), lerp(src[r1, c0], src[r1, c1], tx), ty)``
    per output row ``j`` and value ``m`` (a pixel's channel), in float32.  ``src`` (h, w·C)
    float32 with contiguous rows; ``c0``, ``c1``, ``tx`` per value (each channel's own index)."""
    one = np.float32(1.0)
    for j in range(out.shape[0]):
        a, b, v, o = src[r0[j]], src[r1[j]], ty[j], out[j]
        for m in range(o.shape[0]):
            p, q, u = c0[m], c1[m], tx[m]
            top = a[p] * (one - u) + a[q] * u
            bottom = b[p] * (one - u) + b[q] * u
            o[m] = top * (one - v) + bottom * v


class ReducedFrames:
    """``to_rgb8(reduce_rect(array, width, height), **settings)`` for frame after frame of a drag.

    A composite of the same photo as the last one, at the same sizes and settings, is reduced and
    encoded again only in the shown pixels that read either frame's changed box
    (:func:`affected_rect`); outside them both reductions read only the photo's own pixels, and
    the encoding is per pixel.  False colour is scaled by the whole picture and an unmarked array
    has no box: those are done whole.  The pictures returned are never written afterwards.
    """

    def __init__(self) -> None:
        self._last: LastPicture | None = None

    def picture(self, array: np.ndarray, width: int, height: int, **settings) -> np.ndarray:
        """The shown picture: ``(height, width, 3)`` uint8, C-contiguous, a new array (or the last
        one, when nothing it shows changed)."""
        from renderer.layer_support import EMPTY, known_photo_box, union
        mark = known_photo_box(array)
        last, self._last = self._last, None
        whole = lambda: to_rgb8(reduce_rect(array, width, height), **settings)   # noqa: E731
        if mark is None or settings.get("false_colour"):
            return whole()
        photo, box = mark
        key = (array.shape, int(width), int(height), tuple(sorted(settings.items())))
        out = None
        if last is not None and last.photo() is photo and last.key == key:
            changed = union([box, last.box])
            rect = (0, 0, 0, 0) if changed == EMPTY else \
                affected_rect(changed, (array.shape[1], array.shape[0]), width, height)
            y0, y1, x0, x1 = rect
            if (y1 - y0) * (x1 - x0) <= INCREMENTAL_MAX_SHARE * width * height:
                out = last.picture
                if y1 > y0:
                    out = out.copy()
                    out[y0:y1, x0:x1] = to_rgb8(reduce_rect(array, width, height, rect), **settings)
        if out is None:
            out = whole()
        self._last = LastPicture(weakref.ref(photo), box, key, out)
        return out

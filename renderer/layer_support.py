"""Where a full-size layer is known to be zero: its *support box*, told by whoever made it.

At 1920×1080 a layer of three float32 channels is 25 MB, and the object's
layers are zero over most of the frame: the colour and alpha outside the
object's screen rectangle, the confined shadow and reflection outside their
support (SPEC §2, *effects' support*).  The node that makes such a layer
knows where it can be non-zero; :func:`mark_support` records that box for the
array object, and a later node asks :func:`known_support` (the Blend node
then copies the photo outside the union of the boxes and computes Eq. 1 only
inside, :mod:`renderer.fast_blend`).

The record is kept beside the array, by object identity, never in it: graph
values are never modified in place, so the box of an array object stays true
for its life, and an array made from it (``1 − S``, a slice, a copy) is not
marked, so a consumer that does not know falls back to reading the pixels.
A box is ``(y0, y1, x0, x1)``, end-exclusive, in the layer's own pixels;
``(0, 0, 0, 0)`` says the layer is zero everywhere.

:func:`upsample_supported` resamples a network-grid layer to the photo as
:func:`resize_layer` does (bilinear enlargement, the same floats)
but computes only a block of the output around the layer's non-zero pixels.
"""
from __future__ import annotations

import math
import threading
import weakref

import numpy as np

Box = tuple[int, int, int, int]
#: The box of a layer that is zero everywhere.
EMPTY: Box = (0, 0, 0, 0)

_BOXES: dict[int, tuple[weakref.ref, Box]] = {}
#: id -> (the composite, the photo it equals outside the box, the box): mark_photo_box
_PHOTO_BOXES: dict[int, tuple[weakref.ref, weakref.ref, Box]] = {}
_LOCK = threading.Lock()


def _forget(table: dict, key: int, ref: weakref.ref) -> None:
    """Drop ``table[key]`` once its array is gone (unless the id was marked again since)."""
    with _LOCK:
        entry = table.get(key)
        if entry is not None and entry[0] is ref:
            del table[key]


def mark_support(layer: np.ndarray, box: Box | None) -> np.ndarray:
    """Record that ``layer`` (H, W, C) is exactly 0 outside ``box`` and return ``layer``.

    ``box`` is ``(y0, y1, x0, x1)`` end-exclusive pixels, clipped to the
    layer; :data:`EMPTY` for a layer that is 0 everywhere; None records
    nothing.  The caller must not write to ``layer`` afterwards: it is made
    read-only (a recycled frame buffer is writeable again for its next maker,
    :mod:`renderer.frame_buffers`).
    """
    if box is None:
        return layer
    h, w = layer.shape[:2]
    y0, y1, x0, x1 = (int(v) for v in box)
    y0, y1, x0, x1 = max(0, y0), min(h, y1), max(0, x0), min(w, x1)
    clipped = EMPTY if y1 <= y0 or x1 <= x0 else (y0, y1, x0, x1)
    key = id(layer)
    ref = weakref.ref(layer, lambda r, k=key: _forget(_BOXES, k, r))
    with _LOCK:
        _BOXES[key] = (ref, clipped)
    layer.flags.writeable = False
    return layer


def known_support(layer: np.ndarray) -> Box | None:
    """The box :func:`mark_support` recorded for this very array object, else None."""
    with _LOCK:
        entry = _BOXES.get(id(layer))
    if entry is None or entry[0]() is not layer:
        return None
    return entry[1]


def forget_support(layer: np.ndarray) -> Box | None:
    """Remove the records of this array object (its support box, its photo box) and return
    its support box (None if none).

    Only for a buffer that is being handed out again (:mod:`renderer.frame_buffers`):
    the array object then holds a new value, which its new maker marks.
    """
    with _LOCK:
        entry = _BOXES.pop(id(layer), None)
        _PHOTO_BOXES.pop(id(layer), None)
    if entry is None or entry[0]() is not layer:
        return None
    return entry[1]


def mark_photo_box(image: np.ndarray, photo: np.ndarray, box: Box) -> np.ndarray:
    """Record that ``image`` equals ``photo`` (the same shape) outside ``box``; return ``image``
    (made read-only).

    The Blend marks its composite so: a viewer that showed the last composite
    of the same photo converts again only where either composite differs
    from the photo (:func:`known_photo_box`).
    """
    key = id(image)
    ref = weakref.ref(image, lambda r, k=key: _forget(_PHOTO_BOXES, k, r))
    with _LOCK:
        _PHOTO_BOXES[key] = (ref, weakref.ref(photo), tuple(int(v) for v in box))
    image.flags.writeable = False
    return image


def known_photo_box(image: np.ndarray) -> tuple[np.ndarray, Box] | None:
    """``(photo, box)`` that :func:`mark_photo_box` recorded for this very array, while the photo
    lives; else None."""
    with _LOCK:
        entry = _PHOTO_BOXES.get(id(image))
    if entry is None or entry[0]() is not image:
        return None
    photo = entry[1]()
    return None if photo is None else (photo, entry[2])


def union(boxes) -> Box:
    """The smallest box holding every box of ``boxes`` (:data:`EMPTY` ones add nothing)."""
    live = [b for b in boxes if b != EMPTY]
    if not live:
        return EMPTY
    return (min(b[0] for b in live), max(b[1] for b in live), min(b[2] for b in live), max(b[3] for b in live))


def resize_layer(layer: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resample an (H, W, C) float32 layer to ``width``×``height`` (SPEC §1's rule).

    Area averaging when both sides shrink (what a camera's pixels integrate,
    as the dataset's path-traced pixels do), bilinear otherwise.  Returns
    (height, width, C) float32, the input itself when already that size
    (``nets.inference.resize`` is this function).
    """
    import cv2
    a = np.asarray(layer, dtype=np.float32)
    if a.shape[:2] == (height, width):
        return a
    shrink = width <= a.shape[1] and height <= a.shape[0]
    out = cv2.resize(a, (int(width), int(height)), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return out.reshape(int(height), int(width), a.shape[2])


def nonzero_box(layer: np.ndarray) -> Box:
    """The tight box of ``layer != 0`` (any channel) of an (h, w, C) array, :data:`EMPTY` when all 0.

    Reads every pixel once for the rows, then the columns of the rows found.  The
    reductions run over one axis of a 2-D view (a row's pixels and channels side by
    side): numpy's ``any`` over two axes of a 3-D array took 4 to 6 times as long.
    """
    a = np.asarray(layer)
    h, w = a.shape[0], a.shape[1]
    flat = a.reshape(h, -1)
    rows = np.flatnonzero(flat.any(axis=1))
    if rows.size == 0:
        return EMPTY
    y0, y1 = int(rows[0]), int(rows[-1]) + 1
    cols = np.flatnonzero(flat[y0:y1].any(axis=0).reshape(w, -1).any(axis=1))
    return y0, y1, int(cols[0]), int(cols[-1]) + 1


def _reach(lo: int, hi: int, src: int, dst: int, d0: int, d1: int) -> tuple[int, int]:
    """The output pixels ``[a, b)`` within ``[d0, d1)`` whose bilinear samples can touch source
    pixels ``[lo, hi)``: an output pixel ``x`` samples source ``(x + 0.5)·src/dst − 0.5`` and
    the pixel after it (one pixel of slack each side for rounding)."""
    scale = dst / src
    a = math.floor((lo - 1 + 0.5) * scale - 0.5) - 1
    b = math.ceil((hi + 0.5) * scale - 0.5) + 2
    return max(d0, a), min(d1, b)


def _aligned_span(lo: int, hi: int, src: int, dst: int) -> tuple[int, int, int, int]:
    """Source ``[s0, s1)`` and output ``[d0, d1)`` spans of one axis of an enlargement from ``src``
    to ``dst`` pixels covering every output pixel that a source pixel in ``[lo, hi)`` reaches.

    The spans start and end on the blocks where ``s / src = d / dst`` exactly
    (``gcd`` blocks), so a resize of the source span to the output span uses
    the very coordinates and weights of the full resize.  One zero source
    pixel is kept on each side, so that the span's edge pixels (which a
    resize clamps) interpolate zeros as the full resize does there.
    """
    g = math.gcd(src, dst)
    sb, db = src // g, dst // g
    s0 = max(0, (lo - 1) // sb * sb)
    s1 = min(src, -(-(hi + 1) // sb) * sb)
    return s0, s1, s0 // sb * db, s1 // sb * db


def upsample_supported(layer: np.ndarray, width: int, height: int) -> np.ndarray:
    """A network-grid layer enlarged to ``width`` × ``height`` and marked with its support box.

    Parameters
    ----------
    layer : (h, w, C) float32
        A network-grid layer (h <= height and w <= width), zero outside
        some region (a confined shadow or reflection) or not.
    width, height : int
        The photo's size, pixels.

    Returns
    -------
    (height, width, C) float32, C-contiguous, new (a recycled frame buffer,
        :mod:`renderer.frame_buffers`)
        Equal to :func:`resize_layer` of ``layer`` (bilinear) where
        the layer is non-zero and its neighbours, exactly 0 elsewhere; marked
        (:func:`mark_support`) with the output pixels that the non-zero
        source pixels reach (the computed block is larger: it is aligned so
        that its resize uses the full resize's coordinates).  A layer of another
        shape (shrinking, or the same size) is :func:`resize_layer`'s, unmarked.
    """
    import cv2
    a = np.asarray(layer, np.float32)
    h, w = a.shape[:2]
    if a.ndim != 3 or not (h < height and w < width):
        return np.ascontiguousarray(resize_layer(a, width, height), dtype=np.float32)
    from .frame_buffers import FRAMES       # (it imports this module)
    box = nonzero_box(a)
    if box == EMPTY:
        return mark_support(FRAMES.zeros((height, width, a.shape[2])), EMPTY)
    sy0, sy1, dy0, dy1 = _aligned_span(box[0], box[1], h, height)
    sx0, sx1, dx0, dx1 = _aligned_span(box[2], box[3], w, width)
    out = FRAMES.zeros((height, width, a.shape[2]), filled=(dy0, dy1, dx0, dx1))    # the block written below
    crop = np.ascontiguousarray(a[sy0:sy1, sx0:sx1])
    block = out[dy0:dy1, dx0:dx1]
    target = block[..., 0] if a.shape[2] == 1 else block     # cv2's one-channel images are 2-D
    part = cv2.resize(crop, (dx1 - dx0, dy1 - dy0), dst=target, interpolation=cv2.INTER_LINEAR)
    if not np.shares_memory(part, out):     # written in place as a rule; a copy if cv2 ever declines
        block[...] = part.reshape(block.shape)
    return mark_support(out, _reach(box[0], box[1], h, height, dy0, dy1) + _reach(box[2], box[3], w, width, dx0, dx1))

"""Eq. 1 for one full-resolution frame, fast on a CPU.

:func:`renderer.compositing.blend` is the one definition (numpy and torch,
used in training).  In numpy, its ``B * k`` with a one-channel ``k``
broadcasts over an innermost axis of length 3, which numpy runs as a loop of
three-element strides: at 1280×720 that one product is most of the 18 ms a
frame's blend took.  :func:`blend_frame` computes the same floats in the same
order with contiguous arrays (``k`` repeated to three channels first) and
computes ``1 − A`` and ``C∘A`` only inside the bounding box of ``A ≠ 0``,
and repeats ``k`` with ``cv2.merge``: 5 ms.  The
result is bit-identical to :func:`~renderer.compositing.blend` for finite
layers (``C`` outside the support of ``A`` is not read, so a NaN there is not
propagated as ``NaN·0`` would be).

When the nodes that made ``S``, ``A`` and ``R`` told where each is non-zero
(:mod:`renderer.layer_support`), the composite outside the union of those
boxes is the photo itself (``B·1·1 + 0``): it is copied, and Eq. 1 runs only
inside the box.  At 1920×1080 that took the blend from 7.6 to about 3 ms.

When every layer is full-size, Eq. 1 inside the box is one compiled pass
(:func:`_eq1_box`, numba, without the GIL): each pixel's ``B``, ``S``, ``A``,
``C`` and ``R`` are read once and the composite written once, with the same
float32 operations in the same order as the numpy passes (``(1 − S)(1 − A)``,
then ``B·k + C·A``, then ``+ R``).  The numpy passes read and wrote the box's
arrays six times; at 1920×1080 the one pass took the blend from about 4.3 to
about 2 ms (docs/performance.md, session 17).  With ``threads`` > 1 a box of
:data:`SPLIT_MIN_PIXELS` or more is split in two bands of rows, one on a helper
thread: one core does not saturate the memory bus here (three objects' box at
1080p: 3.3 against 4.3 ms, the median of 40; session 22).  Each pixel's floats
are the same either way.
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from .compositing import blend
from .frame_buffers import FRAMES
from .layer_support import EMPTY, known_support, mark_photo_box, nonzero_box, union
from .numba_cache import compiled_at_first_call

_ONE = np.float32(1.0)

#: A box of at least this many pixels is blended in two bands of rows when the caller has two
#: threads (below it the hand-over costs more than the second core gives).
SPLIT_MIN_PIXELS = 250_000
_SPLIT_POOL: ThreadPoolExecutor | None = None
_SPLIT_LOCK = threading.Lock()


def _split_pool() -> ThreadPoolExecutor:
    global _SPLIT_POOL
    with _SPLIT_LOCK:
        if _SPLIT_POOL is None:
            _SPLIT_POOL = ThreadPoolExecutor(1, thread_name_prefix="neucomp-blend")
        return _SPLIT_POOL


def _three_channels(k: np.ndarray) -> np.ndarray:
    """(H, W, 1) float32 to a new contiguous (H, W, 3) copy (``cv2.merge``: 4x ``np.repeat``'s speed)."""
    plane = np.ascontiguousarray(k.reshape(k.shape[:2]))
    return cv2.merge((plane, plane, plane)).reshape(k.shape[0], k.shape[1], 3)


def alpha_box(alpha: np.ndarray) -> tuple[int, int, int, int] | None:
    """Bounding box ``(y0, y1, x0, x1)`` (end-exclusive) of ``alpha != 0``,
    ``alpha`` (H, W, 1); ``None`` when alpha is zero everywhere
    (:func:`renderer.layer_support.nonzero_box`)."""
    box = nonzero_box(alpha)
    return None if box == EMPTY else box


def blend_frame(background: np.ndarray, shadow: np.ndarray, alpha: np.ndarray, colour: np.ndarray,
                reflection: np.ndarray, threads: int = 1) -> np.ndarray:
    """``I = B∘(1 − S)∘(1 − A) + C∘A + R`` (paper Eq. 1) as float32.

    Parameters
    ----------
    background : (H, W, 3) float32, linear
    shadow, alpha : (H, W, 1) float32, or (1, 1, 1) constants
    colour, reflection : (H, W, 3) float32, or (1, 1, 3) constants
    threads : int
        CPU threads the blend may use (2 or more: a large box in two bands at once; the
        result is the same).

    Returns
    -------
    (H, W, 3) float32, C-contiguous, nobody else's (read-only when the photo was copied
    outside the effects' box into a recycled frame buffer, renderer.frame_buffers, and then
    marked with that box, layer_support.mark_photo_box); equal to
    ``renderer.compositing.blend`` of the same inputs (module docstring).
    Inputs of other shapes or dtypes go through that function unchanged.
    """
    h, w = background.shape[:2]
    full = (h, w)
    if not (background.dtype == shadow.dtype == alpha.dtype == colour.dtype == reflection.dtype == np.float32
            and background.shape == (h, w, 3) and shadow.shape[2:] == (1,) and alpha.shape[2:] == (1,)
            and colour.shape[2:] == (3,) and reflection.shape[2:] == (3,)
            and all(x.shape[:2] in (full, (1, 1)) for x in (shadow, alpha, colour, reflection))):
        return np.ascontiguousarray(np.broadcast_to(blend(background, shadow, alpha, colour, reflection),
                                                    background.shape), dtype=np.float32)
    box = _effects_box(shadow, alpha, reflection)
    if box is not None and box != (0, h, 0, w):
        if box == EMPTY:
            return mark_photo_box(background.copy(), background, EMPTY)
        y0, y1, x0, x1 = box
        out = FRAMES.photo_outside(background, box)     # the photo, outside the box
        if _full_size(full, shadow, alpha, colour, reflection):
            _eq1_in_box(background, shadow, alpha, colour, reflection, out, box, threads)
        else:
            win = (slice(y0, y1), slice(x0, x1))
            out[win] = _blend_full(background[win], *(x if x.shape[:2] == (1, 1) else x[win]
                                                      for x in (shadow, alpha, colour, reflection)))
        # read-only: a recycled buffer, whose records (the pool's, the photo box) must stay true
        return mark_photo_box(out, background, box)
    if _full_size(full, shadow, alpha, colour, reflection):
        out = np.empty_like(background)
        _eq1_in_box(background, shadow, alpha, colour, reflection, out, (0, h, 0, w), threads)
        return out
    return _blend_full(background, shadow, alpha, colour, reflection)


def _full_size(full: tuple[int, int], *layers: np.ndarray) -> bool:
    """Whether every layer is (H, W, C) and C-contiguous (:func:`_eq1_box` takes them)."""
    return all(x.shape[:2] == full and x.flags.c_contiguous for x in layers)


def _eq1_in_box(background, shadow, alpha, colour, reflection, out: np.ndarray, box, threads: int = 1) -> None:
    """Write Eq. 1 of full-size C-contiguous float32 layers into ``out`` inside ``box``
    ``(y0, y1, x0, x1)`` (:func:`_eq1_box`), in two bands of rows at once with ``threads`` > 1
    and a box of :data:`SPLIT_MIN_PIXELS` or more.  The inputs go in as read-only views, so that
    one compiled signature serves graph values (sealed) and fresh arrays alike."""
    def sealed(x):
        v = x.view()
        v.flags.writeable = False
        return v
    y0, y1, x0, x1 = (int(v) for v in box)
    layers = [sealed(x) for x in (background, shadow, alpha, colour, reflection)]
    if threads < 2 or (y1 - y0) * (x1 - x0) < SPLIT_MIN_PIXELS or y1 - y0 < 2:
        _eq1_box(*layers, out, y0, y1, x0, x1)
        return
    middle = (y0 + y1) // 2
    band = _split_pool().submit(_eq1_box, *layers, out, y0, middle, x0, x1)
    try:
        _eq1_box(*layers, out, middle, y1, x0, x1)
    finally:
        band.result()


@compiled_at_first_call
def _eq1_box(b, s, a, c, r, out, y0, y1, x0, x1):  # pragma: no cover - compiled
    """``out[y0:y1, x0:x1] = B∘(1 − S)∘(1 − A) + C∘A + R`` in float32, in one pass.

    All arrays (H, W, 3) or (H, W, 1) float32, C-contiguous.  Where ``A`` is 0
    the pixel is ``B·(1 − S) + R`` and ``C`` is not read (as in
    :func:`_blend_full` outside the box of ``A ≠ 0``).
    """
    one = np.float32(1.0)
    for y in range(y0, y1):
        for x in range(x0, x1):
            av = a[y, x, 0]
            k = one - s[y, x, 0]
            if av != 0:
                k = k * (one - av)
                for ch in range(3):
                    out[y, x, ch] = b[y, x, ch] * k + c[y, x, ch] * av + r[y, x, ch]
            else:
                for ch in range(3):
                    out[y, x, ch] = b[y, x, ch] * k + r[y, x, ch]


def _support_of(layer: np.ndarray, read: bool = False):
    """A layer's support box: a constant's (all or nothing), the one its maker recorded, or
    with ``read`` the pixels' own (:func:`~renderer.layer_support.nonzero_box`); else None."""
    if layer.shape[:2] == (1, 1):
        return EMPTY if not np.any(layer) else None
    box = known_support(layer)
    return nonzero_box(layer) if box is None and read else box


def _effects_box(shadow: np.ndarray, alpha: np.ndarray, reflection: np.ndarray):
    """The box outside which ``S``, ``A`` and ``R`` are all 0 (None: not known without reading
    the full-size S or R).  A is read when unmarked (one channel); C matters only where A ≠ 0."""
    boxes = [_support_of(shadow), _support_of(reflection)]
    if None in boxes:
        return None
    boxes.append(_support_of(alpha, read=True))
    return None if None in boxes else union(boxes)


def _blend_full(background, shadow, alpha, colour, reflection) -> np.ndarray:
    """Eq. 1 over the whole of ``background``'s frame (inputs checked by :func:`blend_frame`)."""
    h, w = background.shape[:2]
    full = (h, w)
    # (1 − S)(1 − A), as blend() groups it; with full-size A and C, outside the
    # box of A ≠ 0 the factor (1 − A) is exactly 1 and x·1 = x, so only the box
    # multiplies, and only the box holds C∘A.
    boxed = alpha.shape[:2] == full and colour.shape[:2] == full
    box = alpha_box(alpha) if boxed else None
    k = np.subtract(_ONE, shadow)
    if k.shape[:2] != full:
        k = np.ascontiguousarray(np.broadcast_to(k, (h, w, 1)))
    if not boxed:
        k = k * np.subtract(_ONE, alpha)
    elif box is not None:
        y0, y1, x0, x1 = box
        k[y0:y1, x0:x1] *= np.subtract(_ONE, alpha[y0:y1, x0:x1])
    out = _three_channels(k)
    np.multiply(background, out, out=out)
    if not boxed:
        out += colour * alpha
    elif box is not None:
        out[y0:y1, x0:x1] += colour[y0:y1, x0:x1] * alpha[y0:y1, x0:x1]
    out += reflection
    return out

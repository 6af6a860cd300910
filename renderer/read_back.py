"""A float draw's read-back turned into its results in one compiled pass (:mod:`renderer.gl_float`).

:meth:`renderer.gl_float.VertexDataRenderer.render` reads its attachments into
planes of 4 channels, bottom row first as GL reads them, with the coverage in
channel 0 of the first plane and the data after it.  What a caller gets is
the data (rh, rw, K) and the coverage (rh, rw), top row first, with ordered
supersampling averaged over 2 x 2 blocks.  In numpy that took four passes and
fresh arrays (OpenCV's area resize of each plane, a flipped and transposed
copy, two more copies): about 0.8 ms of a 1080p teapot's 5 ms draw.
:func:`arrange` does it in one pass into the two results.  A block's mean is
the sum of its two samples in each of its two rows, times 1/4: a coverage
stays an exact multiple of 1/4 (tests/test_gl_float.py).
"""
from __future__ import annotations

import numpy as np

from .numba_cache import compiled_at_first_call


@compiled_at_first_call
def _arrange(flat, planes, rows, cols, k, factor, values, coverage):  # pragma: no cover - compiled
    # flat views and the 2 x 2 block written out: numba's multi-dimensional indexing and a
    # loop over the factor kept LLVM from simplifying the loop (3x slower)
    rh, rw = rows // factor, cols // factor
    plane_size = rows * cols * 4
    row_size = cols * 4
    quarter = np.float32(0.25)
    for p in range(planes):
        first = 4 * p                   # this plane's first slot (slot 0: the coverage)
        for y in range(rh):
            out_row = y * rw
            if factor == 2:
                top = p * plane_size + (rows - 1 - 2 * y) * row_size      # GL rows: bottom first
                below = top - row_size
            else:
                top = below = p * plane_size + (rows - 1 - y) * row_size
            for x in range(rw):
                out = out_row + x
                for c in range(4):
                    slot = first + c
                    if slot > k:
                        break
                    if factor == 2:
                        i, j = top + 8 * x + c, below + 8 * x + c
                        v = ((flat[i] + flat[i + 4]) + (flat[j] + flat[j + 4])) * quarter
                    else:
                        v = flat[top + 4 * x + c]
                    if slot == 0:
                        coverage[out] = v
                    else:
                        values[out * k + slot - 1] = v


def arrange(planes: np.ndarray, k: int, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """The data and coverage of read-back planes.

    Parameters
    ----------
    planes : (P, H, W, 4) float32, C-contiguous
        The attachments as read, row 0 at the bottom; channel 0 of plane 0 is
        the coverage, channels 1 .. k (across the planes) the data.
    k : int
        Data channels.
    factor : int
        1, or 2 to average 2 x 2 blocks (H and W even).

    Returns
    -------
    values : (H / factor, W / factor, k) float32
    coverage : (H / factor, W / factor) float32
        Row 0 at the top.
    """
    n, h, w, _ = planes.shape
    values = np.empty((h // factor, w // factor, k), np.float32)
    coverage = np.empty((h // factor, w // factor), np.float32)
    _arrange(planes.reshape(-1), n, h, w, int(k), int(factor), values.reshape(-1), coverage.reshape(-1))
    return values, coverage

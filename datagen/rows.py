"""Row gathers, scatters and dot products for the path tracer's (M, k) arrays.

numpy's boolean-mask and fancy indexing of 2-D arrays and its
``einsum("ij,ij->i")`` are several times slower than ``take`` along axis 0,
``put`` on whole rows and three explicit products; the tracer moves rays
between wavefront stages with these instead.  They copy values bit for bit
and :func:`dot3` rounds exactly as the einsum does, so a render does not
change.
"""
from __future__ import annotations

import numpy as np


def take_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Rows ``idx`` of ``a`` (``a[idx]``): array of shape (len(idx),) + a.shape[1:], a's dtype."""
    return a.take(idx, axis=0)


def _row_items(a: np.ndarray) -> np.ndarray:
    """A C-contiguous (M, ...) array viewed as M opaque items of one row each (shares memory)."""
    return a.reshape(len(a), -1).view(np.dtype((np.void, a[0].nbytes)))[:, 0]


def put_rows(a: np.ndarray, idx: np.ndarray, values: np.ndarray) -> None:
    """``a[idx] = values`` for an (M, k) array, in place.

    Parameters
    ----------
    a : (M, k) C-contiguous array.
    idx : (N,) int array of rows of ``a``.
    values : (N, k) array, cast to a's dtype.
    """
    if not len(idx):
        return
    if a.flags.c_contiguous and len(a):
        v = np.ascontiguousarray(values, dtype=a.dtype).reshape(len(idx), *a.shape[1:])
        np.put(_row_items(a), idx, _row_items(v))
    else:
        a[idx] = values


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (M, 3) arrays: (M,), their dtype.

    For float32 it rounds as ``np.einsum("ij,ij->i", a, b)``, which sums the
    products one after the other from 0: ``((a0 b0 + a1 b1) + a2 b2) + 0``
    (the final ``+ 0`` only turns a −0 into +0, as the einsum's start value
    does).  (numpy's float64 einsum pairs the terms differently.)
    """
    r = a[:, 0] * b[:, 0]
    r += a[:, 1] * b[:, 1]
    r += a[:, 2] * b[:, 2]
    r += 0.0
    return r


def norm3(a: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norms of an (M, 3) array: (M,), as ``np.linalg.norm(a, axis=1)``."""
    x, y, z = a[:, 0], a[:, 1], a[:, 2]
    s = x * x
    s += y * y
    s += z * z
    return np.sqrt(s, out=s)

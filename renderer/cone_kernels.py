"""The compiled loop of the mutual shadows' cone sampling (:mod:`renderer.multi_object`).

Dragging one of three objects re-casts every pair it is in, every frame.  In
numpy, making a pair's rays took 3–4 ms on (vertices × 25) arrays, against
0.7 ms for open3d to cast them.  :func:`cone_rays` makes them in one pass
without the GIL (so the render's helper thread and the networks keep
running): per vertex the cone's frame, per sample the direction uniform in
solid angle, its cosine weight, and the rays that count.  It computes what
the numpy version did, in the same precisions (directions in float32,
cosines and weights in float64), so the same rays come out up to the
rounding of a few sums.
"""
from __future__ import annotations

import math

import numpy as np

from .numba_cache import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _cone_rays(p, n, axis, cos_max, u, cphi, sphi, eps, rows, origins, dirs, weight, vertex):  # pragma: no cover - compiled
    count = 0
    samples = u.shape[1]
    zero32 = np.float32(0.0)
    one32 = np.float32(1.0)
    for i in rows:
        ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
        # t1 = axis × helper, helper z (or x for an axis near the vertical)
        if abs(az) < np.float32(0.9):
            t1x, t1y, t1z = ay, -ax, zero32
        else:
            t1x, t1y, t1z = zero32, az, -ay
        norm = np.float32(math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z))
        t1x, t1y, t1z = t1x / norm, t1y / norm, t1z / norm
        t2x, t2y, t2z = ay * t1z - az * t1y, az * t1x - ax * t1z, ax * t1y - ay * t1x
        span = 1.0 - cos_max[i]
        solid = 2.0 * span / samples                     # Ω / (π S)
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        for s in range(samples):
            cos_t = np.float32(1.0 - u[i, s] * span)
            sin_t = np.float32(math.sqrt(max(zero32, one32 - cos_t * cos_t)))
            lx, ly = sin_t * cphi[i, s], sin_t * sphi[i, s]
            dx = lx * t1x + ly * t2x + cos_t * ax
            dy = lx * t1y + ly * t2y + cos_t * ay
            dz = lx * t1z + ly * t2z + cos_t * az
            cosine = dx * nx + dy * ny + dz * nz
            if cosine > 0.0 and dz > zero32:
                origins[count, 0] = p[i, 0] + eps * nx
                origins[count, 1] = p[i, 1] + eps * ny
                origins[count, 2] = p[i, 2] + eps * nz
                dirs[count, 0], dirs[count, 1], dirs[count, 2] = dx, dy, dz
                weight[count] = cosine * solid
                vertex[count] = i
                count += 1
    return count


def cone_rays(p: np.ndarray, n: np.ndarray, axis: np.ndarray, cos_max: np.ndarray, u: np.ndarray,
              cphi: np.ndarray, sphi: np.ndarray, eps: float, rows: np.ndarray | None = None):
    """The rays from vertices into the cones about ``axis`` that carry light above the horizon.

    Parameters
    ----------
    p, n : (P, 3) float64
        Vertex positions (world mm) and unit normals.
    axis : (P, 3) float
        Unit cone axes (world frame).
    cos_max : (P,) float64
        Cosine of each cone's half-angle.
    u, cphi, sphi : (P, S) float32
        Stratified uniforms and the cosine and sine of the azimuths
        (``renderer.multi_object._samples``).
    eps : float
        Offset of the origins along the normal, mm.
    rows : (L,) int64, optional
        The vertices (rows of every array above) that cast, ascending; None: all of them.

    Returns
    -------
    origins : (R, 3) float64
        ``p + eps n`` of each ray's vertex.
    dirs : (R, 3) float32
        Unit directions, uniform in solid angle in the cone.
    weight : (R,) float64
        ``max(0, n·d) Ω / (π S)`` (Ω the cone's solid angle, S samples); only
        rays with ``n·d > 0`` and ``d_z > 0`` (above the floor) are returned.
    vertex : (R,) int64
        Each ray's row of ``p``.
    """
    rows = np.arange(len(p), dtype=np.int64) if rows is None else np.ascontiguousarray(rows, np.int64)
    count_max = len(rows) * u.shape[1]
    origins = np.empty((count_max, 3), np.float64)
    dirs = np.empty((count_max, 3), np.float32)
    weight = np.empty(count_max, np.float64)
    vertex = np.empty(count_max, np.int64)
    count = _cone_rays(np.ascontiguousarray(p, np.float64), np.ascontiguousarray(n, np.float64),
                       np.ascontiguousarray(axis, np.float32), np.ascontiguousarray(cos_max, np.float64),
                       np.ascontiguousarray(u, np.float32), np.ascontiguousarray(cphi, np.float32),
                       np.ascontiguousarray(sphi, np.float32), float(eps), rows, origins, dirs, weight, vertex)
    return origins[:count], dirs[:count], weight[:count], vertex[:count]

"""Compiled (numba) kernels of the path tracer's per-ray work: rays, hits and sums.

The wavefront tracer (:mod:`datagen.tracer`) spent most of its time outside
Embree in many small numpy passes over the rays of a batch (gathers,
temporaries, one ufunc call per operation).  These kernels do that work one
ray at a time in one compiled loop each:

- :func:`camera_directions`, :func:`floor_points`, :func:`cosine_directions`:
  new rays; :func:`pack_rays`: open3d's (M, 6) ray tensor;
- :func:`resolve_hits`: the nearest-hit record from open3d's answer and the
  analytic floor;
- :func:`bin_columns`, :func:`bin_light`, :func:`bin_escaped`: per-pixel
  float64 sums; :func:`radiance`: the lighting along directions.

Surfaces (textures, materials, the scattering step) are in
:mod:`datagen.surface_kernels`.  The arithmetic is done in float64 and stored
as float32, so the results agree with the float32 numpy forms of generator
1.0 to rounding, not bit for bit: renders made with them are generator
version 1.1 (:data:`datagen.dataset.GENERATOR_VERSION`).

How they are written, for speed: per-ray helpers are inlined into their
loops (called as functions, numba counts references to every array they are
passed, atomically, for each ray); arrays are read through flat views
(``a.reshape(a.size)``: numba's 2-D indexing keeps LLVM from vectorising a
loop); sines and cosines are computed by numpy beforehand
(:func:`azimuth_trig`).  All arrays are C-contiguous; vectors are
world-frame (Z up) float32 rows, distances in mm.
"""
from __future__ import annotations

import math

import numpy as np

from renderer.sh import fill_basis

from .jit_cache import njit, use_source_keyed_cache

use_source_keyed_cache()       # before the first cached kernel is defined

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
# Per-ray helpers are inlined into the loops that call them: as separate
# functions every call would count references to the table arrays it is
# passed (atomic operations, which made a lookup 10x slower).
_INLINE = {**_JIT, "inline": "always"}

#: Kinds of hit (re-exported by datagen.geometry).
MISS, FLOOR, OBJECT = 0, 1, 2
_TWO_PI = np.float32(2.0 * math.pi)
#: How :func:`datagen.surface_kernels.scatter` reads throughputs: one per scattered row, one per ray, or none (1).
THR_OF_ROW, THR_OF_RAY, THR_ONE = 0, 1, 2


def azimuth_trig(u: np.ndarray, column: int = 2) -> np.ndarray:
    """(M, 2) float32 cosine and sine of the azimuth ``2π u[:, column]`` of the samplers' uniforms u (M, k).

    Computed with numpy, whose SIMD float32 sine and cosine are 3x faster
    than the scalar libm calls a compiled loop makes.
    """
    phi = _TWO_PI * u[:, column]
    out = np.empty((len(u), 2), dtype=np.float32)
    np.cos(phi, out=out[:, 0])
    np.sin(phi, out=out[:, 1])
    return out


@njit(**_JIT)
def pack_rays(o: np.ndarray, o_stride: int, d: np.ndarray) -> np.ndarray:
    """(M, 6) float32 rays (origin, direction) for open3d.

    ``o`` is (M, 3) with ``o_stride = 1`` or a single origin (1, 3) with
    ``o_stride = 0``; ``d`` is (M, 3).
    """
    m = d.shape[0]
    out = np.empty((m, 6), dtype=np.float32)
    # Flat views with constant strides: loops the compiler vectorises.
    of, df, rf = o.reshape(o.size), d.reshape(d.size), out.reshape(out.size)
    for i in range(m):
        j = 3 * i * o_stride
        rf[6 * i] = of[j]
        rf[6 * i + 1] = of[j + 1]
        rf[6 * i + 2] = of[j + 2]
        rf[6 * i + 3] = df[3 * i]
        rf[6 * i + 4] = df[3 * i + 1]
        rf[6 * i + 5] = df[3 * i + 2]
    return out


@njit(**_JIT)
def camera_directions(u, width, pixels, d0, ex, ey):
    """(n, 3) float32 unit directions of camera samples j = pixel j % P, jittered by u (n, 2).

    Pixel p is column ``p % width``, row ``p // width``; the direction is
    ``d0 + (col + u0) ex + (row + u1) ey`` normalised (d0, ex, ey (3,)
    float64, world frame).
    """
    n = u.shape[0]
    d = np.empty((n, 3), dtype=np.float32)
    uf, df = u.reshape(u.size), d.reshape(d.size)
    for j in range(n):
        p = j % pixels
        col = (p % width) + uf[2 * j]
        row = (p // width) + uf[2 * j + 1]
        x = d0[0] + col * ex[0] + row * ey[0]
        y = d0[1] + col * ex[1] + row * ey[1]
        z = d0[2] + col * ex[2] + row * ey[2]
        inv = 1.0 / math.sqrt(x * x + y * y + z * z)
        df[3 * j], df[3 * j + 1], df[3 * j + 2] = x * inv, y * inv, z * inv
    return d


@njit(**_JIT)
def floor_points(eye, d, rows, t):
    """(M, 3) float32 points where the rays from ``eye`` along ``d[rows]`` meet the floor z = 0.

    eye (3,) float32; d (N, 3) float32; rows (M,) int64; t (N,) float32
    distances to the floor, or empty: then ``−eye_z / d_z`` (rays that go down).
    """
    m = rows.shape[0]
    x = np.empty((m, 3), dtype=np.float32)
    df, xf = d.reshape(d.size), x.reshape(x.size)
    given = t.shape[0] > 0
    for i in range(m):
        r = rows[i]
        ti = t[r] if given else -eye[2] / df[3 * r + 2]
        xf[3 * i] = eye[0] + ti * df[3 * r]
        xf[3 * i + 1] = eye[1] + ti * df[3 * r + 1]
        xf[3 * i + 2] = 0.0
    return x


@njit(**_JIT)
def cosine_directions(u, trig):
    """(M, 3) float32 cosine-distributed directions about +Z from uniforms u (M, 2), ``trig = azimuth_trig(u, 1)``."""
    m = u.shape[0]
    w = np.empty((m, 3), dtype=np.float32)
    uf, tf, wf = u.reshape(u.size), trig.reshape(trig.size), w.reshape(w.size)
    for i in range(m):
        r = math.sqrt(np.float64(uf[2 * i]))
        wf[3 * i] = r * tf[2 * i]
        wf[3 * i + 1] = r * tf[2 * i + 1]
        wf[3 * i + 2] = math.sqrt(max(1.0 - uf[2 * i], 0.0))
    return w


@njit(**_JIT)
def resolve_hits(t_hit, geometry_ids, primitive_ids, view_objects, face_offset, o, o_stride, d, floor):
    """Kind, distance, object and global face of the nearest hits.

    Parameters
    ----------
    t_hit : (M,) float32, open3d's distances (inf for a miss); geometry_ids,
        primitive_ids : (M,) uint32, open3d's ids (invalid for a miss).
    view_objects : (G,) int64, scene object of each open3d geometry of the view.
    face_offset : (N_objects,) int64, first global face of each object.
    o, o_stride, d : the rays (see :func:`pack_rays`).
    floor : bool, whether the plane z = 0 takes part.

    Returns
    -------
    kind (M,) int8, t (M,) float32, obj (M,) int64, face (M,) int64
    (obj and face are 0 where nothing but the floor or nothing is hit).
    """
    m = t_hit.shape[0]
    kind = np.empty(m, dtype=np.int8)
    t = np.empty(m, dtype=np.float32)
    obj = np.empty(m, dtype=np.int64)
    face = np.empty(m, dtype=np.int64)
    last = max(view_objects.shape[0] - 1, 0)
    of, df = o.reshape(o.size), d.reshape(d.size)
    inf = np.float32(np.inf)
    for i in range(m):
        ti = t_hit[i]
        hit = ti < inf
        k = view_objects[min(np.int64(geometry_ids[i]), last)] if hit else 0
        obj[i] = k
        face[i] = face_offset[k] + primitive_ids[i] if hit else 0
        dz = df[3 * i + 2]
        tf = np.float32(-of[3 * i * o_stride + 2] / dz) if floor and dz < 0.0 else inf
        on_floor = tf < ti
        t[i] = tf if on_floor else ti
        kind[i] = FLOOR if on_floor else (OBJECT if hit else MISS)
    return kind, t, obj, face


@njit(**_JIT)
def bin_columns(slot: np.ndarray, bins: np.ndarray, cols: np.ndarray) -> None:
    """``slot[bins[i], j] += cols[j, i]`` in float64, in order of i; slot (P, K), cols (K, M)."""
    k = slot.shape[1]
    for i in range(bins.shape[0]):
        b = bins[i]
        for j in range(k):
            slot[b, j] += cols[j, i]


#: ``_sh9(out, x, y, z)``: ``out[k] = Y_k(x, y, z)``, k = 0..8, renderer.sh's own formulas compiled.
_sh9 = njit(**_INLINE)(fill_basis)


@njit(**_INLINE)
def _radiance(poly, x, y, z):
    """Radiance ``Σ c_i Y_i(x, y, z)`` of a lighting c from its monomial coefficients ``poly`` (9,)
    (see ``PathTracer._poly``)."""
    return (poly[0] + poly[1] * y + poly[2] * z + poly[3] * x + poly[4] * (x * y) + poly[5] * (y * z)
            + poly[6] * (z * z) + poly[7] * (x * z) + poly[8] * (x * x - y * y))


@njit(**_JIT)
def radiance(poly, d):
    """(M,) float32 radiance along the unit directions d (M, 3) float32 of the lighting ``poly``."""
    m = d.shape[0]
    out = np.empty(m, dtype=np.float32)
    df = d.reshape(d.size)
    for i in range(m):
        out[i] = _radiance(poly, df[3 * i], df[3 * i + 1], df[3 * i + 2])
    return out


@njit(**_INLINE)
def _light(basis, poly, x, y, z, out):
    """``out[:9]`` = the SH basis at (x, y, z) when ``basis``, else ``out[0]`` = the radiance
    of the lighting ``poly`` (:func:`_radiance`)."""
    if basis:
        _sh9(out, x, y, z)
    else:
        out[0] = _radiance(poly, x, y, z)


@njit(**_JIT)
def bin_light(slot, bins, sel, d, w, basis, poly):
    """``slot[bins[j], k] += w[j] Y_k(d[j])`` for j in ``sel``, in order (per-basis shadow layers).

    slot (P, 9) float64 (``basis``) or (P, 1) (then the radiance of the
    lighting whose monomial coefficients are ``poly``); bins (M,) int64
    pixels; sel (S,) int64 rows of bins, d (M, 3) and w (M,) float32 (an
    empty ``w`` weighs 1).
    """
    weighted = w.shape[0] > 0
    kk = slot.shape[1]
    y = np.empty(9)
    for i in range(sel.shape[0]):
        j = sel[i]
        wj = w[j] if weighted else 1.0
        b = bins[j]
        _light(basis, poly, d[j, 0], d[j, 1], d[j, 2], y)
        for k in range(kk):
            slot[b, k] += wj * y[k]


@njit(**_JIT)
def bin_escaped(slots, sel, tag, pixels, d, thr, light, basis, poly, also_first):
    """Add the colour of escaped paths ``sel`` to their pixels' slots.

    For j in ``sel`` (in order), with ``tag[j] = c·pixels + p``:
    ``slots[c, p, 3 k + ch] += thr[j, ch] Y_k(d[j])`` (``basis``, slots
    (C, P, 27)), else ``slots[c, p, ch] += thr[j, ch] L_j`` (slots (C, P, 3))
    with ``L_j = light[j]`` or, for an empty ``light``, the radiance along
    d[j] of the lighting whose monomial coefficients are ``poly``.  With
    ``also_first``, a path of category c > 0 is added to ``slots[0]`` too
    (the ALL pass: a reflection path is part of the image as well).

    slots float64; sel, tag int64; d, thr (M, 3) float32; light (M,) or
    (0,) float32.
    """
    given = light.shape[0] > 0
    kk = 9 if basis else 1
    y = np.empty(9)
    df, tf = d.reshape(d.size), thr.reshape(thr.size)
    for i in range(sel.shape[0]):
        j = sel[i]
        c = tag[j] // pixels
        p = tag[j] - c * pixels
        t0, t1, t2 = tf[3 * j], tf[3 * j + 1], tf[3 * j + 2]
        if given and not basis:
            y[0] = light[j]
        else:
            _light(basis, poly, df[3 * j], df[3 * j + 1], df[3 * j + 2], y)
        for target in (c, 0):
            for k in range(kk):
                slots[target, p, 3 * k] += t0 * y[k]
                slots[target, p, 3 * k + 1] += t1 * y[k]
                slots[target, p, 3 * k + 2] += t2 * y[k]
            if not (also_first and c > 0):
                break

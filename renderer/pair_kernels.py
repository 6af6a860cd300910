"""The compiled steps of one mutual-shadow pair (:func:`renderer.multi_object._cast_pair`).

Dragging one of three objects re-casts the four pairs it is in, every frame.
In numpy a pair took 2–4 ms, of which open3d's Embree spent under a
third: the rest was about forty array passes over (rays × 3) arrays (the cone
set-up, the rays moved into each object's frame, the SH basis of the blocked
rays and nine ``bincount``).  These kernels do the same arithmetic in a few
passes without the GIL:

- :func:`cone_setup`: each receiver vertex's cone towards the occluder's
  bounding sphere, and whether it reaches above the vertex's tangent plane;
- :func:`renderer.cone_kernels.cone_rays`'s loop over the live vertices;
- :func:`rays_in_frame`: rays moved into an object's own frame for open3d;
- :func:`rays_to_cast`: the same for the occluder test, with the rays whose
  answer needs no Embree settled first (those that miss the occluder's box,
  and those that pass through a ball inside a closed one);
- :func:`self_candidates`: the rays that hit the occluder and could also hit
  the receiver itself (a vertex whose whole mesh lies below its tangent
  plane cannot: :func:`renderer.multi_object._self_heights`);
- :func:`accumulate_blocked`: ``Σ w Y(d)`` per vertex over the blocked rays,
  in the rays' order and in :func:`renderer.sh.sh_basis`'s float32
  arithmetic, as the numpy version summed them;
- :func:`spread`: a receiver's cast vertices' sums (of all its occluders)
  given to every vertex and smoothed, one sparse product (scipy's took
  0.3–0.5 ms a pair on the mug's 5,176 vertices, twice, for each occluder).
"""
from __future__ import annotations

import math

import numpy as np

from .numba_cache import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _cone_setup(p, n, centre, radius, axis, cos_max, live):  # pragma: no cover - compiled
    count = 0
    for i in range(p.shape[0]):
        tx, ty, tz = centre[0] - p[i, 0], centre[1] - p[i, 1], centre[2] - p[i, 2]
        dist = math.sqrt(tx * tx + ty * ty + tz * tz)
        if dist <= radius * 1.0001:           # inside the sphere: the whole hemisphere
            ax, ay, az = n[i, 0], n[i, 1], n[i, 2]
            sin_max, cos_m = 1.0, 0.0
        else:
            d = max(dist, 1e-9)
            ax, ay, az = tx / d, ty / d, tz / d
            sin_max = min(max(radius / d, 0.0), 1.0)
            cos_m = math.sqrt(1.0 - sin_max * sin_max)
        axis[i, 0], axis[i, 1], axis[i, 2] = np.float32(ax), np.float32(ay), np.float32(az)
        cos_max[i] = cos_m
        # the cone must reach above the vertex's tangent plane: n·axis > -sin(half-angle)
        if n[i, 0] * ax + n[i, 1] * ay + n[i, 2] * az > -sin_max:
            live[count] = i
            count += 1
    return count


def cone_setup(p: np.ndarray, n: np.ndarray, centre: np.ndarray, radius: float):
    """Each vertex's cone towards a sphere.

    Parameters
    ----------
    p, n : (P, 3) float64
        Vertex positions (world mm) and unit normals.
    centre : (3,) float64
        The sphere's centre (world mm).
    radius : float
        Its radius, mm.

    Returns
    -------
    axis : (P, 3) float32
        Unit cone axes: towards the centre, or the normal for a vertex inside the sphere.
    cos_max : (P,) float64
        Cosine of each cone's half-angle (0 inside the sphere: the hemisphere).
    live : (L,) int64
        The vertices whose cone reaches above their tangent plane, ascending.
    """
    count = len(p)
    axis = np.empty((count, 3), np.float32)
    cos_max = np.empty(count, np.float64)
    live = np.empty(count, np.int64)
    k = _cone_setup(np.ascontiguousarray(p, np.float64), np.ascontiguousarray(n, np.float64),
                    np.ascontiguousarray(centre, np.float64), float(radius), axis, cos_max, live)
    return axis, cos_max, live[:k]


@njit(inline="always")
def _ray_in_frame(origins, dirs, j, m, b, r):  # pragma: no cover - compiled
    """Ray ``j`` in the object's frame: origin ``m o + b``, direction ``R^T d``, as float32."""
    wx, wy, wz = origins[j, 0], origins[j, 1], origins[j, 2]
    ex, ey, ez = np.float64(dirs[j, 0]), np.float64(dirs[j, 1]), np.float64(dirs[j, 2])
    return (np.float32(m[0, 0] * wx + m[0, 1] * wy + m[0, 2] * wz + b[0]),
            np.float32(m[1, 0] * wx + m[1, 1] * wy + m[1, 2] * wz + b[1]),
            np.float32(m[2, 0] * wx + m[2, 1] * wy + m[2, 2] * wz + b[2]),
            np.float32(r[0, 0] * ex + r[1, 0] * ey + r[2, 0] * ez),
            np.float32(r[0, 1] * ex + r[1, 1] * ey + r[2, 1] * ez),
            np.float32(r[0, 2] * ex + r[1, 2] * ey + r[2, 2] * ez))


@njit(cache=True, nogil=True, error_model="numpy")
def _rays_in_frame(origins, dirs, rows, m, b, r, out):  # pragma: no cover - compiled
    for k in range(rows.shape[0]):
        ox, oy, oz, dx, dy, dz = _ray_in_frame(origins, dirs, rows[k], m, b, r)
        out[k, 0], out[k, 1], out[k, 2] = ox, oy, oz
        out[k, 3], out[k, 4], out[k, 5] = dx, dy, dz


def rays_in_frame(origins: np.ndarray, dirs: np.ndarray, world_to_object: np.ndarray, rotation: np.ndarray,
                  rows: np.ndarray | None = None) -> np.ndarray:
    """Rays of world ``origins`` (R, 3) float64 and ``dirs`` (R, 3) float32 in an object's frame.

    ``world_to_object`` (4, 4) and ``rotation`` (3, 3) are the placement's
    (:class:`renderer.placement.Placement`): origins go through the first,
    directions through the rotation's transpose (not rescaled: open3d takes
    any length).  ``rows`` (int64): only those rays, in that order; None: all of
    them.  Returns (len(rows), 6) float32, open3d's ray layout.
    """
    rows = np.arange(len(origins), dtype=np.int64) if rows is None else np.ascontiguousarray(rows, np.int64)
    out = np.empty((len(rows), 6), np.float32)
    _rays_in_frame(origins, dirs, rows,
                   np.ascontiguousarray(world_to_object[:3, :3], np.float64),
                   np.ascontiguousarray(world_to_object[:3, 3], np.float64),
                   np.ascontiguousarray(rotation, np.float64), out)
    return out


@njit(inline="always")
def _slab(o, d, lo, hi, t0, t1):  # pragma: no cover - compiled
    """The ray's interval [t0, t1] clipped to one slab (empty: t0 > t1)."""
    if d == 0.0:
        if o < lo or o > hi:
            return np.inf, t1
        return t0, t1
    ta, tb = (lo - o) / d, (hi - o) / d
    return max(t0, min(ta, tb)), min(t1, max(ta, tb))


@njit(cache=True, nogil=True, error_model="numpy")
def _rays_to_cast(origins, dirs, m, b, r, lo, hi, ball, ball_r2, out, rows, hit):  # pragma: no cover - compiled
    count = 0
    for j in range(origins.shape[0]):
        ox, oy, oz, dx, dy, dz = _ray_in_frame(origins, dirs, j, m, b, r)    # the floats open3d would get
        t0, t1 = _slab(np.float64(ox), np.float64(dx), lo[0], hi[0], 0.0, np.inf)     # the box, t >= 0
        t0, t1 = _slab(np.float64(oy), np.float64(dy), lo[1], hi[1], t0, t1)
        t0, t1 = _slab(np.float64(oz), np.float64(dz), lo[2], hi[2], t0, t1)
        through = False
        if ball_r2 > 0.0:       # through the inner ball: into the solid, so through its surface
            cx, cy, cz = ball[0] - ox, ball[1] - oy, ball[2] - oz
            along = cx * dx + cy * dy + cz * dz
            gap = cx * cx + cy * cy + cz * cz - ball_r2
            through = gap < 0.0 or (along > 0.0 and along * along > gap * (dx * dx + dy * dy + dz * dz))
        hit[j] = through
        if t0 <= t1 and not through:        # Embree must answer
            out[count, 0], out[count, 1], out[count, 2] = ox, oy, oz
            out[count, 3], out[count, 4], out[count, 5] = dx, dy, dz
            rows[count] = j
            count += 1
    return count


def rays_to_cast(origins: np.ndarray, dirs: np.ndarray, world_to_object: np.ndarray, rotation: np.ndarray,
                 volume) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The occluder test's rays in its frame (:func:`rays_in_frame`), less those whose answer is known.

    Parameters
    ----------
    origins : (R, 3) float64
        World origins, mm.
    dirs : (R, 3) float32
        World directions.
    world_to_object : (4, 4) float, rotation : (3, 3) float
        The occluder's placement (:class:`renderer.placement.Placement`).
    volume : tuple
        ``(lo, hi, centre, radius)`` (object frame, mm; :func:`renderer.multi_object._cull_volume`):
        a box holding every triangle, and a ball inside the solid (radius 0: none, the mesh
        is not closed).  A ray that misses the box (for ``t >= 0``) misses the mesh; one that
        passes through the ball, or starts in it, enters the solid or is inside it, so it
        crosses the surface.

    Returns
    -------
    rays : (C, 6) float32
        The rays still to cast, open3d's layout, in their order (the same floats as
        :func:`rays_in_frame`'s).
    rows : (C,) int64
        Their indices among the R rays.
    hit : (R,) bool
        The known answers; the ``rows`` entries are the caller's to fill.
    """
    lo, hi, centre, radius = volume
    out = np.empty((len(origins), 6), np.float32)
    rows = np.empty(len(origins), np.int64)
    hit = np.empty(len(origins), np.bool_)
    count = _rays_to_cast(origins, dirs, np.ascontiguousarray(world_to_object[:3, :3], np.float64),
                          np.ascontiguousarray(world_to_object[:3, 3], np.float64),
                          np.ascontiguousarray(rotation, np.float64), np.asarray(lo, np.float64),
                          np.asarray(hi, np.float64), np.asarray(centre, np.float64), float(radius) ** 2,
                          out, rows, hit)
    return out[:count], rows[:count], hit


@njit(cache=True, nogil=True, error_model="numpy")
def _self_candidates(hit, vertex, safe, out):  # pragma: no cover - compiled
    count = 0
    for j in range(hit.shape[0]):
        if hit[j] and not safe[vertex[j]]:
            out[count] = j
            count += 1
    return count


def self_candidates(hit: np.ndarray, vertex: np.ndarray, safe: np.ndarray) -> np.ndarray:
    """The rays (ascending indices, int64) that ``hit`` (R,) bool the occluder from a vertex
    (``vertex`` (R,) int64) that is not ``safe`` (P,) bool from its own mesh."""
    out = np.empty(len(hit), np.int64)
    return out[:_self_candidates(hit, vertex, safe, out)]


@njit(cache=True, nogil=True, error_model="numpy")
def _accumulate_blocked(hit, vertex, safe, self_blocked, dirs, weight, cast):  # pragma: no cover - compiled
    c0, c1, c2 = np.float32(0.282095), np.float32(0.488603), np.float32(1.092548)
    c6, c8 = np.float32(0.315392), np.float32(0.546274)
    three, one = np.float32(3.0), np.float32(1.0)
    k = 0               # the next ray of the self test (self_candidates' order)
    blocked = 0
    for j in range(hit.shape[0]):
        if not hit[j]:
            continue
        i = vertex[j]
        if not safe[i]:
            k += 1
            if self_blocked[k - 1]:
                continue            # self-occlusion is already in the object's own transfer
        x, y, z = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        w = weight[j]
        cast[i, 0] += np.float64(c0) * w
        cast[i, 1] += np.float64(c1 * y) * w
        cast[i, 2] += np.float64(c1 * z) * w
        cast[i, 3] += np.float64(c1 * x) * w
        cast[i, 4] += np.float64(c2 * x * y) * w
        cast[i, 5] += np.float64(c2 * y * z) * w
        cast[i, 6] += np.float64(c6 * (three * z * z - one)) * w
        cast[i, 7] += np.float64(c2 * x * z) * w
        cast[i, 8] += np.float64(c8 * (x * x - y * y)) * w
        blocked += 1
    return blocked


def accumulate_blocked(hit: np.ndarray, vertex: np.ndarray, safe: np.ndarray, self_blocked: np.ndarray,
                       dirs: np.ndarray, weight: np.ndarray, count: int) -> tuple[np.ndarray, int]:
    """``Σ_rays w Y(d)`` per vertex over the rays that hit the occluder and not the receiver.

    Parameters
    ----------
    hit : (R,) bool
        The rays that hit the occluder.
    vertex : (R,) int64
        Each ray's vertex (row of the result).
    safe : (P,) bool
        Vertices whose rays cannot hit their own mesh (no self test was cast).
    self_blocked : (S,) bool
        The self test of :func:`self_candidates`' rays, in their order.
    dirs : (R, 3) float32
        Unit world directions.
    weight : (R,) float64
        ``max(0, n·d) Ω / (π S)``.
    count : int
        P, the number of vertices.

    Returns
    -------
    ((P, 9) float64, int)
        The world-basis sums and how many rays were blocked.
    """
    cast = np.zeros((count, 9), np.float64)
    blocked = _accumulate_blocked(hit, vertex, safe, np.ascontiguousarray(self_blocked, np.bool_),
                                  dirs, weight, cast)
    return cast, blocked


@njit(cache=True, nogil=True, error_model="numpy")
def _spread(indptr, indices, data, cast, out):  # pragma: no cover - compiled
    k = cast.shape[1]
    acc = np.empty(k, np.float64)
    for i in range(out.shape[0]):
        acc[:] = 0.0
        for j in range(indptr[i], indptr[i + 1]):
            c = indices[j]
            w = data[j]
            for a in range(k):
                acc[a] += w * cast[c, a]
        for a in range(k):
            out[i, a] = np.float32(acc[a])


def spread(matrix, cast: np.ndarray) -> np.ndarray:
    """``matrix @ cast`` in float32: the cast vertices' values given to every vertex.

    Parameters
    ----------
    matrix : scipy.sparse.csr_matrix, (N, P) float64
        Rows: the receiver's vertices; columns: its cast vertices
        (:func:`renderer.multi_object._spreading`).
    cast : (P, 9) float64
        Per cast vertex, ``Σ w Y(d)`` over its blocked rays (world basis).

    Returns
    -------
    (N, 9) float32
        Summed in float64 in each row's stored order, rounded once.
    """
    out = np.empty((matrix.shape[0], cast.shape[1]), np.float32)
    _spread(matrix.indptr, matrix.indices, matrix.data, np.ascontiguousarray(cast, np.float64), out)
    return out

"""PRT precomputation (paper 3.3, Eq. 7-12): per-vertex shadowed diffuse
transfer, the floor's diffuse-shadow numerator field and the per-vertex
transfer of the light the floor bounces back to the object, all in the
object's own frame.

Frames and units: the object frame is right-handed, Z up, millimetres, the
floor is the infinite plane z = 0 and the object stands on it (lowest point at
z = 0).  An object placed with yaw ``+yaw`` about +Z (SPEC section 1) sees the
world lighting rotated by ``-yaw``: use :func:`object_frame_lighting` for the
lighting and :func:`world_to_object_xy` for floor points.

Integrals (``Y_i`` the real SH basis of :mod:`renderer.sh`):

- vertex transfer ``T_i(v) = ∫ Y_i(ω) max(0, n·ω)/π V(v, ω) dω`` with
  ``V = 0`` where the ray from ``v`` hits the mesh or goes below the floor, so
  a white Lambertian vertex under lighting ``c`` leaves with radiance
  ``Σ c_i T_i``;
- floor numerator ``N_i(x) = ∫_{z>0} Y_i(ω) cosθ/π S_F(x, ω) dω`` with
  ``S_F = 1`` where the ray from floor point ``x`` hits the object; the raw
  diffuse shadow is ``S_diff = Σ c_i N_i / Σ c_i d_i`` (Eq. 11) with ``d`` =
  :data:`renderer.sh.FLOOR_DENOMINATOR`;
- floor-bounce transfer (unit floor albedo)
  ``T^b_i(v) = ∫_{ω_z<0} (d_i − N_i(p(v, ω))) max(0, n·ω)/π V(v, ω) dω``,
  ``p`` the point where the ray from ``v`` meets the floor: a Lambertian
  floor of albedo ρ under lighting ``c`` sends ``ρ Σ c_i (d_i − N_i(p))``
  (its irradiance / π times ρ, the object's shadow on it included), so a
  white Lambertian vertex leaves with ``Σ c_i (T_i + ρ T^b_i)``, still
  linear in ``c``.  Only this first bounce is kept: the floor's radiance is
  its direct lighting, without the light the object sends down to it and
  back (object → floor → object: one more bounce off the object, a factor
  of its albedo and of the small solid angle the lit floor under it
  subtends, where the object's own shadow already darkens the floor); the
  object's own inter-reflection is not in ``T`` either.  Against Mitsuba 3
  (``tools/mitsuba_object_check.py``: the bundled sphere and teapot, albedo
  0.8, on a Lambertian floor of albedo 0.5 under a soft sky) the paths
  beyond one bounce add 0.6 % (sphere) and 2.2 % (teapot, half of it its
  own inter-reflection) to the object's mean brightness, while the first
  bounce adds 25 % and 19 %; with it the colour layer is within 0.2 % and
  2.1 % of Mitsuba's first-bounce rendering (19.5 % and 18 % too dark
  without it).

All three are estimated with open3d's Embree ray casting (``test_occlusions``) on
a rank-1 (golden-ratio) lattice of directions with a random Cranley-Patterson
shift per vertex / floor point, so neighbouring points do not share one
direction set (no banding) and each estimate is stratified.  A floor point
samples only the box in (azimuth, elevation) that can hold the object (its
footprint's azimuth range, elevations up to ``atan(z_max / distance)``),
cosine-weighted: all samples go where the object can be, which keeps the
relative error of faint, far shadows small; points that can only hold faint
shadows get fewer samples.  The floor bounce reuses the vertex rays: those
pointing below the horizon that miss the mesh look ``N`` up in the floor
field (:class:`ShadowField`) where they meet the floor, so the field is
computed first.

The floor field (:class:`ShadowField`) is a coarse grid over the whole extent
refined where the shadow changes fast (next to the object, at its contact
with the floor, along walls rising from it): cells whose bilinear error,
estimated from second differences of the ray-cast nodes under a set of probe
lightings, exceeds a tolerance are split in four, level after level, and
their new nodes ray cast.  Floor inside the object's solid base (every
direction blocked: no camera sees it) takes the field of the visible floor
next to it, extrapolated, so that it does not blur the contact shadow.

Progress and cancellation: :func:`compute` takes ``progress(fraction,
stage)``, called before the work and between ray-casting batches (about a
million rays, a fraction of a second each) with a fraction that never goes
down and ends at 1.0 (``"done"``).  The callback may raise, e.g.
:class:`renderer.cancel.Cancelled`, to stop the precomputation there: the
exception leaves :func:`compute` unchanged and nothing is returned (so
nothing is cached).  The fractions follow the work roughly: the floor field
takes 0 to 0.9 (its coarse grid to 0.25, then each refinement level its
share of what is left, as if the levels still to come, within the node
budget, cast as many nodes as it does), the vertex transfer and bounce 0.9
to 1.  On the bundled teapot the fraction is within about 0.15 of the share
of the time spent.

The disk cache (:func:`renderer.prt_cache.precompute`) and the benchmark
are in :mod:`renderer.prt_cache`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import InputError
from .sh import COSINE_LOBE, FLOOR_DENOMINATOR, SH_BAND, SH_COUNT, sh_basis, sh_rotation_matrix

#: Version of the precomputation; bump it whenever results would change.
PRT_VERSION = 3

#: Default sample counts and floor-grid settings.
DEFAULT_VERTEX_SAMPLES = 256
DEFAULT_FLOOR_SAMPLES = 2048
DEFAULT_GRID_SIZE = 80
DEFAULT_GRID_MARGIN = 3.0

# Rays per open3d call: large enough to keep Embree busy, small enough that
# the arrays of one batch stay around 60 MB.
_RAYS_PER_BATCH = 1 << 20
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


#: ``progress(fraction, stage)`` of :func:`compute`.
ProgressFn = Callable[[float, str], None]
#: Where each part of :func:`compute` ends on the progress scale.
_COARSE_END, _FIELD_END = 0.25, 0.9


class _Progress:
    """Maps the parts of the work onto [0, 1] and calls the user's callback
    with a fraction that never decreases.  ``tick(done, total)`` reports
    within the current span."""

    def __init__(self, callback: ProgressFn | None) -> None:
        self.callback = callback
        self.last = 0.0
        self.lo, self.hi, self.stage = 0.0, 0.0, ""

    def span(self, lo: float, hi: float, stage: str) -> None:
        self.lo, self.hi, self.stage = lo, hi, stage
        self.report(lo, stage)

    def tick(self, done: int, total: int) -> None:
        self.report(self.lo + (self.hi - self.lo) * (done / max(total, 1)), self.stage)

    def report(self, fraction: float, stage: str) -> None:
        self.last = max(self.last, min(1.0, float(fraction)))
        if self.callback is not None:
            self.callback(self.last, stage)


# ---------------------------------------------------------------- inputs ----

def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InputError(f"vertices: expected shape (N, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InputError(f"faces: expected shape (F, 3), got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"faces: expected integer vertex indices, got {f.dtype}")
    v = np.ascontiguousarray(v, dtype=np.float32)
    if not np.all(np.isfinite(v)):
        raise InputError("vertices: contain NaN or infinite coordinates")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(f"faces: indices must lie in [0, {v.shape[0] - 1}], got [{f.min()}, {f.max()}]")
    f = np.ascontiguousarray(f, dtype=np.int32)
    size = float(np.ptp(v, axis=0).max())
    if v[:, 2].min() < -1e-3 * size:
        raise InputError(f"vertices: the object must stand on the floor z = 0 "
                         f"(lowest point at z = 0), its lowest z is {v[:, 2].min():.6g} mm")
    return v, f


def _epsilon(vertices: np.ndarray) -> float:
    """Ray offset in mm, relative to the object's size (float32 safe)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    return max(1e-4 * diag, 1e-6)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals.

    Parameters
    ----------
    vertices : (N, 3) float array
        Positions in mm, any frame.
    faces : (F, 3) int array
        Counter-clockwise (outward) vertex indices.

    Returns
    -------
    (N, 3) float32
        Unit normals, the sum of the adjacent faces' normals weighted by their
        areas.  Vertices no face uses (or whose faces are all degenerate) get
        +Z.
    """
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    # The cross product's length is twice the face area: area weighting for free.
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    idx = f.reshape(-1)
    acc = np.stack([np.bincount(idx, weights=np.repeat(fn[:, k], 3), minlength=len(v))
                    for k in range(3)], axis=1)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    out = np.where(length > 0, acc / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


# -------------------------------------------------------------- sampling ----

def _make_scene(vertices: np.ndarray, faces: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices, dtype=o3d.core.float32),
                        o3d.core.Tensor(faces.astype(np.uint32), dtype=o3d.core.uint32))
    # Embree builds its BVH on the first query: do it here, not in a timed stage.
    scene.test_occlusions(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], dtype=np.float32)))
    return scene


def _sh_quadratic_form() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The order-3 basis as polynomials ``Y_i(d) = a_i + b_i·d + dᵀ C_i d``.

    Read off :func:`renderer.sh.sh_basis` (each Y_i is a quadratic polynomial
    of the direction), so that ``Σ_s w_s Y_i(d_s)`` needs only the weighted
    moments of the directions.  Returns a (9,), b (3, 9), C (3, 3, 9).
    """
    e = np.eye(3)
    a = sh_basis(np.zeros(3))
    plus, minus = sh_basis(e), sh_basis(-e)
    b = 0.5 * (plus - minus)
    c = np.zeros((3, 3, SH_COUNT))
    for k in range(3):
        c[k, k] = 0.5 * (plus[k] + minus[k]) - a
    for k in range(3):
        for j in range(k + 1, 3):
            both = sh_basis(e[k] + e[j])
            c[k, j] = c[j, k] = 0.5 * (both - a - b[k] - b[j] - c[k, k] - c[j, j])
    return a, b, c


_SH_A, _SH_B, _SH_C = _sh_quadratic_form()


def _weighted_basis(w: np.ndarray, d: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """``Σ_s w[p, s] Y_i(d[p, s])`` for (P, S) weights and direction components: (P, 9) float64."""
    wd = [w * dk for dk in d]
    m0 = w.sum(axis=1, dtype=np.float64)
    out = m0[:, None] * _SH_A[None, :]
    for k in range(3):
        out += wd[k].sum(axis=1, dtype=np.float64)[:, None] * _SH_B[k][None, :]
        for j in range(k, 3):
            mkj = np.einsum("ps,ps->p", wd[k], d[j]).astype(np.float64)
            out += mkj[:, None] * (_SH_C[k, j] if j == k else 2.0 * _SH_C[k, j])[None, :]
    return out


def _lattice(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Rank-1 (golden-ratio) lattice in the unit square: u1, u2 (S,) float32.

    Ordered row by row in u1 with alternating direction in u2, so that
    consecutive rays of one point are close (Embree runs faster on coherent
    rays).
    """
    k = np.arange(samples, dtype=np.float64)
    u1 = (k + 0.5) / samples
    u2 = np.mod(k * _GOLDEN, 1.0)
    rows = max(1, int(round(math.sqrt(samples))))
    band = np.floor(u1 * rows)
    order = np.lexsort((np.where(band % 2 == 0, u2, -u2), band))
    return u1[order].astype(np.float32), u2[order].astype(np.float32)


def _frames(axis: np.ndarray, spin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangents (t, b) of unit axes (P, 3), turned by ``spin`` (P,) rad about the axis.

    Branchless basis of Duff et al. (2017); the per-point spin is the
    Cranley-Patterson shift of the lattice's azimuth.
    """
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    bb = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * bb, -sign * x], axis=-1)
    b = np.stack([bb, sign + y * y * a, -y], axis=-1)
    cs, sn = np.cos(spin)[:, None], np.sin(spin)[:, None]
    return cs * t + sn * b, cs * b - sn * t


def _directions(axis, spin, cos_t, sin_t, cphi, sphi):
    """World directions as three contiguous (P, S) float32 arrays.

    ``axis`` (P, 3) unit, ``spin`` (P,) rad, ``cos_t``/``sin_t`` (P, S) polar
    angle about the axis, ``cphi``/``sphi`` (S,) lattice azimuth.
    """
    t, b = _frames(axis.astype(np.float64), spin)
    lx, ly = sin_t * cphi[None, :], sin_t * sphi[None, :]
    t, b, axis = t.astype(np.float32), b.astype(np.float32), axis.astype(np.float32)
    return tuple(lx * t[:, k, None] + ly * b[:, k, None] + cos_t * axis[:, k, None] for k in range(3))


def _occluded(scene, origins: np.ndarray, d, below_z: float, downward: bool = False) -> np.ndarray:
    """(P, S) bool: does the ray from origin (P, 3) along d hit the mesh.

    Rays pointing below the horizon (d_z < 0, or d_z <= 0 unless
    ``downward``) are moved below the whole scene (origin z = ``below_z``)
    so Embree rejects them at once; their answer is never used.  With
    ``downward`` the rays with d_z < 0 are cast from their origin too: the
    mesh lies above the floor, so such a ray hits it, if at all, before it
    reaches the floor.
    """
    import open3d as o3d

    p, s = d[0].shape
    rays = np.empty((p, s, 6), dtype=np.float32)
    rays[..., 0] = origins[:, 0, None]
    rays[..., 1] = origins[:, 1, None]
    cast = (d[2] != 0) if downward else (d[2] > 0)
    rays[..., 2] = np.where(cast, np.float32(origins[:, 2, None]), np.float32(below_z))
    for k in range(3):
        rays[..., 3 + k] = d[k]
    return scene.test_occlusions(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6))).numpy().reshape(p, s)


def _shifts(count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-point Cranley-Patterson shifts: of u1 (P, 1) float32 and of the azimuth (P,) rad."""
    shift = rng.random((count, 2))
    return shift[:, :1].astype(np.float32), 2.0 * np.pi * shift[:, 1]


def _wrapped_shift(u: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(P, S) float32: lattice coordinate u (S,) plus per-point shift (P, 1), modulo 1."""
    out = u[None, :] + shift
    out -= (out >= 1.0).astype(np.float32)
    return out


def _batches(count: int, samples: int):
    step = max(1, _RAYS_PER_BATCH // max(samples, 1))
    for start in range(0, count, step):
        yield slice(start, min(count, start + step))


def _check_samples(samples: int, name: str) -> int:
    if int(samples) != samples or samples < 1:
        raise InputError(f"{name}: expected a positive integer sample count, got {samples!r}")
    return int(samples)


def _below_scene(v: np.ndarray) -> float:
    return float(v[:, 2].min() - 10.0 * np.linalg.norm(np.ptp(v, axis=0)) - 1.0)


# ------------------------------------------------------- vertex transfer ----

def _vertex_transfer(scene, v, n, samples, rng, eps, field: ShadowField | None = None,
                     stats: dict | None = None, tick: Callable[[int, int], None] | None = None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertex transfer (N, 9) float32 and, given the floor ``field``, the floor bounce (N, 9) float32.

    Both from the same cosine-weighted rays (the transfer does not depend
    on whether the bounce is computed).  ``stats`` gets ``bounce_s``: the
    seconds spent on the floor lookups and sums.
    """
    out = np.empty((len(v), SH_COUNT), dtype=np.float32)
    bounce = None if field is None else np.empty((len(v), SH_COUNT), dtype=np.float32)
    u1, u2 = _lattice(samples)
    phi = 2.0 * np.pi * u2.astype(np.float64)
    cphi, sphi = np.cos(phi).astype(np.float32), np.sin(phi).astype(np.float32)
    s1, spin = _shifts(len(v), rng)
    below = _below_scene(v)
    lookup_s = 0.0
    for sl in _batches(len(v), samples):
        u = _wrapped_shift(u1, s1[sl])
        # Cosine-weighted hemisphere (pdf cosθ/π): the estimator is a plain mean.
        d = _directions(n[sl], spin[sl], np.sqrt(1.0 - u), np.sqrt(u), cphi, sphi)
        hit = _occluded(scene, v[sl] + eps * n[sl], d, below, downward=field is not None)
        vis = ((d[2] > 0) & ~hit).astype(np.float32)
        out[sl] = _weighted_basis(vis, d) / samples
        if field is not None:
            t = time.perf_counter()
            bounce[sl] = _bounce_sums(field, v[sl], d, (d[2] < 0) & ~hit) / samples
            lookup_s += time.perf_counter() - t
        if tick is not None:
            tick(sl.stop, len(v))
    if stats is not None:
        stats["bounce_s"] = lookup_s
    return out, bounce


def _bounce_sums(field: ShadowField, v: np.ndarray, d, floor_ray: np.ndarray) -> np.ndarray:
    """``Σ_s [floor_ray] (d − N(p_s))`` per vertex: (P, 9) float64.

    ``v`` (P, 3) vertices (mm, object frame), ``d`` the three (P, S)
    direction components, ``floor_ray`` (P, S) bool: the rays that reach
    the floor, at ``p_s = v + (v_z / −d_z) d`` (``v_z`` clamped at 0).
    """
    count = floor_ray.sum(axis=1)
    out = count[:, None].astype(np.float64) * FLOOR_DENOMINATOR[None, :]
    if not count.any():
        return out
    # Boolean selection is row-major: the rays come grouped by vertex, in order.
    dx, dy, dz = (dk[floor_ray] for dk in d)
    vx, vy, vz = (np.repeat(v[:, k], count) for k in range(3))
    t = np.maximum(vz, np.float32(0.0)) / -dz
    pts = np.empty((len(t), 2))
    pts[:, 0] = vx + t * dx
    pts[:, 1] = vy + t * dy
    numer = field.sample(pts)                      # (K, 9) float32, 0 beyond the field
    have = count > 0
    starts = (np.cumsum(count) - count)[have]
    out[have] -= np.add.reduceat(numer, starts, axis=0, dtype=np.float64)
    return out


def vertex_transfer(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
                    samples: int = DEFAULT_VERTEX_SAMPLES, seed: int = 0) -> np.ndarray:
    """Shadowed diffuse transfer vector of every vertex.

    ``T_i(v) = ∫ Y_i(ω) max(0, n·ω)/π V(v, ω) dω``; ``V = 0`` where the ray
    from ``v`` (offset along ``n`` by 1e-4 of the bounding-box diagonal) hits
    the mesh or points below the floor (ω_z < 0).  The outgoing radiance of a
    white Lambertian vertex under lighting ``c`` is ``Σ c_i T_i``.

    Parameters
    ----------
    vertices : (N, 3) float array
        Positions in mm in the object frame (Z up, standing on z = 0).
    faces : (F, 3) int array
        Triangles (vertex indices).
    normals : (N, 3) float array, optional
        Vertex normals in the object frame (normalised here); area-weighted
        face normals (:func:`vertex_normals`) when omitted.
    samples : int
        Cosine-weighted hemisphere directions per vertex (stratified lattice,
        shifted randomly per vertex).
    seed : int
        Seed of the per-vertex lattice shifts (results are deterministic).

    Returns
    -------
    (N, 9) float32
        Transfer coefficients, SH index ``i = l(l+1)+m`` (object frame).
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    n = vertex_normals(v, f) if normals is None else _unit_normals(normals, len(v))
    return _vertex_transfer(_make_scene(v, f), v, n, samples, np.random.default_rng(seed), _epsilon(v))[0]


def floor_bounce_transfer(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
                          field: ShadowField | None = None, samples: int = DEFAULT_VERTEX_SAMPLES,
                          seed: int = 0) -> np.ndarray:
    """Floor-bounce transfer of every vertex, for a floor of unit albedo.

    ``T^b_i(v) = ∫_{ω_z<0} (d_i − N_i(p)) max(0, n·ω)/π V(v, ω) dω``: the
    rays from ``v`` that go below the horizon without hitting the mesh meet
    the floor at ``p``; a Lambertian floor of albedo ρ lit by ``c`` sends
    ``ρ Σ c_i (d_i − N_i(p))`` back (``d`` =
    :data:`renderer.sh.FLOOR_DENOMINATOR`, ``N`` the object's shadow
    numerator, so the object's shadow darkens the bounce).  A white
    Lambertian vertex on a floor of albedo ρ leaves with
    ``Σ c_i (T_i + ρ T^b_i)``.  First bounce only (see the module notes).

    Parameters
    ----------
    vertices, faces, normals : as in :func:`vertex_transfer`
    field : ShadowField, optional
        The object's floor shadow-numerator field (object frame);
        :func:`shadow_field` with its defaults when omitted.
    samples, seed : as in :func:`vertex_transfer`
        The same ``samples`` and ``seed`` give the same rays as
        :func:`vertex_transfer`.

    Returns
    -------
    (N, 9) float32
        Coefficients in the object-frame SH basis, index ``i = l(l+1)+m``;
        dimensionless (radiance per unit lighting coefficient per unit floor
        albedo).
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    n = vertex_normals(v, f) if normals is None else _unit_normals(normals, len(v))
    if field is None:
        field = shadow_field(v, f)
    elif not isinstance(field, ShadowField):
        raise InputError(f"field: expected a ShadowField, got {type(field).__name__}")
    return _vertex_transfer(_make_scene(v, f), v, n, samples, np.random.default_rng(seed), _epsilon(v),
                            field)[1]


def _unit_normals(normals, count: int) -> np.ndarray:
    n = np.asarray(normals, dtype=np.float32)
    if n.shape != (count, 3):
        raise InputError(f"normals: expected shape ({count}, 3), got {n.shape}")
    length = np.linalg.norm(n, axis=1, keepdims=True)
    if not np.all(np.isfinite(length)) or np.any(length == 0):
        raise InputError("normals: contain zero-length or non-finite vectors")
    return n / length


# ---------------------------------------------------------- floor shadow ----

def _footprint_polygon(v: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex polygon (H, 2) holding the object's floor footprint, mm."""
    from scipy.spatial import ConvexHull, QhullError

    xy = v[:, :2].astype(np.float64)
    try:
        hull = ConvexHull(xy)
        return xy[hull.vertices]
    except (QhullError, ValueError):
        # Flat footprint (all vertices on a line or one point): its bounding box, padded.
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = 1e-3 * max(float(np.ptp(v, axis=0).max()), 1e-3)
        lo, hi = lo - pad, hi + pad
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def _sky_boxes(poly: np.ndarray, z_max: float, pts: np.ndarray):
    """Per floor point, a box in (azimuth, elevation) holding every direction to the object.

    Any object point lies over the footprint's convex hull and at most
    ``z_max`` high, so seen from ``x`` its azimuth lies within the hull's
    azimuth range and its elevation below ``atan(z_max / ρ)``, ρ the
    distance from ``x`` to the hull.  Points over the hull get the whole
    hemisphere.  Returns azimuth start and width (P,) rad, and
    ``cos² e_max`` (P,) (the box spans sin²θ in [cos² e_max, 1], θ polar).
    """
    a, b = poly, np.roll(poly, -1, axis=0)
    edge = b - a
    rel = pts[:, None, :] - a[None, :, :]
    # Counter-clockwise polygon: outside iff on the right of some edge.
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    outside = np.any(cross < 0, axis=1)
    t = np.clip(np.einsum("phk,hk->ph", rel, edge) / np.maximum(np.einsum("hk,hk->h", edge, edge), 1e-30),
                0.0, 1.0)
    rho = np.sqrt(np.min(np.sum((rel - t[..., None] * edge[None]) ** 2, axis=-1), axis=1))
    centre = poly.mean(axis=0)
    phi_c = np.arctan2(centre[1] - pts[:, 1], centre[0] - pts[:, 0])
    phi_v = np.arctan2(poly[None, :, 1] - pts[:, None, 1], poly[None, :, 0] - pts[:, None, 0])
    dphi = np.mod(phi_v - phi_c[:, None] + np.pi, 2.0 * np.pi) - np.pi
    margin = 1e-4
    start = np.where(outside, phi_c + dphi.min(axis=1) - margin, 0.0)
    width = np.where(outside, np.minimum(2.0 * np.pi, np.ptp(dphi, axis=1) + 2 * margin), 2.0 * np.pi)
    e_max = np.where(outside & (rho > 0), np.minimum(0.5 * np.pi, np.arctan2(z_max, rho) + margin), 0.5 * np.pi)
    return start, width, np.cos(e_max) ** 2


#: Sample tiers of the floor: a point whose sky box carries at least this
#: much cosine weight (the deepest shadow an ambient light could leave there)
#: gets this fraction of the samples.  Under the lightings of the accuracy
#: criterion no point with ``W < 0.03`` was seen to hold a shadow deeper than
#: 0.05; the tiers above it keep the relative noise near 1 % at worst.
_FLOOR_TIERS = ((0.1, 1.0), (0.03, 0.5), (0.01, 0.125), (0.0, 0.03125))
_MIN_FLOOR_SAMPLES = 32


def _floor_coefficients(scene, v, points_xy, samples, rng, eps, tick: Callable[[int, int], None] | None = None
                        ) -> tuple[np.ndarray, np.ndarray, int]:
    """Numerators at floor points (P, 2): (P, 9) float32, ``enclosed`` (P,) bool and the directions sampled.

    ``enclosed`` marks points where every sampled direction of the whole
    hemisphere hits the object: floor covered by the object in every
    direction (inside its solid base, or sealed under it), which no camera
    above the floor can see.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    origins = np.concatenate([pts, np.full((len(pts), 1), eps)], axis=1)
    poly = _footprint_polygon(v)
    step = max(1, (1 << 20) // len(poly))
    boxes = [_sky_boxes(poly, float(v[:, 2].max()), pts[i:i + step]) for i in range(0, len(pts), step)]
    start, width, cos2_lo = (np.concatenate(part) for part in zip(*boxes))
    # Cosine-weighted hemisphere sampling restricted to the box: sin²θ uniform
    # in [cos² e_max, 1], azimuth uniform; every sample weighs the box's weight.
    box_weight = width / (2.0 * np.pi) * (1.0 - cos2_lo)
    per_point = np.empty(len(pts), dtype=np.int64)
    for low, fraction in reversed(_FLOOR_TIERS):
        per_point[box_weight >= low] = max(min(samples, _MIN_FLOOR_SAMPLES), int(round(samples * fraction)))
    out = np.empty((len(pts), SH_COUNT), dtype=np.float32)
    enclosed = np.zeros(len(pts), dtype=bool)
    shift = rng.random((len(pts), 2)).astype(np.float32)
    below = _below_scene(v)
    total, done = int(per_point.sum()), 0
    for count in np.unique(per_point):
        group = np.nonzero(per_point == count)[0]
        u1, u2 = _lattice(int(count))
        for sl in _batches(len(group), int(count)):
            idx = group[sl]
            a = _wrapped_shift(u1, shift[idx, :1])
            b = _wrapped_shift(u2, shift[idx, 1:])
            lo = cos2_lo[idx, None].astype(np.float32)
            sin2 = lo + a * (1.0 - lo)
            sin_t = np.sqrt(sin2)
            phi = start[idx, None].astype(np.float32) + b * width[idx, None].astype(np.float32)
            d = (sin_t * np.cos(phi), sin_t * np.sin(phi), np.sqrt(np.maximum(np.float32(0.0), 1.0 - sin2)))
            hit = _occluded(scene, origins[idx], d, below)
            enclosed[idx] = hit.all(axis=1) & (box_weight[idx] > 1.0 - 1e-9)   # whole hemisphere sampled
            out[idx] = _weighted_basis(hit.astype(np.float32), d) * (box_weight[idx, None] / count)
            done += len(idx) * int(count)
            if tick is not None:
                tick(done, total)
    return out, enclosed, int(per_point.sum())


def floor_shadow_coefficients(vertices: np.ndarray, faces: np.ndarray, points_xy: np.ndarray, *,
                              samples: int = DEFAULT_FLOOR_SAMPLES, seed: int = 0) -> np.ndarray:
    """Diffuse-shadow numerator coefficients at given floor points.

    ``N_i(x) = ∫_{z>0} Y_i(ω) cosθ/π S_F(x, ω) dω`` with ``S_F = 1`` where
    the ray from ``x`` (lifted to z = 1e-4 of the bounding-box diagonal) hits
    the object.  ``S_diff = Σ c_i N_i / Σ c_i d_i`` (Eq. 11).

    Parameters
    ----------
    vertices, faces : as in :func:`vertex_transfer`
        The object in its own frame (mm, standing on z = 0).
    points_xy : (..., 2) float array
        Floor points (x, y) in mm in the object frame.
    samples : int
        Directions for points that can hold a deep shadow, cosine-weighted
        within the point's sky box (see the module notes), stratified and
        shifted per point.  Points whose box carries little cosine weight
        ``W`` (so little shadow: ``N_0 ≤ Y_0 W``) get fewer: ``W ≥ 0.1`` →
        all, ``≥ 0.03`` → 1/2, ``≥ 0.01`` → 1/8, else 1/32 (at least 32).
        With the default 2048 the raw shadow ``S_diff`` is within 0.26 %
        rms, 1.2 % at worst, of a brute-force reference where it exceeds
        0.05 (2600 points around the test object of tests/test_prt.py, 3
        lightings).
    seed : int
        Seed of the per-point lattice shifts.

    Returns
    -------
    (..., 9) float32
        ``N_i`` per point (object frame).
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.shape[-1:] != (2,):
        raise InputError(f"points_xy: expected shape (..., 2), got {pts.shape}")
    out, _, _ = _floor_coefficients(_make_scene(v, f), v, pts, samples, np.random.default_rng(seed), _epsilon(v))
    return out.reshape(pts.shape[:-1] + (SH_COUNT,))


def _lerp(table: np.ndarray, width: int, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Bilinear lookup in a flattened (rows * width, 9) node table at continuous indices (P,): (P, 9) float32.

    Indices must lie in [0, width - 1] and [0, rows - 1]; the last row and
    column are reached with weight 1 on the previous cell.
    """
    rows = table.shape[0] // width
    x0 = np.minimum(fx.astype(np.intp), width - 2)
    y0 = np.minimum(fy.astype(np.intp), rows - 2)
    ax = (fx - x0).astype(np.float32)[:, None]
    ay = (fy - y0).astype(np.float32)[:, None]
    i = y0 * width + x0
    c00, c01 = np.take(table, i, axis=0), np.take(table, i + 1, axis=0)
    c10, c11 = np.take(table, i + width, axis=0), np.take(table, i + width + 1, axis=0)
    c01 -= c00
    c01 *= ax
    c00 += c01
    c11 -= c10
    c11 *= ax
    c10 += c11
    c10 -= c00
    c10 *= ay
    c00 += c10
    return c00


@dataclass(frozen=True, eq=False)
class ShadowLevel:
    """One refinement level of a :class:`ShadowField`: a bilinear grid over a rectangle.

    Node ``[j, k]`` lies at ``origin_xy + (k, j) * cell_mm``; the level
    answers for points inside its node rectangle (border included).
    """

    coeffs: np.ndarray      #: (Ly, Lx, 9) float32, N_i at each node, Ly, Lx >= 2
    origin_xy: np.ndarray   #: (2,) float64, mm, position of node [0, 0]
    cell_mm: float          #: node spacing in mm

    def __post_init__(self):
        coeffs = np.asarray(self.coeffs, dtype=np.float32)
        origin = np.asarray(self.origin_xy, dtype=np.float64)
        if coeffs.ndim != 3 or coeffs.shape[2] != SH_COUNT or min(coeffs.shape[:2]) < 2:
            raise InputError(f"shadow level: coeffs must have shape (Ly, Lx, 9) with Ly, Lx >= 2, "
                             f"got {coeffs.shape}")
        if origin.shape != (2,) or not np.all(np.isfinite(origin)) or not (
                math.isfinite(self.cell_mm) and self.cell_mm > 0):
            raise InputError(f"shadow level: needs a finite origin_xy (2,) and a positive cell_mm, "
                             f"got {origin.shape} and {self.cell_mm!r}")
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "origin_xy", origin)
        object.__setattr__(self, "cell_mm", float(self.cell_mm))

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """(...) bool: which points (..., 2) (mm, object frame) lie in the node rectangle."""
        lo, hi = _rectangle(self)
        return ((pts[..., 0] >= lo[0]) & (pts[..., 0] <= hi[0])
                & (pts[..., 1] >= lo[1]) & (pts[..., 1] <= hi[1]))

    def interpolate(self, pts: np.ndarray) -> np.ndarray:
        """Bilinear numerators (P, 9) float32 at points (P, 2) inside the rectangle (clamped to it)."""
        gy, gx = self.coeffs.shape[:2]
        fx = np.clip((pts[:, 0] - self.origin_xy[0]) / self.cell_mm, 0.0, gx - 1.0)
        fy = np.clip((pts[:, 1] - self.origin_xy[1]) / self.cell_mm, 0.0, gy - 1.0)
        return _lerp(self.coeffs.reshape(-1, SH_COUNT), gx, fx, fy)


def _rectangle(level: ShadowLevel) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right node positions (2,) mm of a level."""
    gy, gx = level.coeffs.shape[:2]
    return level.origin_xy, level.origin_xy + level.cell_mm * np.array([gx - 1, gy - 1])


@dataclass(frozen=True, eq=False)
class ShadowField:
    """Floor diffuse-shadow numerators in the object frame: a coarse grid plus finer levels.

    The coarse grid covers the whole extent: node ``[j, k]`` lies at
    ``origin_xy + (k, j) * cell_mm`` (row j along +y, column k along +x),
    bilinear between nodes.  Beyond it the numerator is taken as zero,
    fading linearly to zero over one cell past the last node.  The grid's
    extent bounds that error: at distance ρ from the footprint the object
    fills at most the sky box of cosine weight
    ``W ≤ sin²(atan(z_max / ρ)) · Δφ / 2π`` (Δφ the footprint's azimuth
    range, < π), so with the default margin of three object heights
    ``W < 0.05`` past the border: ambient light leaves no shadow deeper than
    that there, though light from near the horizon can.

    ``levels`` refine it where the shadow changes fast (next to the object,
    at its contact with the floor, along walls rising from the floor): level
    ``l`` has cell ``cell_mm / 2^(l+1)`` on the same lattice and a node
    rectangle inside the previous level's; a point is looked up bilinearly
    in the finest level whose rectangle holds it.  A level's nodes on and
    next to its border are the previous level's interpolant, so the field
    is continuous across the hand-over.

    Accuracy against brute-force ray casting (tests/test_prt.py), ``S_diff``
    where it exceeds 0.05, three lightings, default settings: on the test
    object (a ring 80 mm tall with a post; coarse cells 7.4 mm, finest
    0.23 mm) within 1.3 % (0.27 % rms) at 2576 random points over the whole
    extent, around the object and right next to it, the floor under the
    ring included; on the benchmark star within 0.9 %.  Except (i) floor
    inside the post's solid base, where the object stands on the floor:
    covered in every direction, never visible, and not held to it; (ii)
    within about 0.7 mm (3 finest cells) of the foot of a vertical edge
    standing on the floor (the post's corners), where the shadow's limit
    depends on the direction of approach and no continuous interpolant can
    follow it (measured: up to 17 % at 0.05 mm, 2 % at 0.6 mm).
    """

    coeffs: np.ndarray      #: (Gy, Gx, 9) float32, N_i at each coarse node
    origin_xy: np.ndarray   #: (2,) float64, mm, position of node [0, 0]
    cell_mm: float          #: coarse node spacing in mm
    levels: tuple[ShadowLevel, ...] = ()  #: finer grids, coarse to fine, each inside the previous

    def __post_init__(self):
        coeffs = np.asarray(self.coeffs, dtype=np.float32)
        origin = np.asarray(self.origin_xy, dtype=np.float64)
        if coeffs.ndim != 3 or coeffs.shape[2] != SH_COUNT or min(coeffs.shape[:2]) < 1:
            raise InputError(f"shadow field: coeffs must have shape (Gy, Gx, 9), got {coeffs.shape}")
        if origin.shape != (2,) or not (math.isfinite(self.cell_mm) and self.cell_mm > 0):
            raise InputError(f"shadow field: needs origin_xy (2,) and a positive cell_mm, "
                             f"got {origin.shape} and {self.cell_mm!r}")
        levels = tuple(self.levels)
        if not all(isinstance(level, ShadowLevel) for level in levels):
            raise InputError("shadow field: levels must be ShadowLevel instances")
        for i in range(1, len(levels)):
            if not (_rectangle(levels[i])[0] >= _rectangle(levels[i - 1])[0] - 1e-6).all() or not (
                    _rectangle(levels[i])[1] <= _rectangle(levels[i - 1])[1] + 1e-6).all():
                raise InputError(f"shadow field: level {i} does not lie inside level {i - 1}")
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "origin_xy", origin)
        object.__setattr__(self, "cell_mm", float(self.cell_mm))
        object.__setattr__(self, "levels", levels)
        padded = np.zeros((coeffs.shape[0] + 2, coeffs.shape[1] + 2, SH_COUNT), dtype=np.float32)
        padded[1:-1, 1:-1] = coeffs
        object.__setattr__(self, "_padded", padded.reshape(-1, SH_COUNT))

    @property
    def shape(self) -> tuple[int, int]:
        """Coarse grid size (Gy, Gx)."""
        return self.coeffs.shape[0], self.coeffs.shape[1]

    def node_positions(self) -> np.ndarray:
        """(Gy, Gx, 2) float64: (x, y) of every coarse node in mm, object frame."""
        gy, gx = self.shape
        xs = self.origin_xy[0] + self.cell_mm * np.arange(gx)
        ys = self.origin_xy[1] + self.cell_mm * np.arange(gy)
        return np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)

    def sample(self, points_xy: np.ndarray) -> np.ndarray:
        """Lookup of the numerators: bilinear in the finest level holding each point.

        Parameters
        ----------
        points_xy : (..., 2) float array
            Floor points (x, y) in mm in the object frame.

        Returns
        -------
        (..., 9) float32
            ``N_i`` at each point; zero more than one coarse cell beyond the
            coarse grid.
        """
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.shape[-1:] != (2,):
            raise InputError(f"points_xy: expected shape (..., 2), got {pts.shape}")
        flat = pts.reshape(-1, 2)
        # The finest level holding each point (-1: the coarse grid); levels are nested.
        which = np.full(len(flat), -1, dtype=np.int8)
        held = np.arange(len(flat))
        for i, level in enumerate(self.levels):
            held = held[level.contains(flat[held])]
            which[held] = i
        out = np.empty((len(flat), SH_COUNT), dtype=np.float32)
        for i in range(-1, len(self.levels)):
            sel = np.nonzero(which == i)[0]
            if len(sel) == len(flat):
                sel = slice(None)
            elif len(sel) == 0:
                continue
            out[sel] = self._coarse(flat[sel]) if i < 0 else self.levels[i].interpolate(flat[sel])
        return out.reshape(pts.shape[:-1] + (SH_COUNT,))

    def _coarse(self, pts: np.ndarray) -> np.ndarray:
        """Coarse-grid numerators (P, 9) float32 at points (P, 2), fading to zero one cell beyond the grid."""
        gy, gx = self.shape
        # Continuous index into the grid padded with one ring of zero nodes.
        fx = (pts[:, 0] - self.origin_xy[0]) / self.cell_mm + 1.0
        fy = (pts[:, 1] - self.origin_xy[1]) / self.cell_mm + 1.0
        inside = (fx >= 0) & (fx <= gx + 1) & (fy >= 0) & (fy <= gy + 1)
        out = _lerp(self._padded, gx + 2, np.clip(fx, 0.0, gx + 1.0), np.clip(fy, 0.0, gy + 1.0))
        out[~inside] = 0.0
        return out

    def shadow(self, c: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """Raw diffuse shadow ``S_diff = Σ c_i N_i / Σ c_i d_i`` (Eq. 11).

        Parameters
        ----------
        c : (9,) float array
            Lighting in the object frame (see :func:`object_frame_lighting`).
            Not clamped: a windowed lighting can give values outside [0, 1].
        points_xy : (..., 2) float array
            Floor points in mm in the object frame.

        Returns
        -------
        (...) float32
        """
        c = _check_lighting(c)
        den = float(FLOOR_DENOMINATOR @ c)
        if not den > 0.0:
            raise InputError(f"c: the lighting gives the unoccluded floor no light (Σ c·d = {den:.6g})")
        return (self.sample(points_xy) @ c.astype(np.float32) / np.float32(den)).astype(np.float32)


def _check_lighting(c) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    if c.shape != (SH_COUNT,) or not np.all(np.isfinite(c)):
        raise InputError(f"c: expected 9 finite SH coefficients, got shape {c.shape}")
    return c


def floor_grid(vertices: np.ndarray, *, size: int = DEFAULT_GRID_SIZE,
               margin: float = DEFAULT_GRID_MARGIN) -> tuple[np.ndarray, float]:
    """Square floor grid around the object: origin (2,) mm and cell size mm.

    Centred on the footprint's bounding-box centre; half-width = footprint
    radius (largest horizontal distance of a vertex from that centre) +
    ``margin`` × object height; ``size`` nodes per side.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if int(size) != size or size < 2:
        raise InputError(f"grid_size: expected an integer >= 2, got {size!r}")
    if not margin >= 0:
        raise InputError(f"grid_margin: expected a non-negative number of object heights, got {margin!r}")
    centre = 0.5 * (v[:, :2].min(axis=0) + v[:, :2].max(axis=0))
    radius = float(np.linalg.norm(v[:, :2] - centre, axis=1).max())
    height = float(v[:, 2].max() - min(0.0, v[:, 2].min()))
    half = max(radius + margin * height, 1e-3)
    cell = 2.0 * half / (int(size) - 1)
    return centre - half, cell


# ---------------------------------------------------------- refinement ----

def _probe_lightings() -> tuple[np.ndarray, np.ndarray]:
    """Lightings the refinement holds to its tolerance: (9, K) coefficients and their ``Σ c·d`` (K,).

    An ambient of radiance 0.1 plus one clamped-cosine lobe (``COSINE_LOBE``
    times the basis at its direction, peak radiance 0.34) from 12 azimuths
    at elevations 10°, 25°, 40° and 60° and from the zenith, and the ambient
    alone.  The relative error of ``S_diff`` under a positive mixture of
    lightings is at most the largest of its parts' (a ratio of sums), so
    these stand for the accuracy criterion's lightings: ambient 0.2-0.5
    plus two or three such lobes of weight 1-5 (tests/test_prt.py).
    """
    ambient = np.eye(SH_COUNT)[0] / sh_basis(np.zeros(3))[0]      # radiance 1 from every direction
    lobe = COSINE_LOBE[SH_BAND]
    cols = [ambient]
    dirs = []
    for el, az0 in ((10, 0), (25, 15), (40, 0), (60, 15)):
        for az in np.radians(az0 + 30.0 * np.arange(12)):
            e = math.radians(el)
            dirs.append((math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e)))
    dirs.append((0.0, 0.0, 1.0))
    cols += [0.1 * ambient + lobe * sh_basis(np.array(d)) for d in dirs]
    c = np.stack(cols, axis=1)
    return c, FLOOR_DENOMINATOR @ c


_PROBES, _PROBE_DEN = _probe_lightings()
#: Refinement defaults: estimated bilinear error allowed per cell (relative
#: to the probe lightings' shadow where it exceeds 0.05) and the number of
#: levels (finest cell = coarse cell / 2^levels).
DEFAULT_REFINE_TOL = 0.01
DEFAULT_REFINE_LEVELS = 5
# Probes whose shadow over a cell is fainter than this are ignored there,
# and errors are measured relative to at least 0.05 (the criterion's floor).
_REFINE_GATE = 0.03
# Guard against runaway refinement (pathological meshes): new nodes in all.
_MAX_REFINED_NODES = 60000
# The D/8 estimate is exact for a locally quadratic field but 4x low at worst
# across a kink (a line where the shadow's slope jumps, e.g. in the plane of
# a flat face): a compromise factor, measured on the test objects.
_KINK_FACTOR = 1.5


def _second_difference(a: np.ndarray, open_: np.ndarray, axis: int) -> np.ndarray:
    """Second differences of a (Gy, Gx, K) along ``axis`` (0 or 1), per node.

    Central where its three nodes are open (not enclosed), else one-sided
    (forward, then backward), else 0: enclosed nodes hold extrapolated
    values that would hide the curvature next to them.
    """
    a = np.moveaxis(a, axis, 0)
    o = np.moveaxis(open_, axis, 0)
    out = np.zeros_like(a)
    if a.shape[0] < 3:
        return np.moveaxis(out, 0, axis)
    c = a[:-2] - 2.0 * a[1:-1] + a[2:]           # the stencil centred on node m, stored at m - 1
    ok = o[:-2] & o[1:-1] & o[2:]
    have = np.zeros(o.shape, dtype=bool)
    # Node i takes the stencil centred on itself, else on i + 1, else on i - 1.
    for dst in (slice(1, -1), slice(0, -2), slice(2, None)):
        take = ok & ~have[dst]
        out[dst] = np.where(take[..., None], c, out[dst])
        have[dst] |= take
    return np.moveaxis(out, 0, axis)


def _cell_errors(values: np.ndarray, enclosed: np.ndarray, gate: float = _REFINE_GATE) -> np.ndarray:
    """Estimated worst relative bilinear error of every cell: (Gy-1, Gx-1) float64.

    For a locally quadratic field the bilinear error is ``D/8`` at an edge's
    midpoint (D the second difference along the edge) and ``(Dxx + Dyy)/8``
    at the centre; D per edge is the mean of its two nodes', and the
    estimate is scaled by :data:`_KINK_FACTOR`.  Relative to each probe
    lighting's shadow over the cell (at least 0.05), over the probes that
    shadow the cell by ``gate`` or more.
    """
    a = values.astype(np.float64) @ _PROBES                     # (Gy, Gx, K)
    open_ = ~enclosed
    dxx = _second_difference(a, open_, 1)
    dyy = _second_difference(a, open_, 0)
    ex = 0.5 * (dxx[:, :-1] + dxx[:, 1:])                       # horizontal edges (Gy, Gx-1)
    ey = 0.5 * (dyy[:-1] + dyy[1:])                             # vertical edges (Gy-1, Gx)
    bottom, top, left, right = ex[:-1], ex[1:], ey[:, :-1], ey[:, 1:]
    centre = 0.5 * (bottom + top + left + right)
    err = np.maximum.reduce([np.abs(bottom), np.abs(top), np.abs(left), np.abs(right), np.abs(centre)])
    err *= _KINK_FACTOR / 8.0
    s = 0.25 * (a[:-1, :-1] + a[:-1, 1:] + a[1:, :-1] + a[1:, 1:])
    den = np.where(s >= gate * _PROBE_DEN, np.maximum(s, 0.05 * _PROBE_DEN), np.inf)
    return (err / den).max(axis=-1)


def _fill_enclosed(values: np.ndarray, enclosed: np.ndarray) -> np.ndarray:
    """Enclosed nodes next to open ones get the open side's field, extrapolated.

    Their own value (fully shadowed floor that no camera sees) would leak
    into the bilinear cells it shares with visible floor.  Each such node
    takes the mean, over the grid axes with an open neighbour, of the
    least-squares line through up to three open nodes in a row, extrapolated
    one step; diagonals only where no axis has an open neighbour.  Returns a
    new (Gy, Gx, 9) float32 array.
    """
    out = values.copy()
    todo = enclosed.copy()
    if not todo.any() or todo.all():
        return out
    gy, gx = enclosed.shape
    pad = 3
    vp = np.zeros((gy + 2 * pad, gx + 2 * pad, SH_COUNT), dtype=np.float64)
    vp[pad:-pad, pad:-pad] = values
    op = np.zeros((gy + 2 * pad, gx + 2 * pad), dtype=bool)
    op[pad:-pad, pad:-pad] = ~enclosed

    def at(arr, dj, dk):
        return arr[pad + dj:pad + dj + gy, pad + dk:pad + dk + gx]

    for dirs in (((0, 1), (0, -1), (1, 0), (-1, 0)), ((1, 1), (1, -1), (-1, 1), (-1, -1))):
        acc = np.zeros((gy, gx, SH_COUNT))
        count = np.zeros((gy, gx))
        for dj, dk in dirs:
            o1, o2, o3 = (at(op, s * dj, s * dk) for s in (1, 2, 3))
            v1, v2, v3 = (at(vp, s * dj, s * dk) for s in (1, 2, 3))
            line = np.where((o2 & o3)[..., None], (4.0 * v1 + v2 - 2.0 * v3) / 3.0,
                            np.where(o2[..., None], 2.0 * v1 - v2, v1))
            use = todo & o1
            acc += np.where(use[..., None], line, 0.0)
            count += use
        done = count > 0
        out[done] = (acc[done] / count[done][:, None]).astype(np.float32)
        todo &= ~done
        if not todo.any():
            break
    return out


def _refine(scene, v, field: ShadowField, enclosed0: np.ndarray, samples: int, rng, eps,
            tol: float, max_levels: int, progress: _Progress | None = None) -> tuple[ShadowField, list[int], int]:
    """Add refinement levels to a coarse field: the field, new nodes per level and directions sampled.

    Level by level, every cell whose estimated error (:func:`_cell_errors`)
    exceeds the tolerance, or that has both enclosed and open corners, is
    split in four; the new nodes are ray cast (the coarser level's node
    values are kept where they were ray cast), the rest of the level's
    rectangle is the coarser field's interpolant.  The tolerance is raised
    to the sampling noise (~1 % at 2048 samples, × (2048/samples)^0.75):
    differences below it are noise, not curvature.  Refinement stops before
    a level that would take the new nodes past ``_MAX_REFINED_NODES``.
    """
    tol = max(float(tol), 0.01 * (DEFAULT_FLOOR_SAMPLES / samples) ** 0.75)
    values, enc = field.coeffs, enclosed0
    cast = np.ones(enc.shape, dtype=bool)            # nodes whose values were ray cast (or reused)
    offset = np.zeros(2, dtype=np.int64)             # (row, column) of node [0, 0] on this level's lattice
    cell = field.cell_mm
    levels: list[ShadowLevel] = []
    counts: list[int] = []
    rays = 0
    budget = _MAX_REFINED_NODES
    for level in range(int(max_levels)):
        err = _cell_errors(values, enc)
        corners = enc[:-1, :-1].astype(np.int8) + enc[:-1, 1:] + enc[1:, :-1] + enc[1:, 1:]
        straddles = (corners > 0) & (corners < 4)
        score = np.where(straddles, np.inf, np.where(corners == 0, err, 0.0))
        # The outermost cells stay unsplit, so that every level lies inside the previous one.
        score[0, :] = score[-1, :] = score[:, 0] = score[:, -1] = 0.0
        cj, ck = np.nonzero(score > tol)
        if len(cj) == 0:
            break
        # The 3 x 3 nodes of each split cell on the next lattice.
        sub = np.arange(3)
        fj = (2 * (cj + offset[0]))[:, None, None] + sub[None, :, None]
        fk = (2 * (ck + offset[1]))[:, None, None] + sub[None, None, :]
        fj, fk = np.broadcast_arrays(fj, fk)
        new_offset = np.array([fj.min() - 1, fk.min() - 1])
        shape = (int(fj.max() - new_offset[0] + 2), int(fk.max() - new_offset[1] + 2))
        flat = np.unique((fj - new_offset[0]) * shape[1] + (fk - new_offset[1]))
        jj, kk = flat // shape[1], flat % shape[1]
        gj, gk = jj + new_offset[0], kk + new_offset[1]
        pj, pk = gj // 2 - offset[0], gk // 2 - offset[1]
        reuse = (gj % 2 == 0) & (gk % 2 == 0)
        reuse[reuse] = cast[pj[reuse], pk[reuse]]
        fresh = ~reuse
        if fresh.sum() > budget:
            break
        cell /= 2.0
        origin = field.origin_xy + cell * new_offset[::-1].astype(np.float64)
        xs = origin[0] + cell * np.arange(shape[1])
        ys = origin[1] + cell * np.arange(shape[0])
        nodes = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)
        level_values = field.sample(nodes)
        level_enc = np.zeros(shape, dtype=bool)
        level_cast = np.zeros(shape, dtype=bool)
        level_cast[jj, kk] = True
        level_values[jj[reuse], kk[reuse]] = values[pj[reuse], pk[reuse]]
        level_enc[jj[reuse], kk[reuse]] = enc[pj[reuse], pk[reuse]]
        tick = None
        if progress is not None:
            count = int(fresh.sum())
            rest = min(count * (int(max_levels) - level - 1), max(budget - count, 0))
            end = progress.last + (_FIELD_END - progress.last) * count / max(count + rest, 1)
            progress.span(progress.last, end, f"floor shadow, refinement level {level + 1}")
            tick = progress.tick
        new_values, new_enc, r = _floor_coefficients(scene, v, nodes[jj[fresh], kk[fresh]], samples, rng, eps,
                                                     tick)
        level_values[jj[fresh], kk[fresh]] = new_values
        level_enc[jj[fresh], kk[fresh]] = new_enc
        level_values = _fill_enclosed(level_values, level_enc)
        levels.append(ShadowLevel(level_values, origin, cell))
        field = ShadowField(field.coeffs, field.origin_xy, field.cell_mm, tuple(levels))
        counts.append(int(fresh.sum()))
        rays += r
        budget -= int(fresh.sum())
        values, enc, cast, offset = level_values, level_enc, level_cast, new_offset
    return field, counts, rays


def _shadow_field(scene, v, size, margin, samples, rng, eps, refine_tol=DEFAULT_REFINE_TOL,
                  refine_levels=DEFAULT_REFINE_LEVELS, progress: _Progress | None = None
                  ) -> tuple[ShadowField, int, list[int]]:
    """The field, the directions sampled and the nodes ray cast per level (coarse first)."""
    origin, cell = floor_grid(v, size=size, margin=margin)
    idx = np.arange(int(size), dtype=np.float64) * cell
    grid = np.stack(np.meshgrid(origin[0] + idx, origin[1] + idx, indexing="xy"), axis=-1)
    tick = None
    if progress is not None:
        progress.span(progress.last, _COARSE_END, "floor shadow, coarse grid")
        tick = progress.tick
    coeffs, enclosed, rays = _floor_coefficients(scene, v, grid.reshape(-1, 2), samples, rng, eps, tick)
    shape = (int(size), int(size))
    enclosed = enclosed.reshape(shape)
    coeffs = _fill_enclosed(coeffs.reshape(shape + (SH_COUNT,)), enclosed)
    field = ShadowField(coeffs, origin.astype(np.float64), float(cell))
    field, counts, more = _refine(scene, v, field, enclosed, samples, rng, eps, refine_tol, refine_levels,
                                  progress)
    return field, rays + more, [shape[0] * shape[1]] + counts


def _check_refinement(refine_tol, refine_levels) -> tuple[float, int]:
    try:
        tol = float(refine_tol)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0):
        raise InputError(f"refine_tol: expected a positive relative error, got {refine_tol!r}")
    if not (isinstance(refine_levels, (int, np.integer)) and 0 <= refine_levels <= 10):
        raise InputError(f"refine_levels: expected an integer in [0, 10], got {refine_levels!r}")
    return tol, int(refine_levels)


def shadow_field(vertices: np.ndarray, faces: np.ndarray, *, grid_size: int = DEFAULT_GRID_SIZE,
                 grid_margin: float = DEFAULT_GRID_MARGIN, samples: int = DEFAULT_FLOOR_SAMPLES,
                 refine_tol: float = DEFAULT_REFINE_TOL, refine_levels: int = DEFAULT_REFINE_LEVELS,
                 seed: int = 0) -> ShadowField:
    """Floor shadow-numerator field of an object (object frame).

    Parameters
    ----------
    vertices, faces : as in :func:`vertex_transfer`
    grid_size : int
        Nodes per side of the square coarse grid.
    grid_margin : float
        Coarse grid half-width beyond the footprint radius, in object heights
        (shadows under low light reach far).
    samples : int
        Directions per node near the object (see
        :func:`floor_shadow_coefficients`).
    refine_tol : float
        Estimated relative bilinear error above which a cell is split (see
        :class:`ShadowField`); at least the sampling noise.
    refine_levels : int
        Most refinement levels (0: the coarse grid alone); the finest cell is
        the coarse one / 2^refine_levels.
    seed : int
        Seed of the per-node lattice shifts.

    Returns
    -------
    ShadowField
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    refine_tol, refine_levels = _check_refinement(refine_tol, refine_levels)
    field, _, _ = _shadow_field(_make_scene(v, f), v, grid_size, grid_margin, samples,
                                np.random.default_rng(seed), _epsilon(v), refine_tol, refine_levels)
    return field


def compute(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
            vertex_samples: int = DEFAULT_VERTEX_SAMPLES, floor_samples: int = DEFAULT_FLOOR_SAMPLES,
            grid_size: int = DEFAULT_GRID_SIZE, grid_margin: float = DEFAULT_GRID_MARGIN,
            refine_tol: float = DEFAULT_REFINE_TOL, refine_levels: int = DEFAULT_REFINE_LEVELS,
            seed: int = 0, stats: dict | None = None, progress: ProgressFn | None = None
            ) -> tuple[np.ndarray, np.ndarray, ShadowField, np.ndarray]:
    """Vertex transfer, floor shadow field and floor bounce of one object, sharing one ray-casting scene.

    Uncached; :func:`renderer.prt_cache.precompute` caches this on disk.
    The floor field is computed first: the bounce looks it up.

    Parameters
    ----------
    vertices, faces, normals : as in :func:`vertex_transfer`
    vertex_samples : int
        Hemisphere directions per vertex (the transfer and the bounce share them).
    floor_samples, grid_size, grid_margin, refine_tol, refine_levels : as in :func:`shadow_field`
    seed : int
        Seed of the lattice shifts (transfer and floor use separate streams).
    stats : dict, optional
        Filled with ``normals_s``, ``scene_s``, ``shadow_s``, ``transfer_s``
        (the vertex rays, transfer and bounce), ``bounce_s`` (the part of
        ``transfer_s`` spent looking the floor up for the bounce) (seconds),
        ``vertex_rays``, ``floor_rays`` (directions sampled) and
        ``floor_nodes`` (list: coarse nodes, then nodes ray cast per level).
    progress : callable(fraction, stage), optional
        Called before the work, between ray-casting batches and at the end
        (``1.0, "done"``) with a non-decreasing fraction in [0, 1] and a
        short stage name (see the module notes).  It may raise to cancel
        (:class:`renderer.cancel.Cancelled`): the exception propagates.

    Returns
    -------
    transfer : (N, 9) float32
        :func:`vertex_transfer`, object-frame SH basis.
    normals : (N, 3) float32
        The unit normals used (object frame).
    field : ShadowField
        :func:`shadow_field`.
    bounce : (N, 9) float32
        :func:`floor_bounce_transfer` for unit floor albedo, object-frame SH basis.
    """
    v, f = _check_mesh(vertices, faces)
    vertex_samples = _check_samples(vertex_samples, "vertex_samples")
    floor_samples = _check_samples(floor_samples, "floor_samples")
    refine_tol, refine_levels = _check_refinement(refine_tol, refine_levels)
    track = _Progress(progress)
    track.report(0.0, "preparing the ray casting")
    t0 = time.perf_counter()
    n = vertex_normals(v, f) if normals is None else _unit_normals(normals, len(v))
    t1 = time.perf_counter()
    scene = _make_scene(v, f)
    t2 = time.perf_counter()
    seq_transfer, seq_floor = np.random.SeedSequence(seed).spawn(2)
    eps = _epsilon(v)
    field, floor_rays, nodes = _shadow_field(scene, v, grid_size, grid_margin, floor_samples,
                                             np.random.default_rng(seq_floor), eps, refine_tol, refine_levels,
                                             track)
    t3 = time.perf_counter()
    inner: dict = {}
    track.span(_FIELD_END, 1.0, "vertex transfer and floor bounce")
    transfer, bounce = _vertex_transfer(scene, v, n, vertex_samples, np.random.default_rng(seq_transfer), eps,
                                        field, inner, track.tick)
    t4 = time.perf_counter()
    track.report(1.0, "done")
    if stats is not None:
        stats.update(normals_s=t1 - t0, scene_s=t2 - t1, shadow_s=t3 - t2, transfer_s=t4 - t3,
                     bounce_s=inner["bounce_s"], vertex_rays=len(v) * vertex_samples, floor_rays=floor_rays,
                     floor_nodes=nodes)
    return transfer, n, field, bounce


# ------------------------------------------------------------------ yaw ----

def object_frame_lighting(c_world: np.ndarray, yaw_deg: float) -> np.ndarray:
    """World lighting seen in the frame of an object yawed by ``yaw_deg``.

    An object placed with yaw ``+yaw`` about +Z (counter-clockwise seen from
    above) has object-frame direction ``ω_o`` at world direction
    ``R_z(yaw) ω_o``, so its lighting is the world lighting rotated by
    ``-yaw``: ``L_obj(ω_o) = L_world(R_z(yaw) ω_o)``.

    Parameters
    ----------
    c_world : (..., 9) float array
        World lighting coefficients.
    yaw_deg : float
        Object yaw in degrees.

    Returns
    -------
    (..., 9) float64
        Object-frame coefficients (bands 0 and the m = 0 terms unchanged).
    """
    c = np.asarray(c_world, dtype=np.float64)
    if c.shape[-1:] != (SH_COUNT,):
        raise InputError(f"c: expected (..., 9) SH coefficients, got shape {c.shape}")
    # L_obj(ω) = L_world(R_z(yaw) ω): the world lighting rotated by R_z(-yaw).
    a = math.radians(float(yaw_deg))
    r = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return c @ sh_rotation_matrix(r).T


def world_to_object_xy(points_xy: np.ndarray, position_xy, yaw_deg: float, scale: float = 1.0) -> np.ndarray:
    """World floor points into the frame of a placed object.

    Parameters
    ----------
    points_xy : (..., 2) float array
        World floor points (x, y) in mm.
    position_xy : (2,) float
        Object position on the floor in mm (SPEC object placement).
    yaw_deg : float
        Object yaw about +Z in degrees.
    scale : float
        Object's uniform scale (object-frame mm × scale = world mm).

    Returns
    -------
    (..., 2) float64
        ``R_z(-yaw) (p - position) / scale``.
    """
    p = np.asarray(points_xy, dtype=np.float64) - np.asarray(position_xy, dtype=np.float64)
    if not scale > 0:
        raise InputError(f"scale: expected a positive uniform scale, got {scale!r}")
    a = math.radians(float(yaw_deg))
    ca, sa = math.cos(a), math.sin(a)
    x, y = p[..., 0], p[..., 1]
    return np.stack([ca * x + sa * y, -sa * x + ca * y], axis=-1) / scale

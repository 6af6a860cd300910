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
- mirror-bounce transfer (unit mirror reflectance)
  ``T^m_i(v) = ∫_{ω_z<0} Y_i(reflect_z ω) max(0, n·ω)/π V(v, ω) V_r dω``
  (:func:`mirror_bounce_transfer`): the same floor rays, each reflected at
  the floor and cast once more against the mesh (``V_r``); one that leaves
  free brings the sky in the reflected direction, ``Σ c_i Y_i(reflect_z ω)``
  (``Y_lm(reflect_z ω) = (−1)^(l+m) Y_lm(ω)``).  A reflected ray that meets
  the mesh brings nothing (first order: the light the object sends there
  is left out).  The light a vertex gets from a mirror floor of reflectance
  ρ is ``ρ Σ c_i T^m_i``; the mirror image uses it (:mod:`renderer.realtime`).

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

Modules: this one has the vertex transfer and floor bounce, :func:`compute`
and the yaw helpers; the ray sampling and progress are
:mod:`renderer.prt_rays`, the floor field's storage and lookup
:mod:`renderer.prt_field`, and its computation and refinement
:mod:`renderer.prt_floor`.  Their public names are importable from here.
"""
from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from .errors import InputError
from .sh import FLOOR_DENOMINATOR, SH_COUNT, sh_rotation_matrix

# The parts of the precomputation (their names stay importable from here).
from .prt_field import (DEFAULT_GRID_MARGIN, DEFAULT_GRID_SIZE, ShadowField, ShadowLevel,  # noqa: F401
                        _check_lighting, floor_grid)
from .prt_floor import (DEFAULT_REFINE_LEVELS, DEFAULT_REFINE_TOL, _check_refinement, _fill_enclosed,  # noqa: F401
                        _shadow_field, floor_shadow_coefficients, shadow_field)
from .prt_rays import (DEFAULT_FLOOR_SAMPLES, DEFAULT_VERTEX_SAMPLES, _COARSE_END, _FIELD_END,  # noqa: F401
                       _RAYS_PER_BATCH, ProgressFn, _Progress, _batches, _below_scene, _check_mesh,
                       _check_samples, _directions, _epsilon, _frames, _lattice, _make_scene, _occluded, _shifts,
                       _sh_quadratic_form, _weighted_basis, _wrapped_shift, vertex_normals)

#: Version of the precomputation; bump it whenever results would change.
PRT_VERSION = 4


# ------------------------------------------------------- vertex transfer ----

def _vertex_transfer(scene, v, n, samples, rng, eps, field: ShadowField | None = None,
                     stats: dict | None = None, tick: Callable[[int, int], None] | None = None,
                     mirror: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertex transfer (N, 9) float32 and, given the floor ``field``, the floor bounce (N, 9) float32.

    Both from the same cosine-weighted rays (the transfer does not depend
    on whether the bounce is computed).  ``stats`` gets ``bounce_s``: the
    seconds spent on the floor lookups and sums.  Given ``mirror`` (N, 9)
    float32, it is filled with :func:`mirror_bounce_transfer`
    from the same floor rays (``stats`` gets ``mirror_s``).
    """
    out = np.empty((len(v), SH_COUNT), dtype=np.float32)
    bounce = None if field is None else np.empty((len(v), SH_COUNT), dtype=np.float32)
    u1, u2 = _lattice(samples)
    phi = 2.0 * np.pi * u2.astype(np.float64)
    cphi, sphi = np.cos(phi).astype(np.float32), np.sin(phi).astype(np.float32)
    s1, spin = _shifts(len(v), rng)
    below = _below_scene(v)
    lookup_s = mirror_s = 0.0
    for sl in _batches(len(v), samples):
        u = _wrapped_shift(u1, s1[sl])
        # Cosine-weighted hemisphere (pdf cosθ/π): the estimator is a plain mean.
        d = _directions(n[sl], spin[sl], np.sqrt(1.0 - u), np.sqrt(u), cphi, sphi)
        hit = _occluded(scene, v[sl] + eps * n[sl], d, below, downward=field is not None or mirror is not None)
        vis = ((d[2] > 0) & ~hit).astype(np.float32)
        out[sl] = _weighted_basis(vis, d) / samples
        floor_ray = (d[2] < 0) & ~hit
        if field is not None:
            t = time.perf_counter()
            bounce[sl] = _bounce_sums(field, v[sl], d, floor_ray) / samples
            lookup_s += time.perf_counter() - t
        if mirror is not None:
            t = time.perf_counter()
            mirror[sl] = _mirror_sums(scene, v[sl], d, floor_ray, eps) / samples
            mirror_s += time.perf_counter() - t
        if tick is not None:
            tick(sl.stop, len(v))
    if stats is not None:
        stats["bounce_s"] = lookup_s
        if mirror is not None:
            stats["mirror_s"] = mirror_s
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


def _mirror_sums(scene, v: np.ndarray, d, floor_ray: np.ndarray, eps: float) -> np.ndarray:
    """``Σ_s [floor_ray ∧ reflected ray free] Y(reflect_z d_s)`` per vertex: (P, 9) float64.

    The floor rays (as in :func:`_bounce_sums`) meet the floor at ``p_s``;
    from there (lifted by ``eps``) the reflected ray ``(d_x, d_y, −d_z)``
    is cast against the mesh, and only those that leave free bring the sky.
    """
    free = floor_ray.copy()
    count = int(floor_ray.sum())
    if count:
        import open3d as o3d
        dx, dy, dz = (dk[floor_ray] for dk in d)
        p_idx = np.nonzero(floor_ray)[0]
        t = np.maximum(v[p_idx, 2], np.float32(0.0)) / -dz
        rays = np.empty((count, 6), dtype=np.float32)
        rays[:, 0] = v[p_idx, 0] + t * dx
        rays[:, 1] = v[p_idx, 1] + t * dy
        rays[:, 2] = np.float32(eps)
        rays[:, 3], rays[:, 4], rays[:, 5] = dx, dy, -dz
        hit = scene.test_occlusions(o3d.core.Tensor.from_numpy(rays)).numpy().astype(bool)
        free[floor_ray] = ~hit
    return _weighted_basis(free.astype(np.float32), (d[0], d[1], -d[2]))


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


def mirror_bounce_transfer(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
                           samples: int = DEFAULT_VERTEX_SAMPLES, seed: int = 0) -> np.ndarray:
    """Mirror-bounce transfer of every vertex, for a mirror floor of unit reflectance.

    ``T^m_i(v) = ∫_{ω_z<0} Y_i(reflect_z ω) max(0, n·ω)/π V(v, ω) V_r(p, reflect_z ω) dω``:
    a ray from ``v`` below the horizon that misses the mesh meets the floor
    at ``p`` and, on a mirror floor of reflectance ρ, brings
    ``ρ L(reflect_z ω)``, the sky in the reflected direction, where the
    reflected ray leaves ``p`` without meeting the mesh (``V_r``; where it
    does, the light the object itself sends there is left out: first
    order).  ``reflect_z (x, y, z) = (x, y, −z)`` and for the real SH of
    :mod:`renderer.sh` ``Y_lm(reflect_z ω) = (−1)^(l+m) Y_lm(ω)``, so
    ``T^m = D T^↓`` with ``D`` that diagonal sign and ``T^↓`` the
    cosine-weighted below-horizon transfer of the rays that reach the floor
    and come back free.  A white Lambertian vertex on a mirror floor of
    reflectance ρ leaves with ``Σ c_i (T_i + ρ T^m_i)`` (the mirror image's
    light with ``mirror_light="floor"``, :mod:`renderer.realtime`).

    Parameters
    ----------
    vertices, faces, normals, samples, seed : as in :func:`vertex_transfer`
        The same rays as :func:`vertex_transfer` and
        :func:`floor_bounce_transfer`.

    Returns
    -------
    (N, 9) float32
        Object-frame SH basis, index ``i = l(l+1)+m``.
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    n = vertex_normals(v, f) if normals is None else _unit_normals(normals, len(v))
    mirror = np.empty((len(v), SH_COUNT), dtype=np.float32)
    _vertex_transfer(_make_scene(v, f), v, n, samples, np.random.default_rng(seed), _epsilon(v), mirror=mirror)
    return mirror


def _unit_normals(normals, count: int) -> np.ndarray:
    n = np.asarray(normals, dtype=np.float32)
    if n.shape != (count, 3):
        raise InputError(f"normals: expected shape ({count}, 3), got {n.shape}")
    length = np.linalg.norm(n, axis=1, keepdims=True)
    if not np.all(np.isfinite(length)) or np.any(length == 0):
        raise InputError("normals: contain zero-length or non-finite vectors")
    return n / length


def compute(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
            vertex_samples: int = DEFAULT_VERTEX_SAMPLES, floor_samples: int = DEFAULT_FLOOR_SAMPLES,
            grid_size: int = DEFAULT_GRID_SIZE, grid_margin: float = DEFAULT_GRID_MARGIN,
            refine_tol: float = DEFAULT_REFINE_TOL, refine_levels: int = DEFAULT_REFINE_LEVELS,
            seed: int = 0, stats: dict | None = None, progress: ProgressFn | None = None
            ) -> tuple[np.ndarray, np.ndarray, ShadowField, np.ndarray, np.ndarray]:
    """Vertex transfer, floor shadow field, floor bounce and mirror bounce of one object, sharing one
    ray-casting scene.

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
    mirror : (N, 9) float32
        :func:`mirror_bounce_transfer` for unit mirror reflectance, object-frame SH basis
        (``stats`` also gets ``mirror_s``, the seconds of its reflected rays).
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
    mirror = np.empty((len(v), SH_COUNT), dtype=np.float32)
    transfer, bounce = _vertex_transfer(scene, v, n, vertex_samples, np.random.default_rng(seq_transfer), eps,
                                        field, inner, track.tick, mirror=mirror)
    t4 = time.perf_counter()
    track.report(1.0, "done")
    if stats is not None:
        stats.update(normals_s=t1 - t0, scene_s=t2 - t1, shadow_s=t3 - t2, transfer_s=t4 - t3,
                     bounce_s=inner["bounce_s"], mirror_s=inner["mirror_s"],
                     vertex_rays=len(v) * vertex_samples, floor_rays=floor_rays,
                     floor_nodes=nodes)
    return transfer, n, field, bounce, mirror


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

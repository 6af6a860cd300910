"""Several objects in one photo (issue 16): the placed objects of a scene and
the light each one takes from the others.

A scene is a sequence of :class:`PlacedObject` (a name, a
:class:`renderer.realtime_object.PreparedObject` and its
:class:`renderer.placement.Placement`).  Each object's PRT data holds its own
self-shadowing, its own floor shadow and its own floor bounce; what one
object does to another is added at render time:

- **the floor shadow** of several objects is the sum of their numerators,
  ``N = Σ_k N_k`` (``N_k`` the light object k blocks from a floor point,
  :mod:`renderer.prt`): exact wherever no two objects block the same
  directions of a floor point; where they do, the sum over-counts, and the
  raw shadow is clamped to 1;
- **shadows on each other**: object k's vertex transfer loses the light the
  other objects block, ``ΔT_i(v) = ∫ Y_i(ω) max(0, n·ω)/π B(v, ω) dω`` with
  ``B = 1`` where the ray from ``v`` hits another object but not ``k``
  itself (self-occlusion is already in ``T``).  :func:`occlusion_transfer`
  estimates it in the world frame by casting rays with open3d's Embree
  (``RaycastingScene``) only into the cone each other object's bounding
  sphere subtends, uniformly in solid angle, so every ray goes where an
  occluder can be; a vertex inside a sphere samples its whole hemisphere.
  Only directions above the horizon count (``T`` has no light from below
  it); the rays are made by a compiled loop (:mod:`renderer.cone_kernels`).
  Rays start from at most :data:`MAX_CAST_VERTICES` vertices of each
  receiver (a fixed random subset; the other vertices take their nearest
  one's value).  The directions are a fixed stratified set per vertex (seeded), so a still
  scene gives the same layers frame after frame, and ``ΔT`` is averaged over
  each vertex's 1-ring twice (:data:`SMOOTHING_PASSES`) against the speckle
  of independent per-vertex estimates;
- occlusion in the image and in the floor's reflections is the rasteriser's
  depth test over all objects drawn together (:mod:`renderer.realtime`);
- **an object set on top of another** (``Placement.z_mm > 0``) has no valid
  precomputed floor field (that is for its base on the floor): its floor
  numerator is ray cast per network-grid floor point by
  :func:`floor_numerator` (the same cone sampling, towards the object's
  bounding sphere), then box-filtered 3 x 3.  Its vertex transfer and floor
  bounce keep their precomputation (the floor under it is farther away than
  they assume).

Not modelled: light bounced from one object onto another, the other
objects' floor shadows in an object's floor bounce, and the floor bounce
another object hides.
"""
from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .bounded_memo import BoundedMemo
from .errors import InputError
from .placement import Placement
from .sh import SH_COUNT, sh_basis

#: Rays per vertex and occluder cone of :func:`occlusion_transfer`.
CONE_SAMPLES = 25
#: Vertices of a receiver the mutual-shadow rays start from, at most (a seeded random
#: subset; the others take their nearest one's before the smoothing below).
MAX_CAST_VERTICES = 1500
#: Passes of 1-ring averaging over the receiver's mesh that take the Monte
#: Carlo speckle out of ``ΔT`` (each vertex's rays are independent).
SMOOTHING_PASSES = 2
#: Seed of the per-vertex direction sets.
CONE_SEED = 16
#: Largest number of objects one render takes.
MAX_OBJECTS = 64

# Object-frame vertex normals by prepared object (computed once per object).
_NORMALS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Memoised pair shadows (receiver, placement, occluder, placement) -> ΔT.
_PAIRS = BoundedMemo(256)
# Memoised ray-cast floor numerators of raised objects (see floor_numerator).
_FLOORS = BoundedMemo(16)
# Stratified sample sets by (count, samples, seed).
_SAMPLES = BoundedMemo(16)
# Their bounding spheres (object frame) and cast subsets.
_SPHERES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_SUBSETS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Their 1-ring averaging matrices, and those passes applied to the nearest cast vertex's values.
_RINGS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_SPREADS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Their ray-casting scenes (object frame).
_SCENES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Their box and inner ball, where rays need no Embree (see _cull_volume).
_VOLUMES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Their cast vertices' heights of the mesh above the tangent plane (see _self_heights).
_HEIGHTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
# Their cast vertices placed in the world, by placement (see _cast_frame).
_CAST_FRAMES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_CAST_FRAMES_LOCK = threading.Lock()


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """One object of a scene.

    Attributes
    ----------
    name : str
        Its name in the layer stack (the object node's id): masks are
        ``mask_<name>``.
    object : PreparedObject
        Mesh and PRT data (object frame).
    placement : Placement
        Where it stands on the floor.
    """

    name: str
    object: object
    placement: Placement


def check_scene(objects: Sequence[PlacedObject]) -> tuple[PlacedObject, ...]:
    """The scene as a tuple, or :class:`InputError` for an empty one, too many
    objects, or two with one name."""
    objs = tuple(objects)
    if not objs:
        raise InputError("the scene has no object: connect an object node")
    if len(objs) > MAX_OBJECTS:
        raise InputError(f"the scene has {len(objs)} objects; at most {MAX_OBJECTS} render together")
    names = [o.name for o in objs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"the scene holds object {dup[0]!r} twice: each object node may feed it once")
    for o in objs:
        o.placement.validate()
    return objs


def world_vertices(obj, placement: Placement) -> np.ndarray:
    """The object's vertices (N, 3) float64 in the world frame, mm."""
    return placement.object_to_world_points(np.asarray(obj.mesh.vertices, np.float64))


def _object_normals(obj) -> np.ndarray:
    """The object's unit vertex normals (N, 3) float64 in its own frame (built once, read-only)."""
    n = _NORMALS.get(obj)
    if n is None:
        from .prt import vertex_normals
        n = _NORMALS[obj] = vertex_normals(np.asarray(obj.mesh.vertices, np.float64), np.asarray(obj.mesh.faces))
        n.setflags(write=False)
    return n


def _object_sphere(obj) -> tuple[np.ndarray, float]:
    """:func:`bounding_sphere` in the object's own frame (built once)."""
    hit = _SPHERES.get(obj)
    if hit is None:
        v = np.asarray(obj.mesh.vertices, np.float64)
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        hit = _SPHERES[obj] = (c, float(np.linalg.norm(v - c, axis=1).max()) * (1.0 + 1e-6))
    return hit


def bounding_sphere(obj, placement: Placement) -> tuple[np.ndarray, float]:
    """Centre (3,) and radius (mm) of a sphere holding the placed object: about its box's
    centre, through its farthest vertex (tighter than the box's own sphere)."""
    centre, radius = _object_sphere(obj)
    return placement.object_to_world_points(centre), radius * float(placement.scale)


def _cast_subset(obj) -> tuple[np.ndarray, np.ndarray]:
    """The vertices the mutual-shadow rays start from (at most :data:`MAX_CAST_VERTICES`,
    a seeded random subset) and, for every vertex, the nearest of them (built once)."""
    hit = _SUBSETS.get(obj)
    if hit is None:
        v = np.asarray(obj.mesh.vertices, np.float64)
        if len(v) <= MAX_CAST_VERTICES:
            hit = (np.arange(len(v)), np.arange(len(v)))
        else:
            from scipy.spatial import cKDTree
            subset = np.sort(np.random.default_rng(CONE_SEED).choice(len(v), MAX_CAST_VERTICES, replace=False))
            hit = (subset, cKDTree(v[subset]).query(v)[1])
        _SUBSETS[obj] = hit
    return hit


def raycaster(obj):
    """open3d's ``RaycastingScene`` of the object's triangles in its own frame, built once."""
    scene = _SCENES.get(obj)
    if scene is None:
        import open3d as o3d
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(obj.mesh.vertices, np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(obj.mesh.faces, np.uint32)))
        _SCENES[obj] = scene
    return scene


def _ring_average(obj):
    """Sparse (N, N) matrix averaging each vertex with its 1-ring neighbours (built once)."""
    ring = _RINGS.get(obj)
    if ring is None:
        import scipy.sparse as sp
        f = np.asarray(obj.mesh.faces, np.int64)
        n = len(obj.mesh.vertices)
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0], np.arange(n)])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2], np.arange(n)])
        a = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        a.data[:] = 1.0                       # duplicates (shared edges) count once
        ring = _RINGS[obj] = sp.diags(1.0 / np.asarray(a.sum(axis=1)).ravel()) @ a
    return ring


#: An inner ball smaller than this share of the bounding sphere's radius is not kept (a thin or
#: hollow solid, such as a mug's wall: it would settle almost no ray).
INNER_BALL_MIN_SHARE = 0.1


def _cull_volume(obj) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(lo, hi, centre, radius)`` in the object's frame, mm (built once): a box holding every
    triangle (its vertices' float32 bounds, widened by a 1e-5 share of its size) and, for a closed
    mesh (``obj.closed``), a ball inside the solid (radius 0: none).  Rays towards an occluder
    that miss the box miss it; rays through the ball hit it (:func:`renderer.pair_kernels.rays_to_cast`).

    The ball: of 12³ points of the box, the one inside the solid (open3d's occupancy, 5 rays a
    point) farthest from the surface (open3d's distance), moved six times to the farthest of the
    3³ points about it within half that distance (which stay inside), at halving steps; checked
    inside again with 9 rays; its radius 0.999 of the distance.  Once per object, 10-50 ms (a
    sphere's centre is the slowest point to measure: every triangle is as near)."""
    hit = _VOLUMES.get(obj)
    if hit is not None:
        return hit
    v = np.asarray(obj.mesh.vertices, np.float32).astype(np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    margin = 1e-5 * float(np.max(hi - lo)) + 1e-6
    ball = _inner_ball(obj, lo, hi) if getattr(obj, "closed", False) else None
    centre, radius = ball if ball is not None else (0.5 * (lo + hi), 0.0)
    hit = _VOLUMES[obj] = (lo - margin, hi + margin, centre, radius)
    return hit


def _inner_ball(obj, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre (3,) and radius of a ball inside the closed mesh ``obj`` whose vertices lie in the
    box ``lo``-``hi`` (see :func:`_cull_volume`), or None."""
    import open3d as o3d
    scene = raycaster(obj)

    def depth(points: np.ndarray) -> np.ndarray:       # distance to the surface
        return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy().astype(np.float64)

    def inside(points: np.ndarray, rays: int) -> np.ndarray:
        return scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32)), nsamples=rays).numpy() > 0.5

    axes = [np.linspace(lo[k], hi[k], 14)[1:-1] for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid[inside(grid, 5)]
    if not len(grid):
        return None
    depths = depth(grid)
    best, best_depth = grid[np.argmax(depths)], float(depths.max())
    # 3³ points about the best within half its depth (so inside the solid), at halving steps
    offsets = np.stack(np.meshgrid(*[np.array([-1.0, 0.0, 1.0])] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    step = 0.5 * best_depth / np.sqrt(3.0)
    for _ in range(6):
        near = best + offsets * min(step, 0.5 * best_depth / np.sqrt(3.0))
        d = depth(near)
        if float(d.max()) > best_depth:
            best, best_depth = near[np.argmax(d)], float(d.max())
        else:
            step *= 0.5
    if best_depth <= INNER_BALL_MIN_SHARE * _object_sphere(obj)[1] or not inside(best[None], 9)[0]:
        return None
    return best, 0.999 * best_depth


def _spreading(obj):
    """Sparse (N, P) float64 matrix from the cast vertices' values (:func:`_cast_subset`) to every
    vertex's: each vertex takes its nearest cast vertex's, then :data:`SMOOTHING_PASSES` of
    :func:`_ring_average` (built once; ``ΔT = _spreading(obj) @ cast``)."""
    m = _SPREADS.get(obj)
    if m is None:
        import scipy.sparse as sp
        subset, nearest = _cast_subset(obj)
        m = sp.csr_matrix((np.ones(len(nearest)), (np.arange(len(nearest)), nearest)),
                          shape=(len(nearest), len(subset)))
        ring = _ring_average(obj)
        for _ in range(SMOOTHING_PASSES):
            m = ring @ m
        m = m.tocsr()
        m.sum_duplicates()
        m.sort_indices()
        m = _SPREADS[obj] = sp.csr_matrix((m.data, m.indices.astype(np.int64), m.indptr.astype(np.int64)),
                                          shape=m.shape)
    return m


_raycaster = raycaster     # the old private name


def _hits(obj, placement: Placement, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(P,) bool: does the ray from world ``origins`` (P, 3) along ``dirs`` (P, 3) hit the
    placed object (cast in its object frame, where its scene is built once)."""
    o = placement.world_to_object_points(origins)
    d = dirs @ placement.rotation()          # world to object: R^T d, row vectors
    return _occluded(obj, np.concatenate([o, d], axis=1).astype(np.float32))


def _occluded(obj, rays: np.ndarray) -> np.ndarray:
    """(R,) bool: does each of ``rays`` (R, 6) float32 (origin, direction in ``obj``'s own frame)
    hit ``obj`` (open3d's ``test_occlusions`` on its scene)."""
    import open3d as o3d
    return raycaster(obj).test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)


def _cone_directions(axis: np.ndarray, cos_max: np.ndarray, u: np.ndarray, cphi: np.ndarray,
                     sphi: np.ndarray) -> np.ndarray:
    """Unit directions (P, S, 3) float32 uniform in solid angle in the cones about ``axis`` (P, 3)
    of half-angle ``acos(cos_max)`` (P,), from stratified ``u`` (P, S) in [0, 1) and the cosine
    and sine of the azimuths (P, S) (see :func:`_samples`)."""
    axis = np.asarray(axis, np.float32)
    cos_t = (1.0 - u * (1.0 - cos_max[:, None])).astype(np.float32)
    sin_t = np.sqrt(np.maximum(np.float32(0.0), 1.0 - cos_t * cos_t))
    helper = np.zeros_like(axis)
    tilted = np.abs(axis[:, 2]) < 0.9
    helper[tilted, 2] = 1.0
    helper[~tilted, 0] = 1.0
    t1 = np.cross(axis, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(axis, t1)
    local = np.empty(u.shape + (3,), np.float32)
    local[..., 0] = sin_t * cphi
    local[..., 1] = sin_t * sphi
    local[..., 2] = cos_t
    return np.matmul(local, np.stack([t1, t2, axis], axis=1))     # rows of the frame: t1, t2, axis


def _samples(count: int, samples: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``u``, ``cos 2πv``, ``sin 2πv`` (count, S) float32 of :func:`_stratified` (memoised)."""
    key = (count, samples, seed)
    hit = _SAMPLES.get(key)
    if hit is None:
        u, v = _stratified(count, samples, seed)
        hit = (u.astype(np.float32), np.cos(2.0 * np.pi * v).astype(np.float32),
               np.sin(2.0 * np.pi * v).astype(np.float32))
        _SAMPLES.put(key, hit)
    return hit


def _stratified(count: int, samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(count, samples) pairs: a jittered sqrt(S) x sqrt(S) grid per point (S rounded to a square)."""
    side = max(1, int(round(np.sqrt(samples))))
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    i, j = i.ravel(), j.ravel()
    u = (i[None, :] + rng.random((count, side * side))) / side
    v = (j[None, :] + rng.random((count, side * side))) / side
    return u, v


def occlusion_transfer(objects: Sequence[PlacedObject], index: int, *, samples: int = CONE_SAMPLES,
                       seed: int = CONE_SEED, occluders: Sequence = ()) -> np.ndarray | None:
    """The light the other objects take from each vertex of ``objects[index]``.

    Parameters
    ----------
    objects : sequence of PlacedObject
        The scene.
    index : int
        The object whose vertices receive the shadow.
    samples : int
        Rays per vertex and occluder (rounded to a square number).
    seed : int
        Seed of the per-vertex direction sets.
    occluders : sequence
        More things that block light and receive none here, each with
        ``object`` (its ``mesh``) and ``placement`` (the real boxes of
        :mod:`renderer.real_boxes`).

    Returns
    -------
    (N, 9) float32 or None
        ``ΔT`` in the **world** SH basis (``ΔT @ c`` is the radiance a white
        Lambertian vertex loses under world lighting ``c``; subtract it from
        ``T @ c_obj``), or None when no other object can shadow it.
    """
    from .pair_kernels import spread
    me = objects[index]
    total = None
    others = [o for k, o in enumerate(objects) if k != index] + list(occluders)
    for other in others:
        part = _pair_blocked(me.object, me.placement, other.object, other.placement, samples, seed)
        if part is not None:
            total = part.copy() if total is None else total + part
    # the occluders' sums, then spread and smoothed once (the smoothing is linear)
    return None if total is None else spread(_spreading(me.object), total)


def _pair_blocked(obj, placement: Placement, other, other_placement: Placement, samples: int,
                  seed: int) -> np.ndarray | None:
    """``Σ w Y(d)`` (P, 9) float64 of ``obj``'s cast vertices (:func:`_cast_subset`) over their rays
    that the one occluder ``other`` blocks, or None (memoised on the two objects and placements:
    dragging one object of three re-casts only the pairs it is in)."""
    key = (id(obj), placement, id(other), other_placement, samples, seed)
    hit = _PAIRS.get(key)
    if hit is not None and hit[0] is obj and hit[1] is other:
        return hit[2]
    out = _cast_pair(obj, placement, other, other_placement, samples, seed)
    _PAIRS.put(key, (obj, other, out))
    return out


def _self_heights(obj) -> np.ndarray:
    """(P,) float64: for each cast vertex (:func:`_cast_subset`), the greatest height of the object's
    mesh above the vertex's tangent plane, ``max_j n·(v_j - p)`` in its own frame, mm (built once).

    A vertex whose mesh lies at most this high cannot see itself along any ray that leaves above
    the plane from higher up (the mutual-shadow rays start ``eps`` along the normal): its rays need
    no self test.  The maximum of a linear function over the mesh is at a vertex of its convex hull.
    """
    h = _HEIGHTS.get(obj)
    if h is None:
        v = np.asarray(obj.mesh.vertices, np.float64)
        subset, _ = _cast_subset(obj)
        from scipy.spatial import ConvexHull, QhullError
        try:
            hull = v[ConvexHull(v).vertices]
        except (QhullError, ValueError):      # flat or degenerate (qhull refuses): every vertex counts
            hull = v
        n = _object_normals(obj)[subset]
        h = (n @ hull.T).max(axis=1) - np.einsum("ij,ij->i", n, v[subset])
        h.setflags(write=False)
        _HEIGHTS[obj] = h
    return h


def _cast_frame(obj, placement: Placement) -> tuple[np.ndarray, np.ndarray, float]:
    """The cast vertices (:func:`_cast_subset`) placed: world positions (P, 3) float64 mm, unit
    normals (P, 3) float64, and the rays' offset along them, mm.  Only the cast vertices are
    moved (a 10,000-vertex mug casts from 1,500); kept for the object's last few placements, as
    dragging another object re-casts this one's pairs where it stands (callers do not write
    them; they stay writable so the compiled kernels see the arrays they were compiled for)."""
    kept = _CAST_FRAMES.get(obj)
    if kept is None:
        with _CAST_FRAMES_LOCK:
            kept = _CAST_FRAMES.setdefault(obj, BoundedMemo(4))
    hit = kept.get(placement)
    if hit is not None:
        return hit
    subset, _ = _cast_subset(obj)
    p = placement.object_to_world_points(np.asarray(obj.mesh.vertices, np.float64)[subset])
    n = _object_normals(obj)[subset] @ placement.rotation().T
    out = (p, n, 1e-4 * max(1.0, float(np.abs(p).max())))
    kept.put(placement, out)
    return out


def _cast_pair(obj, placement: Placement, other, other_placement: Placement, samples: int,
               seed: int) -> np.ndarray | None:
    """``Σ w Y(d)`` (P, 9) float64 per cast vertex of ``obj`` over its rays blocked by ``other``
    and not by itself, or None (:func:`occlusion_transfer` spreads and smooths the sum)."""
    from . import pair_kernels as pk
    from .cone_kernels import cone_rays
    p, n, eps = _cast_frame(obj, placement)
    centre, radius = bounding_sphere(other, other_placement)
    axis, cos_max, live = pk.cone_setup(p, n, centre, radius)
    if not len(live):
        return None
    u, cphi, sphi = _samples(len(p), samples, seed)
    # Only directions above the horizon count: T has no light from below it (the floor).
    origins, dirs, weight, ray_vertex = cone_rays(p, n, axis, cos_max, u, cphi, sphi, eps, rows=live)
    if not len(dirs):
        return None
    # Embree only for the rays whose answer the occluder's box and inner ball leave open
    rays, rows, hit = pk.rays_to_cast(origins, dirs, other_placement.world_to_object(), other_placement.rotation(),
                                      _cull_volume(other))
    if len(rows):
        hit[rows] = _occluded(other, rays)
    if not np.any(hit):
        return None
    safe = _self_heights(obj) * float(placement.scale) < 0.5 * eps
    check = pk.self_candidates(hit, ray_vertex, safe)
    self_blocked = np.zeros(0, bool)
    if len(check):
        self_blocked = _occluded(obj, pk.rays_in_frame(origins, dirs, placement.world_to_object(),
                                                       placement.rotation(), rows=check))
    cast, blocked = pk.accumulate_blocked(hit, ray_vertex, safe, self_blocked, dirs, weight, len(p))
    if not blocked:
        return None
    cast.setflags(write=False)
    return cast


#: Rays per floor point of :func:`floor_numerator`.
FLOOR_SAMPLES = 25
#: Floor points whose cone towards the object holds less cosine-weighted
#: solid angle than this (of the sky's 1) are left unshadowed.
FLOOR_MIN_SHARE = 3e-3


def floor_numerator(placed: PlacedObject, floor_points: np.ndarray, on_floor: np.ndarray, *,
                    samples: int = FLOOR_SAMPLES, seed: int = CONE_SEED) -> np.ndarray:
    """Floor shadow numerators ``N_i(x) = ∫_{z>0} Y_i cosθ/π S_F dω`` of one placed object, ray cast.

    Parameters
    ----------
    placed : PlacedObject
        The object (any height ``z_mm``).
    floor_points : (h, w, 3) float
        World floor points (z = 0) of the network grid, mm.
    on_floor : (h, w) bool
        Which grid pixels see the floor.
    samples, seed : int
        Rays per floor point (rounded to a square) and the seed of their directions.

    Returns
    -------
    (h, w, 9) float32
        World SH basis; 0 off the floor and where the object's cone is negligible.
    """
    key = (id(placed.object), placed.placement, id(floor_points), id(on_floor), samples, seed)
    hit = _FLOORS.get(key)
    if hit is not None and hit[0] is placed.object and hit[1] is floor_points:
        return hit[2]
    out = _cast_floor(placed, floor_points, on_floor, samples, seed)
    out.setflags(write=False)
    _FLOORS.put(key, (placed.object, floor_points, out))
    return out


def _cast_floor(placed: PlacedObject, floor_points: np.ndarray, on_floor: np.ndarray, samples: int,
                seed: int) -> np.ndarray:
    h, w = on_floor.shape
    out = np.zeros((h * w, SH_COUNT), np.float64)
    pts = np.asarray(floor_points, np.float64).reshape(-1, 3)
    centre, radius = bounding_sphere(placed.object, placed.placement)
    to_c = centre - pts
    dist = np.linalg.norm(to_c, axis=1)
    sin_max = np.clip(radius / np.maximum(dist, 1e-9), 0.0, 1.0)
    axis = to_c / np.maximum(dist, 1e-9)[:, None]
    # Cosine-weighted share of the cone, at most sin² of its half-angle: skip the negligible.
    live = np.flatnonzero(on_floor.reshape(-1) & (sin_max ** 2 > FLOOR_MIN_SHARE) & (axis[:, 2] > -sin_max))
    if len(live):
        inside = dist[live] <= radius
        ax = np.where(inside[:, None], [[0.0, 0.0, 1.0]], axis[live])
        cos_max = np.where(inside, 0.0, np.sqrt(1.0 - sin_max[live] ** 2))
        u, cphi, sphi = _samples(h * w, samples, seed)
        d = _cone_directions(ax, cos_max, u[live], cphi[live], sphi[live])
        weight = np.where(d[..., 2] > 0.0, d[..., 2], 0.0) * (2.0 * (1.0 - cos_max) / d.shape[1])[:, None]
        origins = np.broadcast_to(pts[live][:, None, :], d.shape).reshape(-1, 3)
        hit = _hits(placed.object, placed.placement, origins, d.reshape(-1, 3)).reshape(weight.shape)
        w_hit = np.where(hit, weight, 0.0)
        out[live] = np.einsum("ps,psk->pk", w_hit, sh_basis(d))
    import cv2
    grid = out.reshape(h, w, SH_COUNT).astype(np.float32)
    blurred = cv2.blur(grid, (3, 3), borderType=cv2.BORDER_REPLICATE).reshape(h, w, SH_COUNT)
    return blurred * on_floor[..., None]

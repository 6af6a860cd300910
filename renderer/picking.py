"""Picking and placing objects with the mouse (issue 16): which object or
floor point a pixel shows, and where an object may go without passing into
the others.

Everything is cast with open3d's Embree (``RaycastingScene``) against each
prepared object's triangles in its own frame, built once per object
(:func:`renderer.multi_object.raycaster`); world rays are taken into the
object frame with ``Placement.world_to_object``, so no scene is rebuilt while
an object moves.

**pick** (:func:`pick`): the ray through a pixel against the floor plane
z = 0 and every placed object; the nearest hit wins.

**The vertical model of contact.**  Placement works on vertical lines.  At
a floor point ``p``, an object occupies the interval ``[bottom(p), top(p)]``
between the first hit of an upward ray from below and of a downward ray from
above (so each object counts as filled between its lowest and highest
surface on every vertical line: exact for shapes that every vertical line
meets in one interval, such as boxes, spheres, cylinders; a mug's handle
hole or the space under an arch counts as filled).  Two objects
interpenetrate when, on some vertical line, their intervals overlap by more
than :data:`TOUCH_MM`; that is exact for such shapes, up to the sampling
of the lines: the moving object's *footprint samples*, a
:data:`FOOTPRINT_GRID` x :data:`FOOTPRINT_GRID` grid over its floor box
(kept where the object is) and up to :data:`MAX_VERTEX_SAMPLES` of its
vertices' floor positions, moved 0.5 % towards the box centre.

**Rules**

- :func:`rest_height` (set down from above): the height ``z`` of the
  moving object's base when it is lowered at ``(x, y)`` from above
  everything until it touches another object or the floor:
  ``z = max(0, max_{i,k} top_k(p_i) - b_i)`` over footprint samples ``i``
  (``b_i`` the moving object's bottom above its base there) and the other
  objects ``k`` under them.  Never interpenetrating (vertical model).
- :func:`slide_to_contact` (dragging along the floor or along a top): the
  object moves on the straight segment from the start to the target in
  steps of at most :data:`SLIDE_STEP_FRACTION` of its footprint radius; at
  each step it settles onto the highest surface under it that is at most
  :data:`STEP_MM` above its current base (so it steps down off an edge, onto
  a lower top or the floor, and over seams, but does not climb a wall); the
  first step where it would interpenetrate another object is the contact:
  the move stops at the last free position, refined by bisection to
  :data:`CONTACT_TOLERANCE_MM`.  **Climb**: when the target point itself
  (the object's origin there) lies on another object's footprint (its
  vertical line meets that object), the object is set on top instead:
  ``(target, rest_height(target))``.  Objects that already interpenetrate the
  moving one at the start are ignored for that move, so two objects loaded
  overlapping can be pulled apart.  Objects resting on the moving one stay
  where they are (they neither ride along nor fall), and rotating or scaling
  is not checked.
"""
from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .multi_object import PlacedObject, raycaster

#: Interval overlap (mm) that still counts as touching, not interpenetrating.
TOUCH_MM = 0.5
#: Largest rise (mm) a slide steps up without counting it as a wall.
STEP_MM = 1.0
#: Footprint grid per side (odd: the centre lines are sampled).
FOOTPRINT_GRID = 25
#: Vertices (at most) whose floor positions join the footprint samples.
MAX_VERTEX_SAMPLES = 512
#: Slide steps: at most this fraction of the moving object's footprint radius.
SLIDE_STEP_FRACTION = 0.1
#: Where bisection stops refining a contact (mm along the path).
CONTACT_TOLERANCE_MM = 0.25
#: Most slide steps one call takes (a longer path takes longer steps).
MAX_SLIDE_STEPS = 400

_FOOTPRINTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


@dataclass(frozen=True)
class Hit:
    """What a pixel's ray meets first.

    Attributes
    ----------
    kind : str
        ``"floor"`` or ``"object"``.
    name : str or None
        The object's name (its node id); None on the floor.
    point_world : (3,) float64
        The hit point, world mm.
    normal : (3,) float64
        Unit surface normal there, world frame (``(0, 0, 1)`` on the floor).
    distance : float
        Along the ray from the camera, mm.
    """

    kind: str
    name: str | None
    point_world: np.ndarray
    normal: np.ndarray
    distance: float


@dataclass(frozen=True)
class Move:
    """Where :func:`slide_to_contact` put the object: ``x, y, z`` (mm);
    ``contact``: stopped against another object before the target;
    ``climbed``: set on top at the target (the target was on another object)."""

    x: float
    y: float
    z: float
    contact: bool = False
    climbed: bool = False


# ------------------------------------------------------------------ rays
def _cast(placed: PlacedObject, origins: np.ndarray, dirs: np.ndarray):
    """``(t, normal_world)``: world rays (P, 3) against the placed object's
    triangles; ``t`` (P,) is in the world rays' parameter (inf: no hit)."""
    import open3d as o3d
    pl = placed.placement
    o = pl.world_to_object_points(origins)
    d = (np.asarray(dirs, np.float64) @ pl.rotation()) / float(pl.scale)   # R^T d / s: the same t
    rays = np.concatenate([o, d], axis=1).astype(np.float32)
    ans = raycaster(placed.object).cast_rays(o3d.core.Tensor(rays))
    t = ans["t_hit"].numpy().astype(np.float64)
    n = ans["primitive_normals"].numpy().astype(np.float64) @ pl.rotation().T
    return t, n


def _vertical_extent(placed: PlacedObject, xy: np.ndarray):
    """``(bottom, top)`` (P,) world heights where the vertical lines at
    ``xy`` (P, 2) meet the placed object (NaN where they miss it)."""
    _, r = _sphere(placed)
    z_hi = float(placed.placement.z_mm) + 4.0 * r + 1.0
    n = len(xy)
    if n == 0:
        return np.empty(0), np.empty(0)
    down_o = np.column_stack([xy, np.full(n, z_hi)])
    up_o = np.column_stack([xy, np.full(n, -1.0 - 1e-3 * z_hi)])
    t_down, _ = _cast(placed, down_o, np.tile([0.0, 0.0, -1.0], (n, 1)))
    t_up, _ = _cast(placed, up_o, np.tile([0.0, 0.0, 1.0], (n, 1)))
    top = np.where(np.isfinite(t_down), z_hi - t_down, np.nan)
    bottom = np.where(np.isfinite(t_up), up_o[:, 2] + t_up, np.nan)
    return bottom, top


def _sphere(placed: PlacedObject) -> tuple[np.ndarray, float]:
    from .multi_object import bounding_sphere
    return bounding_sphere(placed.object, placed.placement)


def footprint_radius(placed: PlacedObject) -> float:
    """Radius (mm) of a vertical cylinder about the placed object's origin holding it."""
    c = np.asarray(placed.object.box_corners, np.float64)[:, :2]
    return float(np.hypot(c[:, 0], c[:, 1]).max()) * float(placed.placement.scale)


# ------------------------------------------------------------------ pick
def pick(camera, width: int, height: int, pixel, objects: Sequence[PlacedObject],
         exclude: Sequence[str] = ()) -> Hit | None:
    """The first thing the ray through ``pixel`` ``(col, row)`` of a
    ``width`` x ``height`` photo meets: one of ``objects`` (except those named
    in ``exclude``) or the floor; None when it meets neither (above the
    horizon, nothing in the way)."""
    px = np.asarray(pixel, np.float64).reshape(1, 2)
    d = camera.pixel_rays(px, width, height)[0]
    eye = np.asarray(camera.position(), np.float64)
    best: Hit | None = None
    if d[2] < -1e-12:
        t = -eye[2] / d[2]
        p = eye + t * d
        p[2] = 0.0
        best = Hit("floor", None, p, np.array([0.0, 0.0, 1.0]), float(t))
    for placed in objects:
        if placed.name in exclude:
            continue
        t, n = _cast(placed, eye[None, :], d[None, :])
        if np.isfinite(t[0]) and t[0] > 0 and (best is None or t[0] < best.distance):
            normal = n[0] / max(np.linalg.norm(n[0]), 1e-12)
            if normal @ d > 0:        # the back of a face: report the side the ray came from
                normal = -normal
            best = Hit("object", placed.name, eye + t[0] * d, normal, float(t[0]))
    return best


# ------------------------------------------------------------------ footprint
def _footprint(obj):
    """Object-frame footprint samples of a prepared object: ``(xy (K, 2),
    bottom (K,), top (K,))`` (heights above its base, object mm), built once."""
    with _LOCK:
        hit = _FOOTPRINTS.get(obj)
    if hit is not None:
        return hit
    from .placement import Placement
    v = np.asarray(obj.mesh.vertices, np.float64)
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    inset = 1e-3 * np.maximum(hi - lo, 1e-6)
    gx = np.linspace(lo[0] + inset[0], hi[0] - inset[0], FOOTPRINT_GRID)
    gy = np.linspace(lo[1] + inset[1], hi[1] - inset[1], FOOTPRINT_GRID)
    grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    centre = 0.5 * (lo + hi)
    step = max(1, len(v) // MAX_VERTEX_SAMPLES)
    verts = v[::step, :2]
    verts = verts + 0.005 * (centre - verts)
    xy = np.concatenate([grid, verts])
    bottom, top = _vertical_extent(PlacedObject("", obj, Placement()), xy)
    keep = np.isfinite(bottom) & np.isfinite(top)
    out = (xy[keep], bottom[keep], top[keep])
    for a in out:
        a.setflags(write=False)
    with _LOCK:
        _FOOTPRINTS[obj] = out
    return out


def _samples_at(moving: PlacedObject, x: float, y: float):
    """World footprint samples of ``moving`` with its origin at ``(x, y)``:
    ``(xy (K, 2), bottom (K,), top (K,))``, heights above its base (world mm)."""
    xy, bottom, top = _footprint(moving.object)
    pl = moving.placement
    s = float(pl.scale)
    r = pl.rotation()[:2, :2]
    world = (xy @ r.T) * s + np.array([x, y])
    return world, bottom * s, top * s


def _split(objects: Sequence[PlacedObject], moving_name: str) -> tuple[PlacedObject, list[PlacedObject]]:
    moving = [o for o in objects if o.name == moving_name]
    if not moving:
        raise KeyError(f"no object named {moving_name!r} in the scene")
    return moving[0], [o for o in objects if o.name != moving_name]


def _near(moving: PlacedObject, others: Sequence[PlacedObject], x: float, y: float) -> list[PlacedObject]:
    """The others whose floor circles reach the moving object's at ``(x, y)``."""
    r = footprint_radius(moving)
    out = []
    for o in others:
        if math.hypot(float(o.placement.x_mm) - x, float(o.placement.y_mm) - y) <= r + footprint_radius(o) + 1.0:
            out.append(o)
    return out


def _extents(moving: PlacedObject, others: Sequence[PlacedObject], x: float, y: float):
    """The moving object's samples at ``(x, y)`` and, per near other object,
    its ``(bottom, top)`` on the samples' vertical lines."""
    xy, b, u = _samples_at(moving, x, y)
    return (xy, b, u), [_vertical_extent(o, xy) for o in _near(moving, others, x, y)]


def rest_height(objects: Sequence[PlacedObject], moving_name: str, x: float, y: float) -> float:
    """Height (mm, >= 0) of the moving object's base when it is set down at
    floor position ``(x, y)`` from above: on top of whatever is under its
    footprint, 0 on the floor (module notes)."""
    moving, others = _split(objects, moving_name)
    (_, b, _), ext = _extents(moving, others, x, y)
    z = 0.0
    for _, top in ext:
        if np.any(np.isfinite(top)):
            z = max(z, float(np.nanmax(top - b)))
    return max(0.0, z)


def _settle(b, u, ext, z: float) -> tuple[float, bool]:
    """``(z', blocked)``: the base height after settling from ``z`` onto the
    highest surface at most :data:`STEP_MM` above it, and whether the object
    at ``z'`` interpenetrates one of the extents."""
    support = 0.0
    for _, top in ext:
        cand = top - b
        ok = np.isfinite(cand) & (cand <= z + STEP_MM)
        if np.any(ok):
            support = max(support, float(cand[ok].max()))
    return support, _overlaps(b, u, ext, support)


def _overlaps(b, u, ext, z: float) -> bool:
    for bottom, top in ext:
        live = np.isfinite(top)
        if np.any(live & (z + b < top - TOUCH_MM) & (z + u > bottom + TOUCH_MM)):
            return True
    return False


def interpenetrates(objects: Sequence[PlacedObject], moving_name: str, x: float | None = None,
                    y: float | None = None, z: float | None = None) -> list[str]:
    """Names of the objects the moving one interpenetrates (vertical model),
    at ``(x, y, z)`` (default: where it is)."""
    moving, others = _split(objects, moving_name)
    pl = moving.placement
    x = float(pl.x_mm) if x is None else float(x)
    y = float(pl.y_mm) if y is None else float(y)
    z = float(pl.z_mm) if z is None else float(z)
    xy, b, u = _samples_at(moving, x, y)
    return [o.name for o in _near(moving, others, x, y) if _overlaps(b, u, [_vertical_extent(o, xy)], z)]


def top_at(objects: Sequence[PlacedObject], x: float, y: float, exclude: Sequence[str] = ()) -> tuple[str | None, float]:
    """``(name, height)`` of the highest top among the objects (but those in
    ``exclude``) that the vertical line at ``(x, y)`` meets; ``(None, 0.0)``
    where it meets none (the floor)."""
    best, best_top = None, 0.0
    for o in objects:
        if o.name in exclude:
            continue
        _, top = _vertical_extent(o, np.array([[x, y]], np.float64))
        if np.isfinite(top[0]) and (best is None or top[0] > best_top):
            best, best_top = o.name, float(top[0])
    return best, best_top


def on_footprint(objects: Sequence[PlacedObject], moving_name: str, x: float, y: float) -> str | None:
    """The other object whose vertical line at ``(x, y)`` meets it (the highest), or None."""
    _split(objects, moving_name)
    return top_at(objects, x, y, exclude=(moving_name,))[0]


def slide_to_contact(objects: Sequence[PlacedObject], moving_name: str, start_xy, target_xy,
                     start_z: float | None = None) -> Move:
    """Move the object from ``start_xy`` (base at ``start_z``, default its
    placement's z) towards ``target_xy`` without passing into the others:
    it slides to contact, or climbs onto the top when the target is on
    another object (module notes).  Returns where it ends."""
    moving, others = _split(objects, moving_name)
    x0, y0 = (float(v) for v in start_xy)
    x1, y1 = (float(v) for v in target_xy)
    z = float(moving.placement.z_mm if start_z is None else start_z)
    if on_footprint(objects, moving_name, x1, y1) is not None:
        return Move(x1, y1, rest_height(objects, moving_name, x1, y1), climbed=True)
    # objects it already interpenetrates do not stop this move
    xy0, b, u = _samples_at(moving, x0, y0)
    stuck = {o.name for o in _near(moving, others, x0, y0) if _overlaps(b, u, [_vertical_extent(o, xy0)], z)}
    others = [o for o in others if o.name not in stuck]
    length = math.hypot(x1 - x0, y1 - y0)
    if length == 0.0:
        (_, b, u), ext = _extents(moving, others, x0, y0)
        zs, _ = _settle(b, u, ext, z)
        return Move(x0, y0, zs)
    step = max(SLIDE_STEP_FRACTION * footprint_radius(moving), length / MAX_SLIDE_STEPS, 1e-3)
    n = max(1, int(math.ceil(length / step)))

    def at(f: float, z_from: float) -> tuple[float, bool]:
        (_, bb, uu), ext = _extents(moving, others, x0 + f * (x1 - x0), y0 + f * (y1 - y0))
        return _settle(bb, uu, ext, z_from)

    free_f, free_z = 0.0, z
    for k in range(1, n + 1):
        f = k / n
        zk, blocked = at(f, free_z)
        if not blocked:
            free_f, free_z = f, zk
            continue
        lo, hi = free_f, f
        while (hi - lo) * length > CONTACT_TOLERANCE_MM:
            mid = 0.5 * (lo + hi)
            zm, bm = at(mid, free_z)
            if bm:
                hi = mid
            else:
                lo, free_z = mid, zm
        return Move(x0 + lo * (x1 - x0), y0 + lo * (y1 - y0), free_z, contact=True)
    return Move(x1, y1, free_z)

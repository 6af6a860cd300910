"""Per-vertex values of the real-time draws (:mod:`renderer.realtime`): each object's
colour-layer values under the lighting (direct transfer, less what the other objects
block, plus the floor bounce; per channel under an RGB lighting) and its mirror image's
direct light (plus, with ``mirror_light="floor"``, the mirror floor's light); the checks
of the lighting, floor albedo, mirror light and floor bounce; the world-frame triangles
of a scene's objects.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import prt
from .bounded_memo import BoundedMemo
from .errors import InputError
from .multi_object import PlacedObject, occlusion_transfer
from .placement import Placement
from .realtime_object import _Geometry
from .sh import SH_COUNT


@functools.lru_cache(maxsize=64)
def sh_yaw_rotation(yaw_deg: float) -> np.ndarray:
    """(9, 9) float64 read-only ``M`` with ``c_obj = M c``: the world lighting seen by an object
    yawed by ``yaw_deg`` degrees (:func:`renderer.prt.object_frame_lighting`), memoised (a drag
    frame's other objects keep their yaw, and the floor shadows and vertex values both need it)."""
    m = prt.object_frame_lighting(np.eye(SH_COUNT), float(yaw_deg)).T.copy()
    m.setflags(write=False)
    return m


def _check_lighting(c) -> np.ndarray:
    a = np.asarray(c, dtype=np.float64)
    if a.shape != (SH_COUNT,) or not np.all(np.isfinite(a)):
        raise InputError(f"lighting: expected 9 finite SH coefficients, got shape {a.shape}")
    return a


def _check_lighting_rgb(c_rgb) -> np.ndarray | None:
    if c_rgb is None:
        return None
    a = np.asarray(c_rgb, dtype=np.float64)
    if a.shape != (SH_COUNT, 3) or not np.all(np.isfinite(a)):
        raise InputError(f"RGB lighting: expected 9 x 3 finite SH coefficients, got shape {a.shape}")
    return a


def _rgb_vertex_values(albedo: np.ndarray, transfer: np.ndarray, bounce: np.ndarray, m_rot: np.ndarray,
                       c_rgb: np.ndarray, rho: float, blocked: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex colours (N, 3) float32 under an RGB lighting:
    ``albedo[:, k] (T + ρ T^b) M c_rgb[:, k]``.

    Parameters
    ----------
    albedo : (N, 3) float
        Linear albedo per vertex.
    transfer, bounce : (N, 9) float
        Direct (float64) and floor-bounce transfer per vertex, object-frame basis.
    m_rot : (9, 9) float64
        World to object frame SH rotation (``c_obj = M c``).
    c_rgb : (9, 3) float64
        World-frame RGB lighting, columns R, G, B.
    rho : float
        Floor albedo of the bounce (0: none).
    blocked : (N, 9) float, optional
        World-basis transfer the other objects block
        (:func:`renderer.multi_object.occlusion_transfer`), subtracted from
        the direct light.

    One matrix product per channel, the very operations of the monochrome
    path (``transfer @ (M @ c[:, None])``, the bounce alike, then the albedo
    product), so that a grey lighting (three equal columns ``c``) gives that
    path's floats exactly.
    """
    n = len(transfer)
    lit = np.empty((n, 3))
    b64 = np.asarray(bounce, np.float64) if rho > 0.0 else None   # what ``bounce @ float64`` casts to anyway
    for k in range(3):
        light = np.ascontiguousarray(c_rgb[:, k])[:, None]        # (9, 1), laid out as the monochrome c[:, None]
        obj_light = m_rot @ light
        direct = transfer @ obj_light
        if blocked is not None:
            direct = direct - np.asarray(blocked, np.float64) @ light
        lit[:, k] = (direct + rho * (b64 @ obj_light) if b64 is not None else direct)[:, 0]
    return (np.asarray(albedo, np.float64) * lit).astype(np.float32)


def _vertex_values(albedo: np.ndarray, transfer: np.ndarray) -> np.ndarray:
    """Per-vertex colours (N, 3B) float32 from albedo (N, 3) and lit transfer (N, B), basis-major."""
    n, nb = transfer.shape
    return (albedo[:, None, :] * transfer[:, :, None]).reshape(n, 3 * nb).astype(np.float32)


@dataclass
class _ObjectPart:
    """One object's share of a frame: its vertex values and mirror image (its SH rotation is
    :func:`sh_yaw_rotation` of its yaw)."""

    values: np.ndarray                #: (N, 3B) float32 colour-layer vertex values
    geometry: _Geometry | None        #: world-frame triangles (several objects), else None
    mirror_geometry: _Geometry        #: its mirror image (object frame for one object)
    mirror_values: np.ndarray         #: (M, 3B) direct-light vertex values of the mirror image
    mirror_closed: bool


def _object_values(placed: PlacedObject, objects, index: int, light: np.ndarray, c_rgb, rho: float,
                   per_basis: bool, several: bool, mutual: bool = True, mirror_rho: float = 0.0,
                   mirror_bounce: bool = False, occluders=()) -> _ObjectPart:
    """Vertex values of ``objects[index]`` under ``light`` (9, B) (and ``c_rgb`` for the colour
    layer): direct light ``T M light`` less what the other objects block (world basis ``ΔT``),
    plus ``ρ`` times the floor bounce; and the mirror image's direct light, plus, with
    ``mirror_rho`` > 0, ``mirror_rho`` times the mirror bounce ``T^m M light`` (the light a
    mirror floor of that reflectance sends up, :func:`renderer.prt.mirror_bounce_transfer`;
    nothing where the PRT data has no ``mirror``).  With ``mirror_bounce`` the colour layer's
    floor bounce is the mirror bounce ``ρ T^m`` instead of the Lambertian ``ρ T^b`` (a floor
    known to be specular; ``T^b`` where the PRT data has no ``mirror``).  With ``several``
    the triangles are moved into the world frame.  ``occluders`` (the real boxes of
    :mod:`renderer.real_boxes`) block the direct light as the other objects do."""
    obj, placement = placed.object, placed.placement
    m_rot = sh_yaw_rotation(placement.yaw_deg)                                # c_obj = M c
    nb = light.shape[1]
    transfer = obj.prt.transfer.astype(np.float64)
    bounce = obj.prt.mirror if mirror_bounce and obj.prt.mirror is not None else obj.prt.bounce
    # (N, 9) world basis; real boxes (``occluders``) block light whether or not the objects do
    blocked = occlusion_transfer(objects if mutual else objects[index:index + 1], index if mutual else 0,
                                 occluders=occluders) if several and (mutual or occluders) else None

    def direct_light() -> np.ndarray:
        """``T M light`` less what the other objects block, (N, B) float64."""
        d = transfer @ (m_rot @ light)
        return d if blocked is None else d - blocked.astype(np.float64) @ light

    if c_rgb is not None and not per_basis:
        # The colour layer per channel; the mirror image, if it draws this
        # mesh, gets the monochrome direct light below.
        values = _rgb_vertex_values(obj.mesh.albedo, transfer, bounce, m_rot, c_rgb, rho, blocked)
        direct = mono_values = None
    else:
        direct = direct_light()                                                 # (N, B)
        # The floor bounce: one more vector per vertex.
        lit = direct + rho * (bounce @ (m_rot @ light)) if rho > 0.0 else direct
        values = mono_values = _vertex_values(obj.mesh.albedo, lit)              # (N, 3B)
    lod = obj.net
    floor_light = mirror_rho > 0.0 and lod.mirror is not None
    if lod.mirror_geometry is obj.mirror_geometry:
        # The direct monochrome light (see the module notes), and the mirror floor's light if asked.
        if rho == 0.0 and mono_values is not None and not floor_light:
            mirror_values = mono_values
        else:
            if direct is None:
                direct = direct_light()
            if floor_light:      # one more vector per vertex
                direct = direct + mirror_rho * (lod.mirror @ (m_rot @ light))
            mirror_values = _vertex_values(obj.mesh.albedo, direct)
    else:   # the decimated copy: without the other objects' shadows on it
        obj_light = (m_rot @ light).astype(np.float32)                          # (9, B)
        net_transfer = lod.transfer @ obj_light                                 # (M, B)
        if floor_light:
            net_transfer = net_transfer + np.float32(mirror_rho) * (lod.mirror @ obj_light)
        mirror_values = (lod.albedo[:, None, :] * net_transfer[:, :, None]).reshape(len(net_transfer), 3 * nb)
    geometry, mirror = None, lod.mirror_geometry
    if several:
        geometry = _placed_geometry(obj.geometry, placement)
        mirror = _placed_geometry(lod.mirror_geometry, placement, mirrored=True)
    return _ObjectPart(values, geometry, mirror, mirror_values, lod.closed)


#: Placed triangles kept (:func:`_placed_geometry`): a scene's objects, their mirror images, and a
#: few more for an object dragged back and forth.
PLACED_KEPT = 16
_PLACED = BoundedMemo(PLACED_KEPT)


def _placed_geometry(geometry: _Geometry, placement: Placement, mirrored: bool = False) -> _Geometry:
    """Object-frame triangles moved into the world frame, float32 mm; with ``mirrored``,
    an object-frame mirror image (z -> -z, faces re-wound) becomes the placed object's
    mirror image in the floor (its height ``z_mm`` mirrored too).  Memoised on the geometry and
    the placement (a drag of one object of several leaves the others' triangles as they were;
    :class:`_Geometry` is read-only)."""
    key = (id(geometry), placement, bool(mirrored))
    hit = _PLACED.get(key)
    if hit is not None and hit[0] is geometry:
        return hit[1]
    flip = np.array([1.0, 1.0, -1.0])
    v = np.asarray(geometry.vertices, np.float64)
    v = placement.object_to_world_points(v * flip) * flip if mirrored else placement.object_to_world_points(v)
    out = _Geometry(v.astype(np.float32), geometry.faces)
    _PLACED.put(key, (geometry, out))
    return out


def _scaled(values, factor: float):
    """``factor`` times an (N, K) array or each array of a list (one per mesh)."""
    if isinstance(values, list):
        return [factor * v for v in values]
    return factor * values


#: The mirror image's light (``mirror_light``): the direct light alone, or with the light a
#: specular reference floor sends up (:func:`renderer.prt.mirror_bounce_transfer`).
MIRROR_LIGHTS = ("direct", "floor")
#: The colour layer's floor bounce (``floor_bounce``): the Lambertian floor's
#: (:func:`renderer.prt.floor_bounce_transfer`) or a mirror's (:func:`renderer.prt.mirror_bounce_transfer`).
FLOOR_BOUNCES = ("lambertian", "mirror")


def _check_mirror_light(mode) -> str:
    if mode not in MIRROR_LIGHTS:
        raise InputError(f"mirror_light: expected one of {', '.join(MIRROR_LIGHTS)}, got {mode!r}")
    return mode


def _check_floor_bounce(mode) -> str:
    if mode not in FLOOR_BOUNCES:
        raise InputError(f"floor_bounce: expected one of {', '.join(FLOOR_BOUNCES)}, got {mode!r}")
    return mode


def _check_bounce_albedo(rho) -> float:
    try:
        r = float(rho)
    except (TypeError, ValueError):
        r = float("nan")
    if isinstance(rho, bool) or not 0.0 <= r <= 1.0:
        raise InputError(f"bounce_albedo: expected a floor albedo in [0, 1], got {rho!r}")
    return r

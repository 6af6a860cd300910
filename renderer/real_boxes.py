"""Real boxes in the photo: shadow catchers and holdouts (issue #15 item 5).

A photo's floor is not all there is: a real box, step or cupboard beside the
inserted object takes its shadow, and hides it where it stands in front.  The
floor-plane layers know nothing of them: the object's shadow is painted on
the floor *behind* the real box, over the box's pixels, and none falls on
the box itself.  A :class:`RealBox` is the user's proxy of such a thing (as a
compositor lays a card or a cube on a real object in Nuke or Blender): an
axis-aligned box on the floor, turned by its yaw, in world millimetres.  It is
never drawn; the PRT render (:meth:`renderer.realtime.LayerRenderer.render_scene`)

* hides the virtual objects behind it (it is drawn into the colour pass with
  no colour and its own coverage channel, taken off the objects' alpha);
* takes the objects' shadow on its faces: per network pixel that sees the box,
  ``S = N·c / D_n·c`` with ``N_i = ∫ Y_i(ω) (n·ω)/π [ω meets an object] dω``
  over the face's hemisphere above the floor (ray cast, :func:`box_numerators`)
  and ``D_n,i = ∫_{n·ω>0, ω_z>0} Y_i(ω) (n·ω)/π dω`` its unoccluded
  denominator (:func:`face_denominator`; the floor's own ``FLOOR_DENOMINATOR``
  for the top face);
* hides the floor where it stands in front of it: no floor shadow and no
  floor reflection on its pixels;
* shadows the objects (their vertex light loses what it blocks, as another
  object's would: :func:`renderer.multi_object.occlusion_transfer`).

Left out (first order): the box's own shadow on the floor is in the photo, and
an object's floor shadow where the box already shadows the floor darkens it a
second time; the box's own mirror image (its reflection in a glossy floor) does
not hide the object's.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .placement import Placement
from .sh import SH_COUNT, sh_basis

#: Rays per box pixel and object of :func:`box_numerators`.
BOX_SAMPLES = 25
#: Sub-pixel rays per network pixel (a side of the square) of :func:`box_pixels`.
SUBPIXELS = 2
#: Directions of the quadrature of :func:`face_denominator`.
QUADRATURE_DIRECTIONS = 65536

_LOCK = threading.Lock()
_SHAPES: dict[tuple, "BoxShape"] = {}
_DENOMINATORS: dict[tuple, np.ndarray] = {}


class BoxShape:
    """The triangles of a box (object frame: centred on the origin, base at z = 0, mm), in the form
    :mod:`renderer.multi_object` casts rays at (``mesh.vertices`` (8, 3), ``mesh.faces`` (12, 3),
    outward winding)."""

    closed = True

    def __init__(self, width: float, depth: float, height: float):
        import trimesh
        self.mesh = trimesh.creation.box(extents=(width, depth, height))
        self.mesh.apply_translation((0.0, 0.0, 0.5 * height))
        #: (12, 2) vertex indices of the box's edges (not the faces' diagonals), for outlines
        self.edges = np.array([e for e in self.mesh.edges_unique
                               if np.count_nonzero(np.ptp(self.mesh.vertices[e], axis=0) > 1e-6) == 1])


@dataclass(frozen=True)
class RealBox:
    """A real box standing on the floor of the photo, as the user marks it.

    Attributes
    ----------
    name : str
        Its node id (for messages).
    x_mm, y_mm : float
        The centre of its base on the floor, world mm.
    yaw_deg : float
        Rotation about +Z, degrees, anticlockwise from above.
    width_mm, depth_mm, height_mm : float
        Its extents along its own X, Y and Z, mm (> 0).
    """

    name: str
    x_mm: float
    y_mm: float
    yaw_deg: float
    width_mm: float
    depth_mm: float
    height_mm: float

    @classmethod
    def from_params(cls, name: str, params) -> "RealBox":
        """The box of a Real Box node's parameters (``x``, ``y``, ``yaw``, ``width_mm``,
        ``depth_mm``, ``height_mm``), named by its node id."""
        return cls(name, params["x"], params["y"], params["yaw"], params["width_mm"], params["depth_mm"],
                   params["height_mm"])

    def validate(self) -> "RealBox":
        """The box itself, or :class:`InputError` naming it and the bad field."""
        for field_name in ("x_mm", "y_mm", "yaw_deg", "width_mm", "depth_mm", "height_mm"):
            v = getattr(self, field_name)
            if not math.isfinite(float(v)):
                raise InputError(f"real box {self.name!r}: {field_name} is not a finite number ({v!r})")
        for field_name in ("width_mm", "depth_mm", "height_mm"):
            if not float(getattr(self, field_name)) > 0.0:
                raise InputError(f"real box {self.name!r}: {field_name} must be > 0 mm "
                                 f"(got {getattr(self, field_name)!r})")
        return self

    @property
    def placement(self) -> Placement:
        """Where it stands (scale 1, on the floor)."""
        return Placement(self.x_mm, self.y_mm, self.yaw_deg, 1.0, 0.0)

    @property
    def object(self) -> BoxShape:
        """Its triangles (one instance per size, so ray-cast scenes and pair shadows are reused)."""
        key = (float(self.width_mm), float(self.depth_mm), float(self.height_mm))
        with _LOCK:
            shape = _SHAPES.get(key)
            if shape is None:
                shape = _SHAPES[key] = BoxShape(*key)
                while len(_SHAPES) > 64:
                    _SHAPES.pop(next(iter(_SHAPES)))
        return shape

    def world_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (8, 3) float32 world mm and faces (12, 3) int32."""
        mesh = self.object.mesh
        v = self.placement.object_to_world_points(np.asarray(mesh.vertices, np.float64))
        return v.astype(np.float32), np.asarray(mesh.faces, np.int32)


def contains(box: RealBox, points: np.ndarray) -> np.ndarray:
    """(N,) bool: which world points (N, 3) mm are inside ``box``."""
    local = box.placement.world_to_object_points(np.asarray(points, np.float64))
    half = 0.5 * np.array([box.width_mm, box.depth_mm])
    return np.all(np.abs(local[:, :2]) < half, axis=1) & (local[:, 2] > 0.0) & (local[:, 2] < box.height_mm)


def scene_problems(boxes, objects, camera_position: np.ndarray) -> list[str]:
    """Notes on real boxes that cannot be right: one that stands over an object (a vertex of the
    object inside it: the object is hidden there and shadows the box from inside). Raises
    :class:`InputError` for a box around the camera (it would hide the whole photo)."""
    from .multi_object import world_vertices
    notes = []
    for b in boxes:
        if contains(b, np.asarray(camera_position, np.float64)[None])[0]:
            raise InputError(f"real box {b.name!r} holds the camera: it would hide the whole photo "
                             f"(move it, or make it smaller)")
        for o in objects:
            if np.any(contains(b, world_vertices(o.object, o.placement))):
                notes.append(f"real box {b.name!r} overlaps object {o.name!r}: the box hides the part of "
                             f"it inside, and the shadows there are not meaningful")
    return notes


def split_scene(scene) -> tuple[tuple, tuple]:
    """A scene's virtual objects and its real boxes, each in order."""
    items = tuple(scene)
    return (tuple(o for o in items if not isinstance(o, RealBox)),
            tuple(b.validate() for b in items if isinstance(b, RealBox)))


def face_denominator(normal) -> np.ndarray:
    """``D_n,i = ∫_{n·ω>0, ω_z>0} Y_i(ω) (n·ω)/π dω`` (9,) float64 of a surface with unit ``normal``
    (3,) standing above the floor (the floor below the horizon blocks the sky), by a
    Fibonacci-sphere quadrature of :data:`QUADRATURE_DIRECTIONS` directions (memoised)."""
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    key = tuple(np.round(n, 6))
    with _LOCK:
        hit = _DENOMINATORS.get(key)
    if hit is not None:
        return hit
    k = QUADRATURE_DIRECTIONS
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = math.pi * (1.0 + 5.0 ** 0.5) * i
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    d = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    cos = d @ n
    w = np.where((cos > 0.0) & (d[:, 2] > 0.0), cos, 0.0) * (4.0 * math.pi / k) / math.pi
    out = (sh_basis(d) * w[:, None]).sum(axis=0)
    out.setflags(write=False)
    with _LOCK:
        _DENOMINATORS[key] = out
    return out


@dataclass
class BoxPixels:
    """The network pixels that see a real box.

    Attributes
    ----------
    coverage : (h, w) float32
        Fraction of each pixel's sub-pixel rays that meet a box before the floor.
    index : (P,) int64
        Flat indices (row-major) of the pixels with coverage > 0.
    points, normals : (P, 3) float64
        World point (mm) and outward unit face normal of a box hit in each of them.
    """

    coverage: np.ndarray
    index: np.ndarray
    points: np.ndarray
    normals: np.ndarray


def box_pixels(boxes, view) -> BoxPixels | None:
    """Cast :data:`SUBPIXELS` ² rays per network pixel of ``view`` (:class:`renderer.realtime_view.View`)
    at the boxes (world frame); None when no pixel sees one."""
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    corners = []
    for b in boxes:
        v, f = b.world_triangles()
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f.astype(np.uint32)))
        corners.append(v)
    h, w = view.net_height, view.net_width
    rect = _net_rect(view, np.concatenate(corners))
    if rect is None:
        return None
    x0, y0, x1, y1 = rect
    sx, sy = w / view.width, h / view.height
    sub = (np.arange(SUBPIXELS) + 0.5) / SUBPIXELS
    cols = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel() / sx
    rows = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel() / sy
    pixels = np.stack(np.meshgrid(cols, rows, indexing="xy"), axis=-1)          # (rh*S, rw*S, 2)
    dirs = view.camera.pixel_rays(pixels, view.width, view.height)
    origin = np.broadcast_to(view.position, dirs.shape)
    rays = np.concatenate([origin, dirs], axis=-1).reshape(-1, 6).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    t = ans["t_hit"].numpy().reshape(y1 - y0, SUBPIXELS, x1 - x0, SUBPIXELS)
    normals = ans["primitive_normals"].numpy().reshape(y1 - y0, SUBPIXELS, x1 - x0, SUBPIXELS, 3)
    # the floor in front of the box wins (a box wholly below the camera's floor ray cannot be seen)
    floor_t = np.where(dirs[..., 2] < 0.0, -view.position[2] / np.minimum(dirs[..., 2], -1e-12), np.inf)
    hit = np.isfinite(t) & (t < floor_t.reshape(t.shape))
    cover = hit.mean(axis=(1, 3)).astype(np.float32)                                   # (rh, rw)
    coverage = np.zeros((h, w), np.float32)
    coverage[y0:y1, x0:x1] = cover
    if not np.any(cover > 0.0):
        return None
    # one hit per pixel: the first sub-pixel ray (row-major) that met a box
    first = np.argmax(hit.transpose(0, 2, 1, 3).reshape(y1 - y0, x1 - x0, -1), axis=-1)
    rr, cc = np.nonzero(cover > 0.0)
    si, sj = np.divmod(first[rr, cc], SUBPIXELS)
    d = dirs.reshape(y1 - y0, SUBPIXELS, x1 - x0, SUBPIXELS, 3)[rr, si, cc, sj]
    th = t[rr, si, cc, sj].astype(np.float64)
    points = view.position[None, :] + th[:, None] * d
    n = normals[rr, si, cc, sj].astype(np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    index = (rr + y0) * w + (cc + x0)
    return BoxPixels(coverage=coverage, index=index.astype(np.int64), points=points, normals=n)


def _net_rect(view, corners: np.ndarray):
    """The network-grid rectangle (x0, y0, x1, y1) holding the projected box corners, or None."""
    px, depth = view.world_to_pixel(corners)
    if not np.any(depth > 0):
        return None
    if np.any(depth <= 0):        # a box reaching behind the camera: the whole grid
        return 0, 0, view.net_width, view.net_height
    net = view.to_net_pixels(px)
    x0, y0 = np.floor(net.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(net.max(axis=0)).astype(int) + 1
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(view.net_width, x1), min(view.net_height, y1)
    return None if x0 >= x1 or y0 >= y1 else (int(x0), int(y0), int(x1), int(y1))


def box_numerators(pixels: BoxPixels, objects, *, samples: int = BOX_SAMPLES, seed: int = 16) -> np.ndarray:
    """``N_i`` (P, 9) float64 (world SH basis) of the box pixels: the light the virtual ``objects``
    (:class:`renderer.multi_object.PlacedObject`) take from each box point, cone sampled towards
    each object's bounding sphere as the raised objects' floor shadows are
    (:func:`renderer.multi_object.floor_numerator`), the face's cosine for the floor's."""
    from .multi_object import _cone_directions, _hits, _samples, bounding_sphere
    p, n = pixels.points, pixels.normals
    out = np.zeros((len(p), SH_COUNT), np.float64)
    eps = 1e-3 * max(1.0, float(np.abs(p).max()))
    origins_all = p + eps * n
    for placed in objects:
        centre, radius = bounding_sphere(placed.object, placed.placement)
        to_c = centre - origins_all
        dist = np.linalg.norm(to_c, axis=1)
        sin_max = np.clip(radius / np.maximum(dist, 1e-9), 0.0, 1.0)
        # a point inside the bounding sphere (a box against the object) samples its whole hemisphere
        inside = dist <= radius
        axis = np.where(inside[:, None], n, to_c / np.maximum(dist, 1e-9)[:, None])
        reach = inside | ((np.einsum("ij,ij->i", n, axis) > -sin_max) & (axis[:, 2] > -sin_max))
        live = np.flatnonzero(reach)
        if not len(live):
            continue
        cos_max = np.where(inside[live], 0.0, np.sqrt(1.0 - sin_max[live] ** 2))
        u, cphi, sphi = _samples(len(p), samples, seed)
        d = _cone_directions(axis[live], cos_max, u[live], cphi[live], sphi[live]).astype(np.float64)
        cos = np.einsum("psk,pk->ps", d, n[live])
        weight = np.where((cos > 0.0) & (d[..., 2] > 0.0), cos, 0.0) * (2.0 * (1.0 - cos_max) / d.shape[1])[:, None]
        origins = np.broadcast_to(origins_all[live][:, None, :], d.shape).reshape(-1, 3)
        hit = _hits(placed.object, placed.placement, origins, d.reshape(-1, 3)).reshape(weight.shape)
        out[live] += np.einsum("ps,psk->pk", np.where(hit, weight, 0.0), sh_basis(d))
    return out


def box_denominators(pixels: BoxPixels) -> np.ndarray:
    """``D_n`` (P, 9) float64 of each box pixel's face (:func:`face_denominator`)."""
    out = np.empty((len(pixels.normals), SH_COUNT), np.float64)
    keys = np.round(pixels.normals, 4)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    for k, nrm in enumerate(uniq):
        out[inverse.ravel() == k] = face_denominator(nrm)
    return out


@dataclass
class BoxedShadow:
    """What the real boxes changed on the network grid (:func:`box_shadow_layers`).

    Attributes
    ----------
    coverage : (h, w) float32
        The boxes' coverage of each pixel (:class:`BoxPixels`): that much of the floor is hidden.
    den : (h, w, 1) float32
        Each pixel's unoccluded diffuse light ``Σ c·D`` (the floor's, or mixed with the face's).
    denominators : (h, w, 9) float32
        Its ``D`` (world SH basis): the floor's ``FLOOR_DENOMINATOR`` off the boxes.
    """

    coverage: np.ndarray
    den: np.ndarray
    denominators: np.ndarray


def box_shadow_layers(boxes, objects, view, c: np.ndarray, den: float, shadow_inputs: np.ndarray,
                      raw_shadow: np.ndarray, sdiffn: np.ndarray | None, n_world: np.ndarray | None):
    """The diffuse shadow layers with the real boxes: on a pixel that sees a box (coverage ``f``)
    the floor's terms count ``1 − f`` and the face's ``f``,
    ``S = ((1 − f) Σ c·N_floor + f Σ c·N_box) / ((1 − f) Σ c·D_floor + f Σ c·D_n)``.

    Parameters
    ----------
    boxes : sequence of RealBox
    objects : sequence of renderer.multi_object.PlacedObject
        The virtual objects, whose shadows the boxes take.
    view : renderer.realtime_view.View
    c : (9,) float64
        World lighting.
    den : float
        The floor's ``Σ c·D``.
    shadow_inputs : (h, w, 9) float32
        ``c_i N_i / den`` of the floor.
    raw_shadow : (h, w, 1) float32
    sdiffn : (h, w, 1) float32 or None
        ``Σ c·N`` of the floor (None: it is ``n_world @ c``).
    n_world : (h, w, 9) float32 or None
        The floor numerators ``N`` (the per-basis path), or None.

    Returns
    -------
    shadow_inputs, raw_shadow, sdiffn, n_world : as given, new arrays where the boxes changed them
    boxed : BoxedShadow or None
        None when no pixel sees a box (the layers are returned as given).
    """
    from .sh import FLOOR_DENOMINATOR
    pixels = box_pixels(boxes, view)
    if pixels is None:
        return shadow_inputs, raw_shadow, sdiffn, n_world, None
    h, w = view.net_height, view.net_width
    idx = pixels.index
    f = pixels.coverage.reshape(-1)[idx].astype(np.float64)[:, None]                  # (P, 1)
    n_box = box_numerators(pixels, objects)
    d_box = box_denominators(pixels)
    d_mix = (1.0 - f) * FLOOR_DENOMINATOR[None, :] + f * d_box                        # (P, 9)
    d_px = d_mix @ c                                                                   # (P,)
    si = np.array(shadow_inputs, np.float32).reshape(-1, SH_COUNT)
    if n_world is not None:
        n_flat = np.array(n_world, np.float32).reshape(-1, SH_COUNT)
        n_mix = (1.0 - f) * n_flat[idx] + f * n_box
        n_flat[idx] = n_mix
        n_world = n_flat.reshape(h, w, SH_COUNT)
        terms = n_mix * c[None, :]
    else:
        terms = (1.0 - f) * si[idx].astype(np.float64) * den + f * n_box * c[None, :]
    lit = d_px > 1e-9 * max(abs(den), 1e-12)
    si[idx] = np.where(lit[:, None], terms / np.where(lit, d_px, 1.0)[:, None], 0.0)
    raw = np.array(raw_shadow, np.float32).reshape(-1)
    raw[idx] = si[idx].sum(axis=1)
    if sdiffn is not None:
        num = np.array(sdiffn, np.float32).reshape(-1)
        num[idx] = np.where(lit, terms.sum(axis=1), 0.0)
        sdiffn = num.reshape(h, w, 1)
    den_layer = np.full(h * w, den, np.float32)
    den_layer[idx] = d_px
    denominators = np.broadcast_to(FLOOR_DENOMINATOR.astype(np.float32), (h * w, SH_COUNT)).copy()
    denominators[idx] = d_mix
    boxed = BoxedShadow(coverage=pixels.coverage, den=den_layer.reshape(h, w, 1),
                        denominators=denominators.reshape(h, w, SH_COUNT))
    return si.reshape(h, w, SH_COUNT), raw.reshape(h, w, 1), sdiffn, n_world, boxed

"""Objects prepared for the real-time layers (:mod:`renderer.realtime`).

A :class:`PreparedObject` bundles a mesh (object frame, mm, standing on
z = 0), its PRT precomputation (:mod:`renderer.prt_cache`, disk-cached) and
the triangle data the float rasteriser draws: the object and its mirror
image in the floor, both in the object frame (the placement enters the
render as part of the camera pose).

The network-grid layers (the mirror image, 128 px on the photo's short
side) draw a decimated copy of a large mesh: at that size an object spans a
few dozen pixels, a 20k-face mesh puts dozens of triangles in every pixel,
and the software rasteriser's cost grows with the triangle count, not the
pixels.  :data:`NET_FACE_BUDGET` faces (open3d's quadric decimation) keep
the silhouette well inside a network pixel; the copy's vertices carry the
transfer and albedo of the closest point on the full mesh (barycentric
interpolation), so its colours are the full mesh's where the copy's
triangles can follow them.  Measured on the bundled mug (10,344 faces) and
the 20k-face benchmark star over 7 placements each (tests/test_network_lod.py
checks one): the mirror layers' totals within 4.3 % of the full mesh's
(mostly under 1.5 %; the mug's worst poses show the inside of its handle),
the mirror coverage within 0.5 %; a few tenths of a millisecond for each
thousand faces the copy saves on the software rasteriser.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .errors import InputError
from .objects import Mesh
from .prt_cache import PRTData, precompute
from .sh import SH_COUNT

#: Faces of the copy the network-grid layers draw (see the module notes).
NET_FACE_BUDGET = 5000
#: Meshes with at most this many times :data:`NET_FACE_BUDGET` faces are drawn
#: as they are on the network grid too (decimating them would save little).
NET_LOD_MIN_RATIO = 2


@dataclass(frozen=True)
class _Geometry:
    """Triangles as gl_float takes them (object frame, mm)."""

    vertices: np.ndarray   #: (N, 3) float32
    faces: np.ndarray      #: (F, 3) int32

    def __post_init__(self):
        # Read-only copies, so that a renderer may keep them uploaded (gl_float.TriangleBuffers).
        for name in ("vertices", "faces"):
            a = np.array(getattr(self, name), copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


@dataclass(frozen=True, eq=False)
class PreparedObject:
    """An object ready for real-time rendering: mesh, PRT data and render geometry.

    Attributes
    ----------
    mesh : Mesh
        The object (object frame, mm, standing on z = 0).
    prt : PRTData
        Its precomputed transfer (N, 9), floor-bounce transfer (N, 9) and
        floor shadow field.
    trimesh : trimesh.Trimesh
        The same triangles (object frame, ``process=False``).
    closed : bool
        Watertight with consistent outward winding: back faces can be culled.
    geometry, mirror_geometry : _Geometry
        The object and its mirror image in the floor (z -> -z, faces
        re-wound), both in the object frame, sharing vertex order.
    box_corners : (8, 3) float64
        Corners of the object-frame bounding box, mm.
    net : NetworkLOD
        What the network-grid layers draw: the mesh itself or its decimated
        copy (see the module notes).
    """

    mesh: Mesh
    prt: PRTData
    trimesh: trimesh.Trimesh
    closed: bool
    geometry: _Geometry
    mirror_geometry: _Geometry
    box_corners: np.ndarray
    net: NetworkLOD

    @classmethod
    def from_parts(cls, mesh: Mesh, prt_data: PRTData) -> PreparedObject:
        """Assemble from a mesh and its PRT data (which must match its vertices)."""
        for name in ("transfer", "bounce", "mirror"):
            if name == "mirror" and prt_data.mirror is None:
                continue
            shape = np.shape(getattr(prt_data, name))
            if shape != (len(mesh.vertices), SH_COUNT):
                raise InputError(f"object {mesh.name!r}: PRT {name} of shape {shape} "
                                 f"does not match its {len(mesh.vertices)} vertices")
        v = np.ascontiguousarray(mesh.vertices, np.float32)
        f = np.ascontiguousarray(mesh.faces, np.int32)
        tm = trimesh.Trimesh(v, f, process=False)
        closed = _cullable(tm)
        lo, hi = v.min(axis=0).astype(np.float64), v.max(axis=0).astype(np.float64)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        mirror = _mirror(v, f)
        if len(f) > NET_LOD_MIN_RATIO * NET_FACE_BUDGET:
            net = network_lod(v, f, prt_data.transfer, mesh.albedo, NET_FACE_BUDGET, prt_data.mirror)
        else:
            net = NetworkLOD(mirror, np.asarray(prt_data.transfer, np.float32),
                             np.asarray(mesh.albedo, np.float32), closed, _f32(prt_data.mirror))
        return cls(mesh, prt_data, tm, closed, _Geometry(v, f), mirror, corners, net)


@dataclass(frozen=True, eq=False)
class NetworkLOD:
    """The mirror image drawn on the network grid, with its per-vertex data.

    Attributes
    ----------
    mirror_geometry : _Geometry
        Mirror image (z -> -z, faces re-wound), object frame, mm; N vertices.
    transfer : (N, 9) float32
        Diffuse transfer per vertex (object-frame SH basis), direct light
        only: the mirror image carries no Lambertian floor bounce (:mod:`renderer.realtime`).
    albedo : (N, 3) float32
        Linear albedo per vertex.
    closed : bool
        Back faces can be culled.
    mirror : (N, 9) float32 or None
        Mirror-bounce transfer per vertex (:func:`renderer.prt.mirror_bounce_transfer`),
        the floor's light of ``mirror_light="floor"``; None where the PRT data has none.
    """

    mirror_geometry: _Geometry
    transfer: np.ndarray
    albedo: np.ndarray
    closed: bool
    mirror: np.ndarray | None = None


def _f32(a):
    return None if a is None else np.asarray(a, np.float32)


def network_lod(vertices: np.ndarray, faces: np.ndarray, transfer: np.ndarray, albedo: np.ndarray,
                face_budget: int, mirror: np.ndarray | None = None) -> NetworkLOD:
    """Decimated mirror image of a mesh for the network grid (see the module notes).

    Parameters
    ----------
    vertices : (N, 3) float, mm, object frame
    faces : (F, 3) int
    transfer : (N, 9) float
        Per-vertex diffuse transfer of the full mesh.
    albedo : (N, 3) float
        Per-vertex linear albedo of the full mesh.
    face_budget : int
        Target face count of the copy (open3d may end a few faces off it).
    mirror : (N, 9) float, optional
        Per-vertex mirror-bounce transfer of the full mesh, interpolated like the transfer.

    Returns
    -------
    NetworkLOD
        Vertices where open3d's quadric decimation put them (not re-centred:
        the same object frame); transfer and albedo of each vertex
        interpolated barycentrically at its closest point on the full mesh.
        The full mesh itself (mirrored) if decimation fails to reduce it.
    """
    import open3d as o3d

    from .objects import _weld

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    wv, wf, _ = _weld(v, f, np.zeros((len(v), 3)))
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(wv), o3d.utility.Vector3iVector(wf))
    out = mesh.simplify_quadric_decimation(target_number_of_triangles=int(face_budget))
    out.remove_degenerate_triangles()
    out.remove_unreferenced_vertices()
    lv = np.asarray(out.vertices, np.float64)
    lf = np.asarray(out.triangles, np.int64)
    if len(lf) == 0 or len(lf) >= len(f):
        return NetworkLOD(_mirror(v, f), np.asarray(transfer, np.float32), np.asarray(albedo, np.float32),
                          _cullable(trimesh.Trimesh(v, f, process=False)), _f32(mirror))
    # Per-vertex data at the closest point of the full mesh.  (Not the
    # colours open3d carries through the collapses: on flat walls a vertex
    # slides along the surface while its colour averages the whole strip it
    # swallowed, e.g. a mug's rim getting the shading of its foot.)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    closest = scene.compute_closest_points(o3d.core.Tensor(lv.astype(np.float32)))
    tri = f[closest["primitive_ids"].numpy().astype(np.int64)]                      # (M, 3)
    uv = closest["primitive_uvs"].numpy().astype(np.float64)                        # (M, 2)
    bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)[:, :, None]
    lod_transfer = (np.asarray(transfer, np.float64)[tri] * bary).sum(axis=1)
    lod_albedo = (np.asarray(albedo, np.float64)[tri] * bary).sum(axis=1)
    lod_mirror = None if mirror is None else (np.asarray(mirror, np.float64)[tri] * bary).sum(axis=1)
    return NetworkLOD(_mirror(lv, lf), lod_transfer.astype(np.float32), lod_albedo.astype(np.float32),
                      _cullable(trimesh.Trimesh(lv, lf, process=False)), _f32(lod_mirror))


def _mirror(vertices: np.ndarray, faces: np.ndarray) -> _Geometry:
    """The mirror image in the floor: z -> -z (float32 mm), faces re-wound (int32)."""
    v = np.asarray(vertices, np.float32) * np.array([1.0, 1.0, -1.0], np.float32)
    return _Geometry(np.ascontiguousarray(v), np.ascontiguousarray(np.asarray(faces)[:, ::-1], dtype=np.int32))


def _cullable(tm: trimesh.Trimesh) -> bool:
    """Watertight with consistent outward winding: back faces can be culled."""
    return bool(tm.is_watertight and tm.is_winding_consistent and tm.volume > 0)


def prepare_object(mesh: Mesh, *, cache_dir=None, use_cache: bool = True, progress=None,
                   **prt_params) -> PreparedObject:
    """Run (or load from the disk cache) the PRT precomputation of ``mesh``.

    Parameters
    ----------
    mesh : Mesh
        Object-frame mesh (:func:`renderer.objects.load_object`).
    cache_dir : path, optional
        PRT cache folder (:func:`renderer.prt_cache.default_cache_dir` if None).
    use_cache : bool
        False computes without reading or writing the cache.
    progress : callable(fraction, stage), optional
        Reports a precomputation (not a cache hit) as
        :func:`renderer.prt.compute` does; it may raise
        (:class:`renderer.cancel.Cancelled`) to cancel it, leaving no cache
        file.
    **prt_params
        ``vertex_samples``, ``floor_samples``, ``grid_size``, ``grid_margin``,
        ``seed`` of :func:`renderer.prt_cache.precompute`.

    Returns
    -------
    PreparedObject
    """
    data = precompute(mesh.vertices, mesh.faces, cache_dir=cache_dir, use_cache=use_cache, progress=progress,
                      **prt_params)
    return PreparedObject.from_parts(mesh, data)

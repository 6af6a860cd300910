"""Objects prepared for the real-time layers (:mod:`renderer.realtime`).

A :class:`PreparedObject` bundles a mesh (object frame, mm, standing on
z = 0), its PRT precomputation (:mod:`renderer.prt_cache`, disk-cached) and
the triangle data the float rasteriser draws: the object and its mirror
image in the floor, both in the object frame (the placement enters the
render as part of the camera pose).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .errors import InputError
from .objects import Mesh
from .prt_cache import PRTData, precompute
from .sh import SH_COUNT


@dataclass(frozen=True)
class _Geometry:
    """Triangles as gl_float takes them (object frame, mm)."""

    vertices: np.ndarray   #: (N, 3) float32
    faces: np.ndarray      #: (F, 3) int32


@dataclass(frozen=True, eq=False)
class PreparedObject:
    """An object ready for real-time rendering: mesh, PRT data and render geometry.

    Attributes
    ----------
    mesh : Mesh
        The object (object frame, mm, standing on z = 0).
    prt : PRTData
        Its precomputed transfer (N, 9) and floor shadow field.
    trimesh : trimesh.Trimesh
        The same triangles (object frame, ``process=False``).
    closed : bool
        Watertight with consistent outward winding: back faces can be culled.
    geometry, mirror_geometry : _Geometry
        The object and its mirror image in the floor (z -> -z, faces
        re-wound), both in the object frame, sharing vertex order.
    box_corners : (8, 3) float64
        Corners of the object-frame bounding box, mm.
    """

    mesh: Mesh
    prt: PRTData
    trimesh: trimesh.Trimesh
    closed: bool
    geometry: _Geometry
    mirror_geometry: _Geometry
    box_corners: np.ndarray

    @classmethod
    def from_parts(cls, mesh: Mesh, prt_data: PRTData) -> PreparedObject:
        """Assemble from a mesh and its PRT data (which must match its vertices)."""
        if prt_data.transfer.shape != (len(mesh.vertices), SH_COUNT):
            raise InputError(f"object {mesh.name!r}: PRT transfer of shape {prt_data.transfer.shape} "
                             f"does not match its {len(mesh.vertices)} vertices")
        v = np.ascontiguousarray(mesh.vertices, np.float32)
        f = np.ascontiguousarray(mesh.faces, np.int32)
        tm = trimesh.Trimesh(v, f, process=False)
        closed = bool(tm.is_watertight and tm.is_winding_consistent and tm.volume > 0)
        mirrored = v * np.array([1.0, 1.0, -1.0], np.float32)
        lo, hi = v.min(axis=0).astype(np.float64), v.max(axis=0).astype(np.float64)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        return cls(mesh, prt_data, tm, closed, _Geometry(v, f),
                   _Geometry(np.ascontiguousarray(mirrored), np.ascontiguousarray(f[:, ::-1])), corners)


def prepare_object(mesh: Mesh, *, cache_dir=None, use_cache: bool = True, **prt_params) -> PreparedObject:
    """Run (or load from the disk cache) the PRT precomputation of ``mesh``.

    Parameters
    ----------
    mesh : Mesh
        Object-frame mesh (:func:`renderer.objects.load_object`).
    cache_dir : path, optional
        PRT cache folder (:func:`renderer.prt_cache.default_cache_dir` if None).
    use_cache : bool
        False computes without reading or writing the cache.
    **prt_params
        ``vertex_samples``, ``floor_samples``, ``grid_size``, ``grid_margin``,
        ``seed`` of :func:`renderer.prt_cache.precompute`.

    Returns
    -------
    PreparedObject
    """
    data = precompute(mesh.vertices, mesh.faces, cache_dir=cache_dir, use_cache=use_cache, **prt_params)
    return PreparedObject.from_parts(mesh, data)

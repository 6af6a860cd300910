"""Ray intersection for the path tracer: Embree (open3d) for the objects, the
floor z = 0 analytically, nearest hit wins.

A :class:`TraceGeometry` holds one open3d ``RaycastingScene`` per *view* of
a :class:`datagen.scene.Scene`: ``"fg"`` (the foreground object), ``"bg"``
(the other objects) and ``"all"``.  The infinite floor is not a mesh: a ray
with direction z < 0 meets it at ``t = −o_z / d_z``; rays start on or above
it, so a ray leaving the floor (d_z > 0) never meets it again and needs no
offset.  Object hits get an interpolated (smooth) shading normal from the
area-weighted vertex normals and the geometric normal of the triangle.

Frames: world, Z up, millimetres; arrays are float32, one row per ray.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import kernels
from .kernels import FLOOR, MISS, OBJECT  # noqa: F401  (the kinds of hit)
from .rows import put_rows, take_rows

#: Offset of a new ray's origin from an object surface along its geometric normal, mm.
SURFACE_EPSILON_MM = 0.05
VIEWS = ("fg", "bg", "all")


@dataclass
class Hits:
    """The nearest hits of M rays.

    ``obj``, ``face``, ``uv`` and ``ng`` are only meaningful in the rows
    where ``kind == OBJECT`` (elsewhere they hold arbitrary values).

    Attributes
    ----------
    kind : (M,) int8, :data:`MISS`, :data:`FLOOR` or :data:`OBJECT`.
    t : (M,) float32, distance to the hit (inf for a miss), mm.
    obj : (M,) int64, index into ``scene.objects`` of an object hit.
    face : (M,) int64, global face index (into :attr:`TraceGeometry.faces`) of an object hit.
    uv : (M, 2) float32, barycentrics (Embree's u, v) of an object hit.
    ng : (M, 3) float32, unit geometric normal of an object hit.
    """

    kind: np.ndarray
    t: np.ndarray
    obj: np.ndarray
    face: np.ndarray
    uv: np.ndarray
    ng: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    def copy(self) -> Hits:
        return Hits(self.kind.copy(), self.t.copy(), self.obj.copy(), self.face.copy(), self.uv.copy(),
                    self.ng.copy())

    def assign(self, idx: np.ndarray, other: Hits) -> None:
        """Overwrite rows ``idx`` with the rows of ``other`` (len(idx) rows)."""
        self.kind[idx] = other.kind
        self.t[idx] = other.t
        self.obj[idx] = other.obj
        self.face[idx] = other.face
        put_rows(self.uv, idx, other.uv)
        put_rows(self.ng, idx, other.ng)

    def take(self, idx: np.ndarray) -> Hits:
        """The hits of rays ``idx`` (int array), as a new Hits."""
        return Hits(self.kind.take(idx), self.t.take(idx), self.obj.take(idx), self.face.take(idx),
                    take_rows(self.uv, idx), take_rows(self.ng, idx))


def origins(o: np.ndarray) -> tuple[np.ndarray, int]:
    """Ray origins (M, 3) as the kernels take them: the array and stride 1, or one row and stride 0.

    A broadcast single origin (the camera's, stride 0) is passed as that one row.
    """
    if len(o) and o.strides[0] == 0:
        return np.ascontiguousarray(o[:1], dtype=np.float32), 0
    return np.ascontiguousarray(o, dtype=np.float32), 1


class TraceGeometry:
    """The Embree scenes of one training scene.

    Parameters
    ----------
    objects : list of datagen.scene.SceneObject
    foreground : int
        Index of the foreground object.
    nthreads : int
        Threads open3d may use per query (0: all cores).
    """

    def __init__(self, objects, foreground: int, nthreads: int = 1):
        import open3d as o3d

        self._o3d = o3d
        self.nthreads = int(nthreads)
        #: Seconds spent inside open3d's ray queries, and the rays queried (for the benchmark).
        self.embree_seconds = 0.0
        self.cast_count = 0
        self.occlusion_count = 0
        v_off, f_off = 0, 0
        verts, faces, normals = [], [], []
        self.face_offset = []
        for o in objects:
            verts.append(o.vertices)
            faces.append(o.faces.astype(np.int64) + v_off)
            normals.append(o.normals)
            self.face_offset.append(f_off)
            v_off += len(o.vertices)
            f_off += len(o.faces)
        self.vertices = np.concatenate(verts).astype(np.float32) if verts else np.zeros((0, 3), np.float32)
        self.faces = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
        self.normals = np.concatenate(normals).astype(np.float32) if normals else np.zeros((0, 3), np.float32)
        #: (F, 9) float32: the vertex normals of each face's three corners, side by side (one read per hit).
        self.corner_normals = np.ascontiguousarray(self.normals[self.faces].reshape(-1, 9))
        self.face_offset = np.asarray(self.face_offset, dtype=np.int64)
        members = {"fg": [foreground], "bg": [k for k in range(len(objects)) if k != foreground],
                   "all": list(range(len(objects)))}
        self.scenes, self.view_objects = {}, {}
        for view, ids in members.items():
            ids = [k for k in ids if 0 <= k < len(objects)]
            self.view_objects[view] = np.asarray(ids, dtype=np.int64)
            if not ids:
                self.scenes[view] = None
                continue
            sc = o3d.t.geometry.RaycastingScene()
            for k in ids:
                sc.add_triangles(o3d.core.Tensor(objects[k].vertices.astype(np.float32)),
                                 o3d.core.Tensor(objects[k].faces.astype(np.uint32)))
            self.scenes[view] = sc

    # ----------------------------------------------------------- queries ----
    def _rays(self, o: np.ndarray, o_stride: int, d: np.ndarray):
        """open3d (M, 6) float32 tensor of rays (origin, direction); o, o_stride as :func:`origins` gives them."""
        return self._o3d.core.Tensor.from_numpy(kernels.pack_rays(o, o_stride, d))

    def intersect(self, view: str, o: np.ndarray, d: np.ndarray, floor: bool) -> Hits:
        """Nearest hit of each ray among the view's objects and (if ``floor``) the floor.

        Parameters
        ----------
        view : "fg", "bg" or "all".
        o, d : (M, 3) float32 origins (z ≥ 0) and unit directions, world mm.
        floor : bool, whether the plane z = 0 takes part.

        Returns
        -------
        Hits
        """
        m = len(o)
        sc = self.scenes[view]
        o, o_stride = origins(o)
        d = np.ascontiguousarray(d)
        if sc is not None and m:
            rays = self._rays(o, o_stride, d)
            t0 = time.perf_counter()
            res = sc.cast_rays(rays, nthreads=self.nthreads)
            self.embree_seconds += time.perf_counter() - t0
            self.cast_count += m
            t_hit, geometry_ids, primitive_ids = (res[k].numpy() for k in ("t_hit", "geometry_ids", "primitive_ids"))
            uv = res["primitive_uvs"].numpy()
            ng = res["primitive_normals"].numpy()
        else:
            t_hit = np.full(m, np.inf, dtype=np.float32)
            geometry_ids = primitive_ids = np.zeros(m, dtype=np.uint32)
            uv = np.zeros((m, 2), dtype=np.float32)
            ng = np.zeros((m, 3), dtype=np.float32)
        kind, t, obj, face = kernels.resolve_hits(t_hit, geometry_ids, primitive_ids, self.view_objects[view],
                                                  self.face_offset, o, o_stride, d, bool(floor))
        return Hits(kind, t, obj, face, uv, ng)

    def occluded(self, view: str, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(M,) bool: does the ray from o along d hit an object of the view (floor ignored)."""
        sc = self.scenes[view]
        if sc is None or not len(o):
            return np.zeros(len(o), dtype=bool)
        rays = self._rays(*origins(o), np.ascontiguousarray(d))
        t0 = time.perf_counter()
        occ = sc.test_occlusions(rays, nthreads=self.nthreads)
        self.embree_seconds += time.perf_counter() - t0
        self.occlusion_count += len(o)
        return occ.numpy().astype(bool)

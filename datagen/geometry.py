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

from .rows import norm3, put_rows, take_rows

MISS, FLOOR, OBJECT = 0, 1, 2
#: Offset of a new ray's origin from an object surface along its geometric normal, mm.
SURFACE_EPSILON_MM = 0.05
VIEWS = ("fg", "bg", "all")
_ROW3 = np.dtype((np.void, 12))   # one float32 3-vector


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
    def _rays(self, o: np.ndarray, d: np.ndarray):
        """open3d (M, 6) float32 tensor of rays (origin, direction)."""
        rays = np.empty((len(o), 6), dtype=np.float32)
        # Whole 12-byte rows at a time where the inputs allow it (faster than column slices).
        for k, a in enumerate((o, d)):
            if a.dtype == np.float32 and a.flags.c_contiguous and len(a):
                rays.view(_ROW3)[:, k] = a.view(_ROW3)[:, 0]
            else:
                rays[:, 3 * k:3 * k + 3] = a
        return self._o3d.core.Tensor.from_numpy(rays)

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
        if sc is not None and m:
            rays = self._rays(o, d)
            t0 = time.perf_counter()
            res = sc.cast_rays(rays, nthreads=self.nthreads)
            self.embree_seconds += time.perf_counter() - t0
            self.cast_count += m
            t = res["t_hit"].numpy()
            kind = np.where(np.isfinite(t), np.int8(OBJECT), np.int8(MISS))
            ids = self.view_objects[view]
            if len(ids) == 1:
                obj = np.full(m, ids[0], dtype=np.int64)
                face = res["primitive_ids"].numpy() + self.face_offset[ids[0]]
            else:
                # A miss has an invalid geometry id (2^32 - 1): clipped, as its obj is arbitrary.
                obj = ids.take(res["geometry_ids"].numpy(), mode="clip")
                face = self.face_offset.take(obj) + res["primitive_ids"].numpy()
            uv = res["primitive_uvs"].numpy()
            ng = res["primitive_normals"].numpy()
        if sc is None or not m:
            t = np.full(m, np.inf, dtype=np.float32)
            kind = np.zeros(m, dtype=np.int8)
            obj = np.zeros(m, dtype=np.int64)
            face = np.zeros(m, dtype=np.int64)
            uv = np.zeros((m, 2), dtype=np.float32)
            ng = np.zeros((m, 3), dtype=np.float32)
        if floor and m:
            dz = d[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                tf = np.where(dz < 0, -o[:, 2] / dz, np.float32(np.inf)).astype(np.float32, copy=False)
            wins = tf < t
            t = np.where(wins, tf, t)
            kind = np.where(wins, np.int8(FLOOR), kind)
        return Hits(kind, t, obj, face, uv, ng)

    def occluded(self, view: str, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(M,) bool: does the ray from o along d hit an object of the view (floor ignored)."""
        sc = self.scenes[view]
        if sc is None or not len(o):
            return np.zeros(len(o), dtype=bool)
        rays = self._rays(o, d)
        t0 = time.perf_counter()
        occ = sc.test_occlusions(rays, nthreads=self.nthreads)
        self.embree_seconds += time.perf_counter() - t0
        self.occlusion_count += len(o)
        return occ.numpy().astype(bool)

    def shading_normals(self, face: np.ndarray, uv: np.ndarray, ng: np.ndarray) -> np.ndarray:
        """(M, 3) float32 interpolated vertex normals at object hits (unit).

        Parameters
        ----------
        face : (M,) int64 global face indices; uv : (M, 2) barycentrics;
        ng : (M, 3) geometric normals (used where the interpolation vanishes).
        """
        f = take_rows(self.faces, face)
        u, v = uv[:, 0:1], uv[:, 1:2]
        nv = self.normals
        n = (1.0 - u - v) * take_rows(nv, f[:, 0]) + u * take_rows(nv, f[:, 1]) + v * take_rows(nv, f[:, 2])
        length = norm3(n)[:, None]
        return np.where(length > 1e-6, n / np.maximum(length, 1e-6), ng).astype(np.float32, copy=False)

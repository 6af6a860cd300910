"""A still group of objects' colour draw kept as a sparse matrix, so that it is redrawn without GL.

Dragging one object of several re-lights the others every frame (its shadows
on them change their vertex light, :mod:`renderer.multi_object`) but does not
move them: their triangles cover the same samples of the same pixels frame
after frame.  The full-resolution colour draw of a group of objects
(:meth:`renderer.realtime.LayerRenderer._draw_apart`) is linear in the vertex
values: with ordered supersampling each pixel is the mean of its 2 x 2
samples, and each covered sample is the barycentric interpolation of the three
vertex values of the triangle that wins its depth test.  So the draw is
``prem = W @ values`` for a sparse matrix ``W`` (pixels x vertices, at most 12
entries a pixel) that depends only on the triangles, the camera and the
rectangle.

:func:`raster_group` finds ``W`` with one GL draw of the group's triangles
"exploded" (three vertices of their own per face) that carry their face's
index and the corner's barycentric one-hot: the same triangles in the same
order, so the same samples win the same depth tests as in the colour draw.
:meth:`GroupRaster.draw` then gives the draw's premultiplied values for this
frame's vertex values (one sparse product: about 0.5 ms for two objects in a
1080p photo, where llvmpipe's draw takes about 5 ms) and its coverage, which
is the colour draw's exactly.  The values are the exact barycentric sums of
what llvmpipe interpolates with its plane equations: they agree with its
draw within 4e-5 of the layer's range, at a few edge samples in 100,000
(tests/test_group_raster.py).

A group whose objects do not all stay put (the dragged one passes in front of or
behind the others) keeps its still members per sample instead
(:class:`SampleRaster`: each sample's barycentric row and camera depth, from the
same exploded draw with the depth as a fourth value).  GL draws only the moving
members, in their own rectangle, with each sample's window depth in the
coverage slot, and :func:`composite` lets the nearer of the two win each sample,
as one draw's depth test would: in the bundled three-object scene a frame's
mirror image draws one object's triangles instead of three's, and a frame in
which the teapot overlaps the other two draws its rectangle only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from .numba_cache import compiled_at_first_call
from .realtime_object import _Geometry


@dataclass(frozen=True, eq=False)
class GroupRaster:
    """The colour draw of a still group of meshes in one rectangle, as a sparse matrix."""

    weights: scipy.sparse.csr_matrix    #: (rh * rw, N) float32: premultiplied pixel = row @ vertex values
    coverage: np.ndarray                #: (rh, rw) float32, multiples of 1/4 (the draw's own)
    vertices: int                       #: N, the members' vertices (their meshes' order)

    def draw(self, values: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The draw's premultiplied values (rh, rw, K) float32 and coverage (rh, rw) float32 (the
        cached array itself: read only) for the members' vertex values (one (N_i, K) array each)."""
        v = np.concatenate([np.asarray(a, np.float32) for a in values]) if len(values) > 1 \
            else np.asarray(values[0], np.float32)
        if v.shape[0] != self.vertices:
            raise ValueError(f"{v.shape[0]} vertex values for a group of {self.vertices} vertices")
        rh, rw = self.coverage.shape
        prem = np.asarray(self.weights @ v, np.float32).reshape(rh, rw, v.shape[1])
        return prem, self.coverage


def exploded(meshes: list[_Geometry]) -> tuple[list[_Geometry], list[np.ndarray], np.ndarray]:
    """The meshes with three vertices of their own per face, and what those vertices carry.

    Returns
    -------
    meshes : list of _Geometry
        The same triangles in the same order and winding (vertex ``3 f + j`` is corner ``j`` of
        face ``f``).
    values : list of (3 F_i, 3) float32
        Per exploded vertex: its face's index in the whole group (faces of the earlier meshes
        first), then the corner's barycentric one-hot (1, 0), (0, 1) or (0, 0).
    corners : (F, 3) int64
        Each face's three vertices in the group's vertex numbering (the meshes' vertices
        one after the other).
    """
    out, values, corners = [], [], []
    face0 = vertex0 = 0
    one_hot = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], np.float32)
    for m in meshes:
        f = np.asarray(m.faces, np.int64)
        v = np.asarray(m.vertices, np.float32)[f.reshape(-1)]
        out.append(_Geometry(v, np.arange(3 * len(f), dtype=np.int32).reshape(-1, 3)))
        ids = np.repeat(np.arange(face0, face0 + len(f), dtype=np.float32), 3)[:, None]
        values.append(np.concatenate([ids, np.tile(one_hot, (len(f), 1))], axis=1))
        corners.append(f + vertex0)
        face0 += len(f)
        vertex0 += len(m.vertices)
    return out, values, np.concatenate(corners) if corners else np.zeros((0, 3), np.int64)


def raster_weights(samples: np.ndarray, hit: np.ndarray, corners: np.ndarray, vertices: int,
                   factor: int) -> scipy.sparse.csr_matrix:
    """``W`` (rh * rw, vertices) from an exploded draw read at the supersampled size.

    Parameters
    ----------
    samples : (factor rh, factor rw, C >= 3) float32
        The exploded draw (:func:`exploded`'s values first), row 0 at the top, not downsampled.
    hit : (factor rh, factor rw) float32
        Its coverage (0 or 1 per sample).
    corners : (F, 3) int
        :func:`exploded`'s face corners.
    vertices : int
        The group's vertex count.
    factor : int
        Samples along each axis of a pixel (1 or 2).
    """
    sh, sw = hit.shape
    rh, rw = sh // factor, sw // factor
    ys, xs = np.nonzero(hit > 0.5)
    s = samples[ys, xs]
    face = np.rint(s[:, 0]).astype(np.int64)
    b0, b1 = s[:, 1].astype(np.float64), s[:, 2].astype(np.float64)
    share = 1.0 / (factor * factor)
    data = np.stack([b0, b1, 1.0 - b0 - b1], axis=1) * share
    rows = np.repeat((ys // factor) * rw + xs // factor, 3)
    w = scipy.sparse.csr_matrix((data.reshape(-1), (rows, corners[face].reshape(-1))),
                                shape=(rh * rw, vertices), dtype=np.float64)
    w.sum_duplicates()
    return w.astype(np.float32)


def coverage_from_samples(hit: np.ndarray, factor: int) -> np.ndarray:
    """The (rh, rw) float32 mean of each pixel's ``factor`` x ``factor`` samples (multiples of 1/4)."""
    sh, sw = hit.shape
    blocks = hit.reshape(sh // factor, factor, sw // factor, factor)
    return (blocks.sum(axis=(1, 3), dtype=np.float32) * np.float32(1.0 / (factor * factor))).astype(np.float32)


@dataclass(frozen=True, eq=False)
class SampleRaster:
    """The still members of a group that also holds moving ones, kept per sample with their depth.

    A group whose objects do not all stay put is drawn by GL for its moving members only; each of
    the still members' samples then wins or loses against theirs by depth (:func:`composite`),
    as the depth test of one draw of them all would decide.
    """

    indptr: np.ndarray      #: (sh * sw + 1,) int64: each sample's barycentric row (CSR; empty if not hit)
    indices: np.ndarray     #: (E,) int64 vertex of each entry
    data: np.ndarray        #: (E,) float32 barycentric weight of each entry
    depth: np.ndarray       #: (sh * sw,) float32, camera depth of each sample, mm (inf if not hit)
    shape: tuple[int, int]  #: (sh, sw), samples
    vertices: int           #: N


def vertex_depth(vertices: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Camera depth (N,) float32, mm, of world points (N, 3) seen from ``pose`` (camera to world,
    OpenGL frame: the camera looks along −z).  Linear in the points, so the rasteriser's
    perspective-correct interpolation gives each sample its own depth."""
    inv = np.linalg.inv(np.asarray(pose, np.float64))
    return (-(np.asarray(vertices, np.float64) @ inv[2, :3] + inv[2, 3])).astype(np.float32)


def sample_raster(samples: np.ndarray, hit: np.ndarray, corners: np.ndarray, vertices: int) -> SampleRaster:
    """A :class:`SampleRaster` from an exploded draw whose fourth value is the camera depth, read
    at the supersampled size (``samples`` (sh, sw, 4), ``hit`` (sh, sw), row 0 at the top)."""
    sh, sw = hit.shape
    w = raster_weights(samples, hit, corners, vertices, 1)      # one sample a row
    ys, xs = np.nonzero(hit > 0.5)
    depth = np.full(sh * sw, np.inf, np.float32)
    depth[ys * sw + xs] = samples[ys, xs, 3]
    return SampleRaster(w.indptr.astype(np.int64), w.indices.astype(np.int64), w.data, depth, (sh, sw), vertices)


def composite(size: tuple[int, int], moving: np.ndarray, window: np.ndarray, planes: tuple[float, float],
              moving_offset: tuple[int, int], still: SampleRaster, still_offset: tuple[int, int],
              still_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A group's draw from its moving members' samples and its still members' raster.

    Parameters
    ----------
    size : (SW, SH)
        The group's rectangle in samples (2 x 2 a pixel).
    moving : (mh, mw, K) float32
        The moving members drawn at 2 x 2 samples a pixel in a rectangle of their own inside the
        group's, not averaged; row 0 at the top.
    window : (mh, mw) float32
        Each of their samples' window depth in (0, 1], 0 where none is drawn.
    planes : (near, far)
        The clip planes of their draw, mm: a window depth ``d`` is at camera depth
        ``2 n f / (f + n − (2 d − 1)(f − n))``.
    moving_offset, still_offset : (x, y)
        The top-left sample of the moving members' rectangle and of the still raster's in the
        group's samples.
    still : SampleRaster
        The still members, in a rectangle inside the group's.
    still_values : (N, K) float32
        The still members' vertex values (their meshes' order).

    Returns
    -------
    prem : (SH / 2, SW / 2, K) float32
        Premultiplied values: each pixel the mean of its samples, each sample the nearer
        member's.
    coverage : (SH / 2, SW / 2) float32
        Multiples of 1/4.
    """
    sw, sh = (int(v) for v in size)
    k = moving.shape[2]
    values = np.ascontiguousarray(still_values, np.float32)
    if values.shape != (still.vertices, k):
        raise ValueError(f"still values of shape {values.shape} for {still.vertices} vertices and {k} channels")
    prem = np.zeros((sh // 2) * (sw // 2) * k, np.float32)
    cov = np.zeros((sh // 2) * (sw // 2), np.float32)
    mh, mw = window.shape
    _composite(sh, sw, k, np.ascontiguousarray(moving, np.float32).reshape(-1),
               np.ascontiguousarray(window, np.float32).reshape(-1), float(planes[0]), float(planes[1]),
               int(moving_offset[0]), int(moving_offset[1]), mw, mh, still.indptr, still.indices, still.data,
               still.depth,
               int(still_offset[0]), int(still_offset[1]), still.shape[1], still.shape[0], values.reshape(-1),
               prem, cov)
    return prem.reshape(sh // 2, sw // 2, k), cov.reshape(sh // 2, sw // 2)


@compiled_at_first_call
def _composite(sh, sw, k, moving, window, near, far, mx, my, mw, mh, indptr, indices, data, depth, ox, oy, tw, th,
               values, prem, cov):  # pragma: no cover - compiled
    rw = sw // 2
    quarter = np.float32(0.25)
    for y in range(sh):
        for x in range(sw):
            i = -1
            m_depth = np.inf
            if my <= y < my + mh and mx <= x < mx + mw:
                i = (y - my) * mw + (x - mx)
                d = window[i]
                if d > np.float32(0.0):
                    m_depth = 2.0 * near * far / (far + near - (2.0 * d - 1.0) * (far - near))
                else:
                    i = -1
            t_row = -1
            if oy <= y < oy + th and ox <= x < ox + tw:
                j = (y - oy) * tw + (x - ox)
                if indptr[j + 1] > indptr[j]:
                    t_row = j
            out = (y // 2) * rw + x // 2
            if t_row >= 0 and (i < 0 or depth[t_row] < m_depth):
                for e in range(indptr[t_row], indptr[t_row + 1]):
                    v = indices[e] * k
                    wq = data[e] * quarter
                    for c in range(k):
                        prem[out * k + c] += wq * values[v + c]
                cov[out] += quarter
            elif i >= 0:
                for c in range(k):
                    prem[out * k + c] += quarter * moving[i * k + c]
                cov[out] += quarter

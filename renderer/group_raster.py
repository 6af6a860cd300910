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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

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
    samples : (factor rh, factor rw, 3) float32
        The exploded draw (:func:`exploded`'s values), row 0 at the top, not downsampled.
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

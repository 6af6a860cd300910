"""The floor shadows of a frame looked up in one compiled pass (paper Eq. 11, 14).

:meth:`renderer.realtime.LayerRenderer.render_scene` needs, per network pixel
on the floor, each grounded object's shadow-field numerators ``N_obj`` (9) at
the pixel's floor point in that object's frame
(:meth:`renderer.prt.ShadowField.sample`), turned into the world basis
(``n_world = Mᵀ N_obj``) and summed over the objects, in three forms:

* ``shadow_inputs = n_world ∘ c / (Σ c·d)`` (9, Eq. 14's input),
* ``raw_shadow = n_world · c / (Σ c·d)`` (Eq. 11),
* ``sdiffn = n_world · c``.

:func:`floor_shadow_sum` does that for every object in one loop without the
GIL, so the render runs it on its helper thread while the GL thread draws (it
needs no draw; it is submitted after the vertex light, whose open3d casts use
both cores).  Before, a fragment shader did
the lookup on the GL thread, on the frame's critical path: 1–2 ms an object at
1080p on llvmpipe (the fields' squares cover 3,000–7,000 network pixels).

The arithmetic is numpy's (:func:`renderer.prt_field._lerp`): the finest level
whose node rectangle holds the point (levels tested coarse to fine, as
``ShadowField.sample``), float64 continuous indices, float32 bilinear weights
and lerp in the same order, the coarse grid padded with one ring of zero nodes
and zero beyond it; then float32 products with ``M`` and the lighting.  The
object's floor point is ``world_to_object`` of the view's float64 floor point.
So it agrees with the numpy lookup to float32 rounding
(tests/test_shadow_kernels.py).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .numba_cache import compiled_at_first_call
from .sh import SH_COUNT


@dataclass(frozen=True)
class PackedField:
    """A :class:`~renderer.prt.ShadowField`'s grids side by side, as the kernel reads them.

    Grid 0 is the coarse grid padded with one ring of zero nodes; grid ``l`` > 0
    is the field's level ``l - 1``.
    """

    table: np.ndarray       #: (T, 9) float32, every grid's nodes, row-major, grid after grid
    offset: np.ndarray      #: (G,) int64, first row of each grid in ``table``
    width: np.ndarray       #: (G,) int64, nodes along x
    rows: np.ndarray        #: (G,) int64, nodes along y
    origin: np.ndarray      #: (G, 2) float64, mm, node [0, 0] (coarse: the unpadded grid's)
    cell: np.ndarray        #: (G,) float64, mm, node spacing
    box: np.ndarray         #: (G, 4) float64, mm, node rectangle (lo x, lo y, hi x, hi y); row 0 unused


_PACKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def packed_field(field) -> PackedField:
    """The field's :class:`PackedField` (made once per field)."""
    hit = _PACKED.get(field)
    if hit is not None:
        return hit
    gy, gx = field.shape
    grids = [(np.asarray(field._padded, np.float32), gx + 2, gy + 2, field.origin_xy, field.cell_mm,
              (0.0, 0.0, -1.0, -1.0))]
    for level in field.levels:
        ly, lx = level.coeffs.shape[:2]
        hi = level.origin_xy + level.cell_mm * np.array([lx - 1, ly - 1])
        grids.append((level.coeffs.reshape(-1, SH_COUNT), lx, ly, level.origin_xy, level.cell_mm,
                      (*level.origin_xy, *hi)))
    sizes = np.array([len(g[0]) for g in grids], np.int64)
    out = PackedField(
        table=np.ascontiguousarray(np.concatenate([g[0] for g in grids]), np.float32),
        offset=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        width=np.array([g[1] for g in grids], np.int64),
        rows=np.array([g[2] for g in grids], np.int64),
        origin=np.array([g[3] for g in grids], np.float64).reshape(-1, 2),
        cell=np.array([g[4] for g in grids], np.float64),
        box=np.array([g[5] for g in grids], np.float64).reshape(-1, 4))
    _PACKED[field] = out
    return out


@compiled_at_first_call
def _accumulate(table, offset, width, rows, origin, cell, box, points, on_floor, x0, y0, x1, y1,
                w2o, m_rot, cs, cf, si, raw, num):  # pragma: no cover - compiled
    grids = len(width)
    n = np.empty(SH_COUNT, np.float32)
    for y in range(y0, y1):
        for x in range(x0, x1):
            if not on_floor[y, x]:
                continue
            wx, wy, wz = points[y, x, 0], points[y, x, 1], points[y, x, 2]
            px = w2o[0, 0] * wx + w2o[0, 1] * wy + w2o[0, 2] * wz + w2o[0, 3]
            py = w2o[1, 0] * wx + w2o[1, 1] * wy + w2o[1, 2] * wz + w2o[1, 3]
            g = 0                               # the finest level holding the point (nested levels)
            for level in range(1, grids):
                if box[level, 0] <= px <= box[level, 2] and box[level, 1] <= py <= box[level, 3]:
                    g = level
                else:
                    break
            gw, gr = width[g], rows[g]
            if g == 0:      # the padded coarse grid: zero beyond its outer ring
                fx = (px - origin[0, 0]) / cell[0] + 1.0
                fy = (py - origin[0, 1]) / cell[0] + 1.0
                if not (0.0 <= fx <= gw - 1.0 and 0.0 <= fy <= gr - 1.0):
                    continue
            else:
                fx = min(max((px - origin[g, 0]) / cell[g], 0.0), gw - 1.0)
                fy = min(max((py - origin[g, 1]) / cell[g], 0.0), gr - 1.0)
            ix = min(int(fx), gw - 2)
            iy = min(int(fy), gr - 2)
            ax = np.float32(fx - ix)
            ay = np.float32(fy - iy)
            i = offset[g] + iy * gw + ix
            for k in range(SH_COUNT):
                c00, c01 = table[i, k], table[i + 1, k]
                c10, c11 = table[i + gw, k], table[i + gw + 1, k]
                top = c00 + (c01 - c00) * ax
                bottom = c10 + (c11 - c10) * ax
                n[k] = top + (bottom - top) * ay
            r = np.float32(0.0)
            s = np.float32(0.0)
            for k in range(SH_COUNT):
                v = np.float32(0.0)
                for j in range(SH_COUNT):
                    v += n[j] * m_rot[j, k]
                si[y, x, k] += v * cs[k]
                r += v * cs[k]
                s += v * cf[k]
            raw[y, x, 0] += r
            num[y, x, 0] += s


def floor_shadow_sum(items, floor_points: np.ndarray, on_floor: np.ndarray, c: np.ndarray, den: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grounded objects' summed floor-shadow layers on the network grid.

    Parameters
    ----------
    items : sequence of (field, world_to_object, m_rot, rect)
        Per object: its :class:`~renderer.prt.ShadowField` (object frame, mm);
        the (4, 4) float world-to-object matrix of its placement; the (9, 9)
        float SH rotation ``M`` (``c_obj = M c``; world numerators are
        ``N_obj @ M``); and the network-grid rectangle (x0, y0, x1, y1) its
        field's square covers (or None: nothing on screen).
    floor_points : (h, w, 3) float64
        World floor point of each network pixel, mm.
    on_floor : (h, w) bool
        Which network pixels see the floor.
    c : (9,) float
        World lighting.
    den : float
        ``Σ c·d`` (> 0).

    Returns
    -------
    shadow_inputs : (h, w, 9) float32
    raw_shadow : (h, w, 1) float32
    sdiffn : (h, w, 1) float32
        Summed over the objects in their order (float32 sums); 0 off the floor
        and beyond every field.
    """
    h, w = on_floor.shape
    si = np.zeros((h, w, SH_COUNT), np.float32)
    raw = np.zeros((h, w, 1), np.float32)
    num = np.zeros((h, w, 1), np.float32)
    cs = (np.asarray(c, np.float64) / den).astype(np.float32)
    cf = np.asarray(c, np.float32)
    points = np.ascontiguousarray(floor_points, np.float64)
    on = np.ascontiguousarray(on_floor, np.bool_)
    for field, w2o, m_rot, rect in items:
        if rect is None:
            continue
        p = packed_field(field)
        x0, y0, x1, y1 = (int(v) for v in rect)
        _accumulate(p.table, p.offset, p.width, p.rows, p.origin, p.cell, p.box, points, on,
                    x0, y0, x1, y1, np.ascontiguousarray(w2o, np.float64)[:3],
                    np.ascontiguousarray(m_rot, np.float32), cs, cf, si, raw, num)
    return si, raw, num

"""The floor shadow field (:class:`ShadowField`): its levels, bilinear lookup and
evaluation under a lighting, and the floor grid it is computed on (:mod:`renderer.prt`;
the computation itself is :mod:`renderer.prt_floor`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .sh import FLOOR_DENOMINATOR, SH_COUNT

#: Floor-grid settings.
DEFAULT_GRID_SIZE = 80
DEFAULT_GRID_MARGIN = 3.0


def _lerp(table: np.ndarray, width: int, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Bilinear lookup in a flattened (rows * width, 9) node table at continuous indices (P,): (P, 9) float32.

    Indices must lie in [0, width - 1] and [0, rows - 1]; the last row and
    column are reached with weight 1 on the previous cell.
    """
    rows = table.shape[0] // width
    x0 = np.minimum(fx.astype(np.intp), width - 2)
    y0 = np.minimum(fy.astype(np.intp), rows - 2)
    ax = (fx - x0).astype(np.float32)[:, None]
    ay = (fy - y0).astype(np.float32)[:, None]
    i = y0 * width + x0
    c00, c01 = np.take(table, i, axis=0), np.take(table, i + 1, axis=0)
    c10, c11 = np.take(table, i + width, axis=0), np.take(table, i + width + 1, axis=0)
    c01 -= c00
    c01 *= ax
    c00 += c01
    c11 -= c10
    c11 *= ax
    c10 += c11
    c10 -= c00
    c10 *= ay
    c00 += c10
    return c00


@dataclass(frozen=True, eq=False)
class ShadowLevel:
    """One refinement level of a :class:`ShadowField`: a bilinear grid over a rectangle.

    Node ``[j, k]`` lies at ``origin_xy + (k, j) * cell_mm``; the level
    answers for points inside its node rectangle (border included).
    """

    coeffs: np.ndarray      #: (Ly, Lx, 9) float32, N_i at each node, Ly, Lx >= 2
    origin_xy: np.ndarray   #: (2,) float64, mm, position of node [0, 0]
    cell_mm: float          #: node spacing in mm

    def __post_init__(self):
        coeffs = np.asarray(self.coeffs, dtype=np.float32)
        origin = np.asarray(self.origin_xy, dtype=np.float64)
        if coeffs.ndim != 3 or coeffs.shape[2] != SH_COUNT or min(coeffs.shape[:2]) < 2:
            raise InputError(f"shadow level: coeffs must have shape (Ly, Lx, 9) with Ly, Lx >= 2, "
                             f"got {coeffs.shape}")
        if origin.shape != (2,) or not np.all(np.isfinite(origin)) or not (
                math.isfinite(self.cell_mm) and self.cell_mm > 0):
            raise InputError(f"shadow level: needs a finite origin_xy (2,) and a positive cell_mm, "
                             f"got {origin.shape} and {self.cell_mm!r}")
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "origin_xy", origin)
        object.__setattr__(self, "cell_mm", float(self.cell_mm))

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """(...) bool: which points (..., 2) (mm, object frame) lie in the node rectangle."""
        lo, hi = _rectangle(self)
        return ((pts[..., 0] >= lo[0]) & (pts[..., 0] <= hi[0])
                & (pts[..., 1] >= lo[1]) & (pts[..., 1] <= hi[1]))

    def interpolate(self, pts: np.ndarray) -> np.ndarray:
        """Bilinear numerators (P, 9) float32 at points (P, 2) inside the rectangle (clamped to it)."""
        gy, gx = self.coeffs.shape[:2]
        fx = np.clip((pts[:, 0] - self.origin_xy[0]) / self.cell_mm, 0.0, gx - 1.0)
        fy = np.clip((pts[:, 1] - self.origin_xy[1]) / self.cell_mm, 0.0, gy - 1.0)
        return _lerp(self.coeffs.reshape(-1, SH_COUNT), gx, fx, fy)


def _rectangle(level: ShadowLevel) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right node positions (2,) mm of a level."""
    gy, gx = level.coeffs.shape[:2]
    return level.origin_xy, level.origin_xy + level.cell_mm * np.array([gx - 1, gy - 1])


@dataclass(frozen=True, eq=False)
class ShadowField:
    """Floor diffuse-shadow numerators in the object frame: a coarse grid plus finer levels.

    The coarse grid covers the whole extent: node ``[j, k]`` lies at
    ``origin_xy + (k, j) * cell_mm`` (row j along +y, column k along +x),
    bilinear between nodes.  Beyond it the numerator is taken as zero,
    fading linearly to zero over one cell past the last node.  The grid's
    extent bounds that error: at distance ρ from the footprint the object
    fills at most the sky box of cosine weight
    ``W ≤ sin²(atan(z_max / ρ)) · Δφ / 2π`` (Δφ the footprint's azimuth
    range, < π), so with the default margin of three object heights
    ``W < 0.05`` past the border: ambient light leaves no shadow deeper than
    that there, though light from near the horizon can.

    ``levels`` refine it where the shadow changes fast (next to the object,
    at its contact with the floor, along walls rising from the floor): level
    ``l`` has cell ``cell_mm / 2^(l+1)`` on the same lattice and a node
    rectangle inside the previous level's; a point is looked up bilinearly
    in the finest level whose rectangle holds it.  A level's nodes on and
    next to its border are the previous level's interpolant, so the field
    is continuous across the hand-over.

    Accuracy against brute-force ray casting (tests/test_prt.py), ``S_diff``
    where it exceeds 0.05, three lightings, default settings: on the test
    object (a ring 80 mm tall with a post; coarse cells 7.4 mm, finest
    0.23 mm) within 1.3 % (0.27 % rms) at 2576 random points over the whole
    extent, around the object and right next to it, the floor under the
    ring included; on the benchmark star within 0.9 %.  Except (i) floor
    inside the post's solid base, where the object stands on the floor:
    covered in every direction, never visible, and not held to it; (ii)
    within about 0.7 mm (3 finest cells) of the foot of a vertical edge
    standing on the floor (the post's corners), where the shadow's limit
    depends on the direction of approach and no continuous interpolant can
    follow it (measured: up to 17 % at 0.05 mm, 2 % at 0.6 mm).
    """

    coeffs: np.ndarray      #: (Gy, Gx, 9) float32, N_i at each coarse node
    origin_xy: np.ndarray   #: (2,) float64, mm, position of node [0, 0]
    cell_mm: float          #: coarse node spacing in mm
    levels: tuple[ShadowLevel, ...] = ()  #: finer grids, coarse to fine, each inside the previous

    def __post_init__(self):
        coeffs = np.asarray(self.coeffs, dtype=np.float32)
        origin = np.asarray(self.origin_xy, dtype=np.float64)
        if coeffs.ndim != 3 or coeffs.shape[2] != SH_COUNT or min(coeffs.shape[:2]) < 1:
            raise InputError(f"shadow field: coeffs must have shape (Gy, Gx, 9), got {coeffs.shape}")
        if origin.shape != (2,) or not (math.isfinite(self.cell_mm) and self.cell_mm > 0):
            raise InputError(f"shadow field: needs origin_xy (2,) and a positive cell_mm, "
                             f"got {origin.shape} and {self.cell_mm!r}")
        levels = tuple(self.levels)
        if not all(isinstance(level, ShadowLevel) for level in levels):
            raise InputError("shadow field: levels must be ShadowLevel instances")
        for i in range(1, len(levels)):
            if not (_rectangle(levels[i])[0] >= _rectangle(levels[i - 1])[0] - 1e-6).all() or not (
                    _rectangle(levels[i])[1] <= _rectangle(levels[i - 1])[1] + 1e-6).all():
                raise InputError(f"shadow field: level {i} does not lie inside level {i - 1}")
        object.__setattr__(self, "coeffs", coeffs)
        object.__setattr__(self, "origin_xy", origin)
        object.__setattr__(self, "cell_mm", float(self.cell_mm))
        object.__setattr__(self, "levels", levels)
        padded = np.zeros((coeffs.shape[0] + 2, coeffs.shape[1] + 2, SH_COUNT), dtype=np.float32)
        padded[1:-1, 1:-1] = coeffs
        object.__setattr__(self, "_padded", padded.reshape(-1, SH_COUNT))

    @property
    def shape(self) -> tuple[int, int]:
        """Coarse grid size (Gy, Gx)."""
        return self.coeffs.shape[0], self.coeffs.shape[1]

    def node_positions(self) -> np.ndarray:
        """(Gy, Gx, 2) float64: (x, y) of every coarse node in mm, object frame."""
        gy, gx = self.shape
        xs = self.origin_xy[0] + self.cell_mm * np.arange(gx)
        ys = self.origin_xy[1] + self.cell_mm * np.arange(gy)
        return np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)

    def sample(self, points_xy: np.ndarray) -> np.ndarray:
        """Lookup of the numerators: bilinear in the finest level holding each point.

        Parameters
        ----------
        points_xy : (..., 2) float array
            Floor points (x, y) in mm in the object frame.

        Returns
        -------
        (..., 9) float32
            ``N_i`` at each point; zero more than one coarse cell beyond the
            coarse grid.
        """
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.shape[-1:] != (2,):
            raise InputError(f"points_xy: expected shape (..., 2), got {pts.shape}")
        flat = pts.reshape(-1, 2)
        # The finest level holding each point (-1: the coarse grid); levels are nested.
        which = np.full(len(flat), -1, dtype=np.int8)
        held = np.arange(len(flat))
        for i, level in enumerate(self.levels):
            held = held[level.contains(flat[held])]
            which[held] = i
        out = np.empty((len(flat), SH_COUNT), dtype=np.float32)
        for i in range(-1, len(self.levels)):
            sel = np.nonzero(which == i)[0]
            if len(sel) == len(flat):
                sel = slice(None)
            elif len(sel) == 0:
                continue
            out[sel] = self._coarse(flat[sel]) if i < 0 else self.levels[i].interpolate(flat[sel])
        return out.reshape(pts.shape[:-1] + (SH_COUNT,))

    def _coarse(self, pts: np.ndarray) -> np.ndarray:
        """Coarse-grid numerators (P, 9) float32 at points (P, 2), fading to zero one cell beyond the grid."""
        gy, gx = self.shape
        # Continuous index into the grid padded with one ring of zero nodes.
        fx = (pts[:, 0] - self.origin_xy[0]) / self.cell_mm + 1.0
        fy = (pts[:, 1] - self.origin_xy[1]) / self.cell_mm + 1.0
        inside = (fx >= 0) & (fx <= gx + 1) & (fy >= 0) & (fy <= gy + 1)
        out = _lerp(self._padded, gx + 2, np.clip(fx, 0.0, gx + 1.0), np.clip(fy, 0.0, gy + 1.0))
        out[~inside] = 0.0
        return out

    def shadow(self, c: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """Raw diffuse shadow ``S_diff = Σ c_i N_i / Σ c_i d_i`` (Eq. 11).

        Parameters
        ----------
        c : (9,) float array
            Lighting in the object frame (see :func:`object_frame_lighting`).
            Not clamped: a windowed lighting can give values outside [0, 1].
        points_xy : (..., 2) float array
            Floor points in mm in the object frame.

        Returns
        -------
        (...) float32
        """
        c = _check_lighting(c)
        den = float(FLOOR_DENOMINATOR @ c)
        if not den > 0.0:
            raise InputError(f"c: the lighting gives the unoccluded floor no light (Σ c·d = {den:.6g})")
        return (self.sample(points_xy) @ c.astype(np.float32) / np.float32(den)).astype(np.float32)


def _check_lighting(c) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    if c.shape != (SH_COUNT,) or not np.all(np.isfinite(c)):
        raise InputError(f"c: expected 9 finite SH coefficients, got shape {c.shape}")
    return c


def floor_grid(vertices: np.ndarray, *, size: int = DEFAULT_GRID_SIZE,
               margin: float = DEFAULT_GRID_MARGIN) -> tuple[np.ndarray, float]:
    """Square floor grid around the object: origin (2,) mm and cell size mm.

    Centred on the footprint's bounding-box centre; half-width = footprint
    radius (largest horizontal distance of a vertex from that centre) +
    ``margin`` × object height; ``size`` nodes per side.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if int(size) != size or size < 2:
        raise InputError(f"grid_size: expected an integer >= 2, got {size!r}")
    if not margin >= 0:
        raise InputError(f"grid_margin: expected a non-negative number of object heights, got {margin!r}")
    centre = 0.5 * (v[:, :2].min(axis=0) + v[:, :2].max(axis=0))
    radius = float(np.linalg.norm(v[:, :2] - centre, axis=1).max())
    height = float(v[:, 2].max() - min(0.0, v[:, 2].min()))
    half = max(radius + margin * height, 1e-3)
    cell = 2.0 * half / (int(size) - 1)
    return centre - half, cell

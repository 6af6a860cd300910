"""The floor shadow's precomputation (:mod:`renderer.prt`): the floor numerator
``N_i(x)`` ray cast on the footprint's sky boxes, on a coarse grid refined where the
shadow changes fast (:func:`shadow_field`).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .errors import InputError
from .sh import COSINE_LOBE, FLOOR_DENOMINATOR, SH_BAND, SH_COUNT, sh_basis

from .prt_field import DEFAULT_GRID_MARGIN, DEFAULT_GRID_SIZE, ShadowField, ShadowLevel, floor_grid
from .prt_rays import (DEFAULT_FLOOR_SAMPLES, _COARSE_END, _FIELD_END, _Progress, _batches, _below_scene,
                       _check_mesh, _check_samples, _epsilon, _lattice, _make_scene, _occluded,
                       _weighted_basis, _wrapped_shift)


# ---------------------------------------------------------- floor shadow ----

def _footprint_polygon(v: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex polygon (H, 2) holding the object's floor footprint, mm."""
    from scipy.spatial import ConvexHull, QhullError

    xy = v[:, :2].astype(np.float64)
    try:
        hull = ConvexHull(xy)
        return xy[hull.vertices]
    except (QhullError, ValueError):
        # Flat footprint (all vertices on a line or one point): its bounding box, padded.
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = 1e-3 * max(float(np.ptp(v, axis=0).max()), 1e-3)
        lo, hi = lo - pad, hi + pad
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def _sky_boxes(poly: np.ndarray, z_max: float, pts: np.ndarray):
    """Per floor point, a box in (azimuth, elevation) holding every direction to the object.

    Any object point lies over the footprint's convex hull and at most
    ``z_max`` high, so seen from ``x`` its azimuth lies within the hull's
    azimuth range and its elevation below ``atan(z_max / ρ)``, ρ the
    distance from ``x`` to the hull.  Points over the hull get the whole
    hemisphere.  Returns azimuth start and width (P,) rad, and
    ``cos² e_max`` (P,) (the box spans sin²θ in [cos² e_max, 1], θ polar).
    """
    a, b = poly, np.roll(poly, -1, axis=0)
    edge = b - a
    rel = pts[:, None, :] - a[None, :, :]
    # Counter-clockwise polygon: outside iff on the right of some edge.
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    outside = np.any(cross < 0, axis=1)
    t = np.clip(np.einsum("phk,hk->ph", rel, edge) / np.maximum(np.einsum("hk,hk->h", edge, edge), 1e-30),
                0.0, 1.0)
    rho = np.sqrt(np.min(np.sum((rel - t[..., None] * edge[None]) ** 2, axis=-1), axis=1))
    centre = poly.mean(axis=0)
    phi_c = np.arctan2(centre[1] - pts[:, 1], centre[0] - pts[:, 0])
    phi_v = np.arctan2(poly[None, :, 1] - pts[:, None, 1], poly[None, :, 0] - pts[:, None, 0])
    dphi = np.mod(phi_v - phi_c[:, None] + np.pi, 2.0 * np.pi) - np.pi
    margin = 1e-4
    start = np.where(outside, phi_c + dphi.min(axis=1) - margin, 0.0)
    width = np.where(outside, np.minimum(2.0 * np.pi, np.ptp(dphi, axis=1) + 2 * margin), 2.0 * np.pi)
    e_max = np.where(outside & (rho > 0), np.minimum(0.5 * np.pi, np.arctan2(z_max, rho) + margin), 0.5 * np.pi)
    return start, width, np.cos(e_max) ** 2


#: Sample tiers of the floor: a point whose sky box carries at least this
#: much cosine weight (the deepest shadow an ambient light could leave there)
#: gets this fraction of the samples.  Under the lightings of the accuracy
#: criterion no point with ``W < 0.03`` was seen to hold a shadow deeper than
#: 0.05; the tiers above it keep the relative noise near 1 % at worst.
_FLOOR_TIERS = ((0.1, 1.0), (0.03, 0.5), (0.01, 0.125), (0.0, 0.03125))
_MIN_FLOOR_SAMPLES = 32


def _floor_coefficients(scene, v, points_xy, samples, rng, eps, tick: Callable[[int, int], None] | None = None
                        ) -> tuple[np.ndarray, np.ndarray, int]:
    """Numerators at floor points (P, 2): (P, 9) float32, ``enclosed`` (P,) bool and the directions sampled.

    ``enclosed`` marks points where every sampled direction of the whole
    hemisphere hits the object: floor covered by the object in every
    direction (inside its solid base, or sealed under it), which no camera
    above the floor can see.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    origins = np.concatenate([pts, np.full((len(pts), 1), eps)], axis=1)
    poly = _footprint_polygon(v)
    step = max(1, (1 << 20) // len(poly))
    boxes = [_sky_boxes(poly, float(v[:, 2].max()), pts[i:i + step]) for i in range(0, len(pts), step)]
    start, width, cos2_lo = (np.concatenate(part) for part in zip(*boxes))
    # Cosine-weighted hemisphere sampling restricted to the box: sin²θ uniform
    # in [cos² e_max, 1], azimuth uniform; every sample weighs the box's weight.
    box_weight = width / (2.0 * np.pi) * (1.0 - cos2_lo)
    per_point = np.empty(len(pts), dtype=np.int64)
    for low, fraction in reversed(_FLOOR_TIERS):
        per_point[box_weight >= low] = max(min(samples, _MIN_FLOOR_SAMPLES), int(round(samples * fraction)))
    out = np.empty((len(pts), SH_COUNT), dtype=np.float32)
    enclosed = np.zeros(len(pts), dtype=bool)
    shift = rng.random((len(pts), 2)).astype(np.float32)
    below = _below_scene(v)
    total, done = int(per_point.sum()), 0
    for count in np.unique(per_point):
        group = np.nonzero(per_point == count)[0]
        u1, u2 = _lattice(int(count))
        for sl in _batches(len(group), int(count)):
            idx = group[sl]
            a = _wrapped_shift(u1, shift[idx, :1])
            b = _wrapped_shift(u2, shift[idx, 1:])
            lo = cos2_lo[idx, None].astype(np.float32)
            sin2 = lo + a * (1.0 - lo)
            sin_t = np.sqrt(sin2)
            phi = start[idx, None].astype(np.float32) + b * width[idx, None].astype(np.float32)
            d = (sin_t * np.cos(phi), sin_t * np.sin(phi), np.sqrt(np.maximum(np.float32(0.0), 1.0 - sin2)))
            hit = _occluded(scene, origins[idx], d, below)
            enclosed[idx] = hit.all(axis=1) & (box_weight[idx] > 1.0 - 1e-9)   # whole hemisphere sampled
            out[idx] = _weighted_basis(hit.astype(np.float32), d) * (box_weight[idx, None] / count)
            done += len(idx) * int(count)
            if tick is not None:
                tick(done, total)
    return out, enclosed, int(per_point.sum())


def floor_shadow_coefficients(vertices: np.ndarray, faces: np.ndarray, points_xy: np.ndarray, *,
                              samples: int = DEFAULT_FLOOR_SAMPLES, seed: int = 0) -> np.ndarray:
    """Diffuse-shadow numerator coefficients at given floor points.

    ``N_i(x) = ∫_{z>0} Y_i(ω) cosθ/π S_F(x, ω) dω`` with ``S_F = 1`` where
    the ray from ``x`` (lifted to z = 1e-4 of the bounding-box diagonal) hits
    the object.  ``S_diff = Σ c_i N_i / Σ c_i d_i`` (Eq. 11).

    Parameters
    ----------
    vertices, faces : as in :func:`vertex_transfer`
        The object in its own frame (mm, standing on z = 0).
    points_xy : (..., 2) float array
        Floor points (x, y) in mm in the object frame.
    samples : int
        Directions for points that can hold a deep shadow, cosine-weighted
        within the point's sky box (see the module notes), stratified and
        shifted per point.  Points whose box carries little cosine weight
        ``W`` (so little shadow: ``N_0 ≤ Y_0 W``) get fewer: ``W ≥ 0.1`` →
        all, ``≥ 0.03`` → 1/2, ``≥ 0.01`` → 1/8, else 1/32 (at least 32).
        With the default 2048 the raw shadow ``S_diff`` is within 0.26 %
        rms, 1.2 % at worst, of a brute-force reference where it exceeds
        0.05 (2600 points around the test object of tests/test_prt.py, 3
        lightings).
    seed : int
        Seed of the per-point lattice shifts.

    Returns
    -------
    (..., 9) float32
        ``N_i`` per point (object frame).
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.shape[-1:] != (2,):
        raise InputError(f"points_xy: expected shape (..., 2), got {pts.shape}")
    out, _, _ = _floor_coefficients(_make_scene(v, f), v, pts, samples, np.random.default_rng(seed), _epsilon(v))
    return out.reshape(pts.shape[:-1] + (SH_COUNT,))


# ---------------------------------------------------------- refinement ----

def _probe_lightings() -> tuple[np.ndarray, np.ndarray]:
    """Lightings the refinement holds to its tolerance: (9, K) coefficients and their ``Σ c·d`` (K,).

    An ambient of radiance 0.1 plus one clamped-cosine lobe (``COSINE_LOBE``
    times the basis at its direction, peak radiance 0.34) from 12 azimuths
    at elevations 10°, 25°, 40° and 60° and from the zenith, and the ambient
    alone.  The relative error of ``S_diff`` under a positive mixture of
    lightings is at most the largest of its parts' (a ratio of sums), so
    these stand for the accuracy criterion's lightings: ambient 0.2-0.5
    plus two or three such lobes of weight 1-5 (tests/test_prt.py).
    """
    ambient = np.eye(SH_COUNT)[0] / sh_basis(np.zeros(3))[0]      # radiance 1 from every direction
    lobe = COSINE_LOBE[SH_BAND]
    cols = [ambient]
    dirs = []
    for el, az0 in ((10, 0), (25, 15), (40, 0), (60, 15)):
        for az in np.radians(az0 + 30.0 * np.arange(12)):
            e = math.radians(el)
            dirs.append((math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e)))
    dirs.append((0.0, 0.0, 1.0))
    cols += [0.1 * ambient + lobe * sh_basis(np.array(d)) for d in dirs]
    c = np.stack(cols, axis=1)
    return c, FLOOR_DENOMINATOR @ c


_PROBES, _PROBE_DEN = _probe_lightings()
#: Refinement defaults: estimated bilinear error allowed per cell (relative
#: to the probe lightings' shadow where it exceeds 0.05) and the number of
#: levels (finest cell = coarse cell / 2^levels).
DEFAULT_REFINE_TOL = 0.01
DEFAULT_REFINE_LEVELS = 5
# Probes whose shadow over a cell is fainter than this are ignored there,
# and errors are measured relative to at least 0.05 (the criterion's floor).
_REFINE_GATE = 0.03
# Guard against runaway refinement (pathological meshes): new nodes in all.
_MAX_REFINED_NODES = 60000
# The D/8 estimate is exact for a locally quadratic field but 4x low at worst
# across a kink (a line where the shadow's slope jumps, e.g. in the plane of
# a flat face): a compromise factor, measured on the test objects.
_KINK_FACTOR = 1.5


def _second_difference(a: np.ndarray, open_: np.ndarray, axis: int) -> np.ndarray:
    """Second differences of a (Gy, Gx, K) along ``axis`` (0 or 1), per node.

    Central where its three nodes are open (not enclosed), else one-sided
    (forward, then backward), else 0: enclosed nodes hold extrapolated
    values that would hide the curvature next to them.
    """
    a = np.moveaxis(a, axis, 0)
    o = np.moveaxis(open_, axis, 0)
    out = np.zeros_like(a)
    if a.shape[0] < 3:
        return np.moveaxis(out, 0, axis)
    c = a[:-2] - 2.0 * a[1:-1] + a[2:]           # the stencil centred on node m, stored at m - 1
    ok = o[:-2] & o[1:-1] & o[2:]
    have = np.zeros(o.shape, dtype=bool)
    # Node i takes the stencil centred on itself, else on i + 1, else on i - 1.
    for dst in (slice(1, -1), slice(0, -2), slice(2, None)):
        take = ok & ~have[dst]
        out[dst] = np.where(take[..., None], c, out[dst])
        have[dst] |= take
    return np.moveaxis(out, 0, axis)


def _cell_errors(values: np.ndarray, enclosed: np.ndarray, gate: float = _REFINE_GATE) -> np.ndarray:
    """Estimated worst relative bilinear error of every cell: (Gy-1, Gx-1) float64.

    For a locally quadratic field the bilinear error is ``D/8`` at an edge's
    midpoint (D the second difference along the edge) and ``(Dxx + Dyy)/8``
    at the centre; D per edge is the mean of its two nodes', and the
    estimate is scaled by :data:`_KINK_FACTOR`.  Relative to each probe
    lighting's shadow over the cell (at least 0.05), over the probes that
    shadow the cell by ``gate`` or more.
    """
    a = values.astype(np.float64) @ _PROBES                     # (Gy, Gx, K)
    open_ = ~enclosed
    dxx = _second_difference(a, open_, 1)
    dyy = _second_difference(a, open_, 0)
    ex = 0.5 * (dxx[:, :-1] + dxx[:, 1:])                       # horizontal edges (Gy, Gx-1)
    ey = 0.5 * (dyy[:-1] + dyy[1:])                             # vertical edges (Gy-1, Gx)
    bottom, top, left, right = ex[:-1], ex[1:], ey[:, :-1], ey[:, 1:]
    centre = 0.5 * (bottom + top + left + right)
    err = np.maximum.reduce([np.abs(bottom), np.abs(top), np.abs(left), np.abs(right), np.abs(centre)])
    err *= _KINK_FACTOR / 8.0
    s = 0.25 * (a[:-1, :-1] + a[:-1, 1:] + a[1:, :-1] + a[1:, 1:])
    den = np.where(s >= gate * _PROBE_DEN, np.maximum(s, 0.05 * _PROBE_DEN), np.inf)
    return (err / den).max(axis=-1)


def _fill_enclosed(values: np.ndarray, enclosed: np.ndarray) -> np.ndarray:
    """Enclosed nodes next to open ones get the open side's field, extrapolated.

    Their own value (fully shadowed floor that no camera sees) would leak
    into the bilinear cells it shares with visible floor.  Each such node
    takes the mean, over the grid axes with an open neighbour, of the
    least-squares line through up to three open nodes in a row, extrapolated
    one step; diagonals only where no axis has an open neighbour.  Returns a
    new (Gy, Gx, 9) float32 array.
    """
    out = values.copy()
    todo = enclosed.copy()
    if not todo.any() or todo.all():
        return out
    gy, gx = enclosed.shape
    pad = 3
    vp = np.zeros((gy + 2 * pad, gx + 2 * pad, SH_COUNT), dtype=np.float64)
    vp[pad:-pad, pad:-pad] = values
    op = np.zeros((gy + 2 * pad, gx + 2 * pad), dtype=bool)
    op[pad:-pad, pad:-pad] = ~enclosed

    def at(arr, dj, dk):
        return arr[pad + dj:pad + dj + gy, pad + dk:pad + dk + gx]

    for dirs in (((0, 1), (0, -1), (1, 0), (-1, 0)), ((1, 1), (1, -1), (-1, 1), (-1, -1))):
        acc = np.zeros((gy, gx, SH_COUNT))
        count = np.zeros((gy, gx))
        for dj, dk in dirs:
            o1, o2, o3 = (at(op, s * dj, s * dk) for s in (1, 2, 3))
            v1, v2, v3 = (at(vp, s * dj, s * dk) for s in (1, 2, 3))
            line = np.where((o2 & o3)[..., None], (4.0 * v1 + v2 - 2.0 * v3) / 3.0,
                            np.where(o2[..., None], 2.0 * v1 - v2, v1))
            use = todo & o1
            acc += np.where(use[..., None], line, 0.0)
            count += use
        done = count > 0
        out[done] = (acc[done] / count[done][:, None]).astype(np.float32)
        todo &= ~done
        if not todo.any():
            break
    return out


def _refine(scene, v, field: ShadowField, enclosed0: np.ndarray, samples: int, rng, eps,
            tol: float, max_levels: int, progress: _Progress | None = None) -> tuple[ShadowField, list[int], int]:
    """Add refinement levels to a coarse field: the field, new nodes per level and directions sampled.

    Level by level, every cell whose estimated error (:func:`_cell_errors`)
    exceeds the tolerance, or that has both enclosed and open corners, is
    split in four; the new nodes are ray cast (the coarser level's node
    values are kept where they were ray cast), the rest of the level's
    rectangle is the coarser field's interpolant.  The tolerance is raised
    to the sampling noise (~1 % at 2048 samples, × (2048/samples)^0.75):
    differences below it are noise, not curvature.  Refinement stops before
    a level that would take the new nodes past ``_MAX_REFINED_NODES``.
    """
    tol = max(float(tol), 0.01 * (DEFAULT_FLOOR_SAMPLES / samples) ** 0.75)
    values, enc = field.coeffs, enclosed0
    cast = np.ones(enc.shape, dtype=bool)            # nodes whose values were ray cast (or reused)
    offset = np.zeros(2, dtype=np.int64)             # (row, column) of node [0, 0] on this level's lattice
    cell = field.cell_mm
    levels: list[ShadowLevel] = []
    counts: list[int] = []
    rays = 0
    budget = _MAX_REFINED_NODES
    for level in range(int(max_levels)):
        err = _cell_errors(values, enc)
        corners = enc[:-1, :-1].astype(np.int8) + enc[:-1, 1:] + enc[1:, :-1] + enc[1:, 1:]
        straddles = (corners > 0) & (corners < 4)
        score = np.where(straddles, np.inf, np.where(corners == 0, err, 0.0))
        # The outermost cells stay unsplit, so that every level lies inside the previous one.
        score[0, :] = score[-1, :] = score[:, 0] = score[:, -1] = 0.0
        cj, ck = np.nonzero(score > tol)
        if len(cj) == 0:
            break
        # The 3 x 3 nodes of each split cell on the next lattice.
        sub = np.arange(3)
        fj = (2 * (cj + offset[0]))[:, None, None] + sub[None, :, None]
        fk = (2 * (ck + offset[1]))[:, None, None] + sub[None, None, :]
        fj, fk = np.broadcast_arrays(fj, fk)
        new_offset = np.array([fj.min() - 1, fk.min() - 1])
        shape = (int(fj.max() - new_offset[0] + 2), int(fk.max() - new_offset[1] + 2))
        flat = np.unique((fj - new_offset[0]) * shape[1] + (fk - new_offset[1]))
        jj, kk = flat // shape[1], flat % shape[1]
        gj, gk = jj + new_offset[0], kk + new_offset[1]
        pj, pk = gj // 2 - offset[0], gk // 2 - offset[1]
        reuse = (gj % 2 == 0) & (gk % 2 == 0)
        reuse[reuse] = cast[pj[reuse], pk[reuse]]
        fresh = ~reuse
        if fresh.sum() > budget:
            break
        cell /= 2.0
        origin = field.origin_xy + cell * new_offset[::-1].astype(np.float64)
        xs = origin[0] + cell * np.arange(shape[1])
        ys = origin[1] + cell * np.arange(shape[0])
        nodes = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)
        level_values = field.sample(nodes)
        level_enc = np.zeros(shape, dtype=bool)
        level_cast = np.zeros(shape, dtype=bool)
        level_cast[jj, kk] = True
        level_values[jj[reuse], kk[reuse]] = values[pj[reuse], pk[reuse]]
        level_enc[jj[reuse], kk[reuse]] = enc[pj[reuse], pk[reuse]]
        tick = None
        if progress is not None:
            count = int(fresh.sum())
            rest = min(count * (int(max_levels) - level - 1), max(budget - count, 0))
            end = progress.last + (_FIELD_END - progress.last) * count / max(count + rest, 1)
            progress.span(progress.last, end, f"floor shadow, refinement level {level + 1}")
            tick = progress.tick
        new_values, new_enc, r = _floor_coefficients(scene, v, nodes[jj[fresh], kk[fresh]], samples, rng, eps,
                                                     tick)
        level_values[jj[fresh], kk[fresh]] = new_values
        level_enc[jj[fresh], kk[fresh]] = new_enc
        level_values = _fill_enclosed(level_values, level_enc)
        levels.append(ShadowLevel(level_values, origin, cell))
        field = ShadowField(field.coeffs, field.origin_xy, field.cell_mm, tuple(levels))
        counts.append(int(fresh.sum()))
        rays += r
        budget -= int(fresh.sum())
        values, enc, cast, offset = level_values, level_enc, level_cast, new_offset
    return field, counts, rays


def _shadow_field(scene, v, size, margin, samples, rng, eps, refine_tol=DEFAULT_REFINE_TOL,
                  refine_levels=DEFAULT_REFINE_LEVELS, progress: _Progress | None = None
                  ) -> tuple[ShadowField, int, list[int]]:
    """The field, the directions sampled and the nodes ray cast per level (coarse first)."""
    origin, cell = floor_grid(v, size=size, margin=margin)
    idx = np.arange(int(size), dtype=np.float64) * cell
    grid = np.stack(np.meshgrid(origin[0] + idx, origin[1] + idx, indexing="xy"), axis=-1)
    tick = None
    if progress is not None:
        progress.span(progress.last, _COARSE_END, "floor shadow, coarse grid")
        tick = progress.tick
    coeffs, enclosed, rays = _floor_coefficients(scene, v, grid.reshape(-1, 2), samples, rng, eps, tick)
    shape = (int(size), int(size))
    enclosed = enclosed.reshape(shape)
    coeffs = _fill_enclosed(coeffs.reshape(shape + (SH_COUNT,)), enclosed)
    field = ShadowField(coeffs, origin.astype(np.float64), float(cell))
    field, counts, more = _refine(scene, v, field, enclosed, samples, rng, eps, refine_tol, refine_levels,
                                  progress)
    return field, rays + more, [shape[0] * shape[1]] + counts


def _check_refinement(refine_tol, refine_levels) -> tuple[float, int]:
    try:
        tol = float(refine_tol)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0):
        raise InputError(f"refine_tol: expected a positive relative error, got {refine_tol!r}")
    if not (isinstance(refine_levels, (int, np.integer)) and 0 <= refine_levels <= 10):
        raise InputError(f"refine_levels: expected an integer in [0, 10], got {refine_levels!r}")
    return tol, int(refine_levels)


def shadow_field(vertices: np.ndarray, faces: np.ndarray, *, grid_size: int = DEFAULT_GRID_SIZE,
                 grid_margin: float = DEFAULT_GRID_MARGIN, samples: int = DEFAULT_FLOOR_SAMPLES,
                 refine_tol: float = DEFAULT_REFINE_TOL, refine_levels: int = DEFAULT_REFINE_LEVELS,
                 seed: int = 0) -> ShadowField:
    """Floor shadow-numerator field of an object (object frame).

    Parameters
    ----------
    vertices, faces : as in :func:`vertex_transfer`
    grid_size : int
        Nodes per side of the square coarse grid.
    grid_margin : float
        Coarse grid half-width beyond the footprint radius, in object heights
        (shadows under low light reach far).
    samples : int
        Directions per node near the object (see
        :func:`floor_shadow_coefficients`).
    refine_tol : float
        Estimated relative bilinear error above which a cell is split (see
        :class:`ShadowField`); at least the sampling noise.
    refine_levels : int
        Most refinement levels (0: the coarse grid alone); the finest cell is
        the coarse one / 2^refine_levels.
    seed : int
        Seed of the per-node lattice shifts.

    Returns
    -------
    ShadowField
    """
    v, f = _check_mesh(vertices, faces)
    samples = _check_samples(samples, "samples")
    refine_tol, refine_levels = _check_refinement(refine_tol, refine_levels)
    field, _, _ = _shadow_field(_make_scene(v, f), v, grid_size, grid_margin, samples,
                                np.random.default_rng(seed), _epsilon(v), refine_tol, refine_levels)
    return field

"""Ray sampling of the PRT precomputation (:mod:`renderer.prt`): input checks, open3d
scenes, the rank-1 lattices of directions with their per-point shifts, the occlusion
queries in batches, and the progress reporting of the whole precomputation.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .errors import InputError
from .sh import SH_COUNT, sh_basis

#: Default sample counts.
DEFAULT_VERTEX_SAMPLES = 256
DEFAULT_FLOOR_SAMPLES = 2048

# Rays per open3d call: large enough to keep Embree busy, small enough that
# the arrays of one batch stay around 60 MB.
_RAYS_PER_BATCH = 1 << 20
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


#: ``progress(fraction, stage)`` of :func:`compute`.
ProgressFn = Callable[[float, str], None]
#: Where each part of :func:`compute` ends on the progress scale.
_COARSE_END, _FIELD_END = 0.25, 0.9


class _Progress:
    """Maps the parts of the work onto [0, 1] and calls the user's callback
    with a fraction that never decreases.  ``tick(done, total)`` reports
    within the current span."""

    def __init__(self, callback: ProgressFn | None) -> None:
        self.callback = callback
        self.last = 0.0
        self.lo, self.hi, self.stage = 0.0, 0.0, ""

    def span(self, lo: float, hi: float, stage: str) -> None:
        self.lo, self.hi, self.stage = lo, hi, stage
        self.report(lo, stage)

    def tick(self, done: int, total: int) -> None:
        self.report(self.lo + (self.hi - self.lo) * (done / max(total, 1)), self.stage)

    def report(self, fraction: float, stage: str) -> None:
        self.last = max(self.last, min(1.0, float(fraction)))
        if self.callback is not None:
            self.callback(self.last, stage)


# ---------------------------------------------------------------- inputs ----

def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InputError(f"vertices: expected shape (N, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InputError(f"faces: expected shape (F, 3), got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"faces: expected integer vertex indices, got {f.dtype}")
    v = np.ascontiguousarray(v, dtype=np.float32)
    if not np.all(np.isfinite(v)):
        raise InputError("vertices: contain NaN or infinite coordinates")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(f"faces: indices must lie in [0, {v.shape[0] - 1}], got [{f.min()}, {f.max()}]")
    f = np.ascontiguousarray(f, dtype=np.int32)
    size = float(np.ptp(v, axis=0).max())
    if v[:, 2].min() < -1e-3 * size:
        raise InputError(f"vertices: the object must stand on the floor z = 0 "
                         f"(lowest point at z = 0), its lowest z is {v[:, 2].min():.6g} mm")
    return v, f


def _epsilon(vertices: np.ndarray) -> float:
    """Ray offset in mm, relative to the object's size (float32 safe)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    return max(1e-4 * diag, 1e-6)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals.

    Parameters
    ----------
    vertices : (N, 3) float array
        Positions in mm, any frame.
    faces : (F, 3) int array
        Counter-clockwise (outward) vertex indices.

    Returns
    -------
    (N, 3) float32
        Unit normals, the sum of the adjacent faces' normals weighted by their
        areas.  Vertices no face uses (or whose faces are all degenerate) get
        +Z.
    """
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    # The cross product's length is twice the face area: area weighting for free.
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    idx = f.reshape(-1)
    acc = np.stack([np.bincount(idx, weights=np.repeat(fn[:, k], 3), minlength=len(v))
                    for k in range(3)], axis=1)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    out = np.where(length > 0, acc / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


# -------------------------------------------------------------- sampling ----

def _make_scene(vertices: np.ndarray, faces: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices, dtype=o3d.core.float32),
                        o3d.core.Tensor(faces.astype(np.uint32), dtype=o3d.core.uint32))
    # Embree builds its BVH on the first query: do it here, not in a timed stage.
    scene.test_occlusions(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], dtype=np.float32)))
    return scene


def _sh_quadratic_form() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The order-3 basis as polynomials ``Y_i(d) = a_i + b_i·d + dᵀ C_i d``.

    Read off :func:`renderer.sh.sh_basis` (each Y_i is a quadratic polynomial
    of the direction), so that ``Σ_s w_s Y_i(d_s)`` needs only the weighted
    moments of the directions.  Returns a (9,), b (3, 9), C (3, 3, 9).
    """
    e = np.eye(3)
    a = sh_basis(np.zeros(3))
    plus, minus = sh_basis(e), sh_basis(-e)
    b = 0.5 * (plus - minus)
    c = np.zeros((3, 3, SH_COUNT))
    for k in range(3):
        c[k, k] = 0.5 * (plus[k] + minus[k]) - a
    for k in range(3):
        for j in range(k + 1, 3):
            both = sh_basis(e[k] + e[j])
            c[k, j] = c[j, k] = 0.5 * (both - a - b[k] - b[j] - c[k, k] - c[j, j])
    return a, b, c


_SH_A, _SH_B, _SH_C = _sh_quadratic_form()


def _weighted_basis(w: np.ndarray, d: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """``Σ_s w[p, s] Y_i(d[p, s])`` for (P, S) weights and direction components: (P, 9) float64."""
    wd = [w * dk for dk in d]
    m0 = w.sum(axis=1, dtype=np.float64)
    out = m0[:, None] * _SH_A[None, :]
    for k in range(3):
        out += wd[k].sum(axis=1, dtype=np.float64)[:, None] * _SH_B[k][None, :]
        for j in range(k, 3):
            mkj = np.einsum("ps,ps->p", wd[k], d[j]).astype(np.float64)
            out += mkj[:, None] * (_SH_C[k, j] if j == k else 2.0 * _SH_C[k, j])[None, :]
    return out


def _lattice(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Rank-1 (golden-ratio) lattice in the unit square: u1, u2 (S,) float32.

    Ordered row by row in u1 with alternating direction in u2, so that
    consecutive rays of one point are close (Embree runs faster on coherent
    rays).
    """
    k = np.arange(samples, dtype=np.float64)
    u1 = (k + 0.5) / samples
    u2 = np.mod(k * _GOLDEN, 1.0)
    rows = max(1, int(round(math.sqrt(samples))))
    band = np.floor(u1 * rows)
    order = np.lexsort((np.where(band % 2 == 0, u2, -u2), band))
    return u1[order].astype(np.float32), u2[order].astype(np.float32)


def _frames(axis: np.ndarray, spin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangents (t, b) of unit axes (P, 3), turned by ``spin`` (P,) rad about the axis.

    Branchless basis of Duff et al. (2017); the per-point spin is the
    Cranley-Patterson shift of the lattice's azimuth.
    """
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    bb = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * bb, -sign * x], axis=-1)
    b = np.stack([bb, sign + y * y * a, -y], axis=-1)
    cs, sn = np.cos(spin)[:, None], np.sin(spin)[:, None]
    return cs * t + sn * b, cs * b - sn * t


def _directions(axis, spin, cos_t, sin_t, cphi, sphi):
    """World directions as three contiguous (P, S) float32 arrays.

    ``axis`` (P, 3) unit, ``spin`` (P,) rad, ``cos_t``/``sin_t`` (P, S) polar
    angle about the axis, ``cphi``/``sphi`` (S,) lattice azimuth.
    """
    t, b = _frames(axis.astype(np.float64), spin)
    lx, ly = sin_t * cphi[None, :], sin_t * sphi[None, :]
    t, b, axis = t.astype(np.float32), b.astype(np.float32), axis.astype(np.float32)
    return tuple(lx * t[:, k, None] + ly * b[:, k, None] + cos_t * axis[:, k, None] for k in range(3))


def _occluded(scene, origins: np.ndarray, d, below_z: float, downward: bool = False) -> np.ndarray:
    """(P, S) bool: does the ray from origin (P, 3) along d hit the mesh.

    Rays pointing below the horizon (d_z < 0, or d_z <= 0 unless
    ``downward``) are moved below the whole scene (origin z = ``below_z``)
    so Embree rejects them at once; their answer is never used.  With
    ``downward`` the rays with d_z < 0 are cast from their origin too: the
    mesh lies above the floor, so such a ray hits it, if at all, before it
    reaches the floor.
    """
    import open3d as o3d

    p, s = d[0].shape
    rays = np.empty((p, s, 6), dtype=np.float32)
    rays[..., 0] = origins[:, 0, None]
    rays[..., 1] = origins[:, 1, None]
    cast = (d[2] != 0) if downward else (d[2] > 0)
    rays[..., 2] = np.where(cast, np.float32(origins[:, 2, None]), np.float32(below_z))
    for k in range(3):
        rays[..., 3 + k] = d[k]
    return scene.test_occlusions(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6))).numpy().reshape(p, s)


def _shifts(count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-point Cranley-Patterson shifts: of u1 (P, 1) float32 and of the azimuth (P,) rad."""
    shift = rng.random((count, 2))
    return shift[:, :1].astype(np.float32), 2.0 * np.pi * shift[:, 1]


def _wrapped_shift(u: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(P, S) float32: lattice coordinate u (S,) plus per-point shift (P, 1), modulo 1."""
    out = u[None, :] + shift
    out -= (out >= 1.0).astype(np.float32)
    return out


def _batches(count: int, samples: int):
    step = max(1, _RAYS_PER_BATCH // max(samples, 1))
    for start in range(0, count, step):
        yield slice(start, min(count, start + step))


def _check_samples(samples: int, name: str) -> int:
    if int(samples) != samples or samples < 1:
        raise InputError(f"{name}: expected a positive integer sample count, got {samples!r}")
    return int(samples)


def _below_scene(v: np.ndarray) -> float:
    return float(v[:, 2].min() - 10.0 * np.linalg.norm(np.ptp(v, axis=0)) - 1.0)

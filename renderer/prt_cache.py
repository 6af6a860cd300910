"""Disk cache of PRT precomputations (:mod:`renderer.prt`) and their benchmark.

One ``.npz`` file per (mesh, parameters, PRT version), named by the sha256 of
the vertex bytes, face bytes, normals, parameters and
:data:`renderer.prt.PRT_VERSION`.  Files are written atomically
(:mod:`renderer.atomic`); a file that cannot be read or does not match its
key is ignored, recomputed and replaced, never an error.  A file holds the
arrays ``transfer``, ``bounce``, ``mirror`` (N, 9), ``normals`` (N, 3), the shadow
field's ``shadow_coeffs``, ``shadow_origin``, ``shadow_cell``,
``shadow_levels`` and ``level<i>_coeffs/_origin/_cell`` per refinement
level, and ``params``, ``version``, ``key``.

The folder is ``$NEUCOMP_CACHE_DIR/prt`` when that variable is set,
``~/.cache/neucomp/prt`` otherwise (``NEUCOMP_CACHE_DIR`` names the root of
all of Neucomp's caches), or the ``cache_dir`` given to :func:`precompute`.
"""
from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass
from dataclasses import field as _field
from pathlib import Path

import numpy as np

from . import prt
from .atomic import atomic_path
from .sh import SH_COUNT

_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class PRTData:
    """Precomputed transfer of one object, object frame (Z up, mm, on z = 0).

    A white Lambertian vertex on a Lambertian floor of albedo ρ under
    object-frame lighting ``c`` leaves with ``Σ c_i (transfer_i + ρ bounce_i)``.
    """

    transfer: np.ndarray        #: (N, 9) float32, per-vertex shadowed diffuse transfer (direct light)
    normals: np.ndarray         #: (N, 3) float32, unit vertex normals used
    shadow: prt.ShadowField     #: floor diffuse-shadow numerator field
    params: dict                #: the precomputation parameters (JSON-able)
    version: int                #: :data:`renderer.prt.PRT_VERSION` that made it
    key: str                    #: cache key (hex sha256)
    from_cache: bool = False    #: True when read back from the disk cache
    #: (N, 9) float32, per-vertex floor-bounce transfer for a floor of unit
    #: albedo (:func:`renderer.prt.floor_bounce_transfer`); keyword only
    bounce: np.ndarray = _field(kw_only=True)
    #: (N, 9) float32, per-vertex mirror-bounce transfer for a mirror floor of
    #: unit reflectance (:func:`renderer.prt.mirror_bounce_transfer`); keyword
    #: only, None where not computed (the mirror image then gets no floor light)
    mirror: np.ndarray | None = _field(default=None, kw_only=True)


def default_cache_dir() -> Path:
    """``$NEUCOMP_CACHE_DIR/prt`` if the variable is set, else ``~/.cache/neucomp/prt``."""
    root = os.environ.get("NEUCOMP_CACHE_DIR")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "neucomp") / "prt"


def cache_key(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, params: dict) -> str:
    """Hex sha256 of the mesh content, the normals given (or none), the parameters and the PRT version.

    Arrays are hashed as C-ordered float32 (vertices, normals) and int32
    (faces) with their shapes, so equal meshes share a key whatever dtype
    they came in.
    """
    h = hashlib.sha256()
    h.update(f"neucomp-prt v{prt.PRT_VERSION}\n".encode())
    for name, arr, dtype in (("vertices", vertices, np.float32), ("faces", faces, np.int32),
                             ("normals", normals, np.float32)):
        if arr is None:
            h.update(f"{name}:none\n".encode())
            continue
        a = np.ascontiguousarray(arr, dtype=dtype)
        h.update(f"{name}:{a.shape}\n".encode())
        h.update(a.tobytes())
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def precompute(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None, *,
               cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
               vertex_samples: int = prt.DEFAULT_VERTEX_SAMPLES,
               floor_samples: int = prt.DEFAULT_FLOOR_SAMPLES,
               grid_size: int = prt.DEFAULT_GRID_SIZE, grid_margin: float = prt.DEFAULT_GRID_MARGIN,
               refine_tol: float = prt.DEFAULT_REFINE_TOL, refine_levels: int = prt.DEFAULT_REFINE_LEVELS,
               seed: int = 0, stats: dict | None = None, progress: prt.ProgressFn | None = None) -> PRTData:
    """Vertex transfer, floor shadow field and floor-bounce transfer, from the disk cache when there.

    Parameters
    ----------
    vertices : (N, 3) float array
        Object-frame positions in mm (Z up, lowest point at z = 0).
    faces : (F, 3) int array
        Triangles.
    normals : (N, 3) float array, optional
        Vertex normals; area-weighted face normals when omitted.
    cache_dir : path, optional
        Cache folder (see :func:`default_cache_dir`); created when missing.
    use_cache : bool
        False computes without reading or writing the cache.
    vertex_samples, floor_samples, grid_size, grid_margin, refine_tol, refine_levels, seed
        As in :func:`renderer.prt.compute`; they are part of the key.
    stats : dict, optional
        Filled with ``cache_hit`` (bool), ``total_s`` and, when computed, the
        per-stage figures of :func:`renderer.prt.compute`.
    progress : callable(fraction, stage), optional
        Passed to :func:`renderer.prt.compute` (not called on a cache hit).
        It may raise to cancel (:class:`renderer.cancel.Cancelled`): the
        exception propagates and no cache file is written.

    Returns
    -------
    PRTData
    """
    t0 = time.perf_counter()
    params = {"vertex_samples": int(vertex_samples), "floor_samples": int(floor_samples),
              "grid_size": int(grid_size), "grid_margin": float(grid_margin),
              "refine_tol": float(refine_tol), "refine_levels": int(refine_levels), "seed": int(seed)}
    stats = {} if stats is None else stats
    key = cache_key(vertices, faces, normals, params)
    path = Path(cache_dir if cache_dir is not None else default_cache_dir()) / f"{key}.npz"
    if use_cache:
        cached = _load(path, key, len(np.asarray(vertices)), params)
        if cached is not None:
            stats.update(cache_hit=True, total_s=time.perf_counter() - t0)
            return cached
    transfer, used_normals, shadow, bounce, mirror = prt.compute(
        vertices, faces, normals, vertex_samples=vertex_samples, floor_samples=floor_samples,
        grid_size=grid_size, grid_margin=grid_margin, refine_tol=refine_tol, refine_levels=refine_levels,
        seed=seed, stats=stats, progress=progress)
    data = PRTData(transfer, used_normals, shadow, params, prt.PRT_VERSION, key, bounce=bounce, mirror=mirror)
    if use_cache:
        _save(path, data)
    stats.update(cache_hit=False, total_s=time.perf_counter() - t0)
    return data


def _save(path: Path, data: PRTData) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            levels = {}
            for i, level in enumerate(data.shadow.levels):
                levels[f"level{i}_coeffs"] = level.coeffs
                levels[f"level{i}_origin"] = level.origin_xy
                levels[f"level{i}_cell"] = np.float64(level.cell_mm)
            with open(tmp, "wb") as fh:
                np.savez(fh, transfer=data.transfer, bounce=data.bounce, mirror=data.mirror, normals=data.normals,
                         shadow_coeffs=data.shadow.coeffs, shadow_origin=data.shadow.origin_xy,
                         shadow_cell=np.float64(data.shadow.cell_mm),
                         shadow_levels=np.int64(len(data.shadow.levels)),
                         params=np.array(json.dumps(data.params, sort_keys=True)),
                         version=np.int64(data.version), key=np.array(data.key), **levels)
    except OSError as exc:
        # A cache that cannot be written only costs time, never the result.
        _log.warning("PRT cache: cannot write %s (%s); continuing without caching", path, exc)


def _load(path: Path, key: str, vertex_count: int, params: dict) -> PRTData | None:
    """The cached data at ``path`` if it is complete and belongs to ``key``, else None."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = {name: z[name] for name in ("transfer", "bounce", "mirror", "normals", "shadow_coeffs",
                                                  "shadow_origin", "shadow_cell", "shadow_levels", "params", "version", "key")}
            count = int(stored["shadow_levels"])
            if not 0 <= count <= params["refine_levels"]:
                raise ValueError(f"{count} shadow levels")
            levels = [(z[f"level{i}_coeffs"].astype(np.float32, copy=False),
                       z[f"level{i}_origin"].astype(np.float64, copy=False), float(z[f"level{i}_cell"]))
                      for i in range(count)]
        size = params["grid_size"]
        transfer = stored["transfer"].astype(np.float32, copy=False)
        bounce = stored["bounce"].astype(np.float32, copy=False)
        mirror = stored["mirror"].astype(np.float32, copy=False)
        normals = stored["normals"].astype(np.float32, copy=False)
        coeffs = stored["shadow_coeffs"].astype(np.float32, copy=False)
        origin = stored["shadow_origin"].astype(np.float64, copy=False)
        cell = float(stored["shadow_cell"])
        problems = [
            str(stored["key"]) != key and "key",
            int(stored["version"]) != prt.PRT_VERSION and "version",
            json.loads(str(stored["params"])) != params and "params",
            transfer.shape != (vertex_count, SH_COUNT) and "transfer shape",
            bounce.shape != (vertex_count, SH_COUNT) and "bounce shape",
            mirror.shape != (vertex_count, SH_COUNT) and "mirror shape",
            normals.shape != (vertex_count, 3) and "normals shape",
            coeffs.shape != (size, size, SH_COUNT) and "shadow shape",
            origin.shape != (2,) and "origin shape",
            not (math.isfinite(cell) and cell > 0) and "cell size",
            not (np.all(np.isfinite(transfer)) and np.all(np.isfinite(bounce)) and np.all(np.isfinite(mirror))
                 and np.all(np.isfinite(coeffs))
                 and np.all(np.isfinite(origin))) and "non-finite values",
        ]
        for i, (lc, lo, lcell) in enumerate(levels):
            problems += [
                (lc.ndim != 3 or lc.shape[2] != SH_COUNT or min(lc.shape[:2]) < 2) and f"level {i} shape",
                lo.shape != (2,) and f"level {i} origin shape",
                not math.isclose(lcell, cell / 2 ** (i + 1), rel_tol=1e-9) and f"level {i} cell size",
                not (np.all(np.isfinite(lc)) and np.all(np.isfinite(lo))) and f"level {i} non-finite values",
            ]
        problems = [p for p in problems if p]
        if problems:
            raise ValueError(", ".join(problems))
    except Exception as exc:  # any unreadable or foreign file: recompute
        _log.warning("PRT cache: ignoring %s (%s: %s); recomputing", path, type(exc).__name__, exc)
        return None
    field = prt.ShadowField(coeffs, origin, cell, tuple(prt.ShadowLevel(*level) for level in levels))
    return PRTData(transfer, normals, field, params, prt.PRT_VERSION, key, from_cache=True, bounce=bounce,
                   mirror=mirror)


def bench_mesh(faces: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """A star-shaped test object of at least ``faces`` triangles (20480 for the default).

    An icosphere of radius 50 mm with ±35 % bumps that shadow each other,
    lifted to stand on z = 0.  Returns vertices (N, 3) float32 mm and faces
    (F, 3) int32.
    """
    import trimesh

    sub = max(0, math.ceil(math.log(max(faces, 20) / 20.0, 4) - 1e-9))
    ico = trimesh.creation.icosphere(subdivisions=sub, radius=1.0)
    d = np.asarray(ico.vertices)
    theta, phi = np.arccos(np.clip(d[:, 2], -1.0, 1.0)), np.arctan2(d[:, 1], d[:, 0])
    v = d * (50.0 * (1.0 + 0.35 * np.sin(5 * theta) * np.cos(4 * phi)))[:, None]
    v[:, 2] -= v[:, 2].min()
    return v.astype(np.float32), np.asarray(ico.faces, dtype=np.int32)


def bench_precompute(faces: int = 20000) -> dict:
    """Time the PRT precomputation of a star-shaped object of ~``faces`` triangles.

    Default parameters (256 directions per vertex, 96² coarse floor grid
    refined near the object, up to 2048 directions per node), into a fresh
    temporary cache: a cold run (hash, compute, atomic save) and a warm one
    (cache hit).

    Returns
    -------
    dict
        ``faces``, ``vertices``, ``import_s`` (open3d import, 0 when already
        imported), the stage figures of :func:`renderer.prt.compute`
        (``normals_s``, ``scene_s``, ``transfer_s``, ``bounce_s``, ``shadow_s``,
        ``vertex_rays``, ``floor_rays``, ``floor_nodes``), ``cold_s`` (whole cold
        :func:`precompute`), ``hit_s`` (cache hit) and ``mrays_per_s``.
    """
    t = time.perf_counter()
    import open3d  # noqa: F401  (its first import takes ~1 s: kept out of the figures)
    import_s = time.perf_counter() - t
    v, f = bench_mesh(faces)
    out: dict = {"faces": int(len(f)), "vertices": int(len(v)), "import_s": import_s}
    with tempfile.TemporaryDirectory(prefix="neucomp-prt-bench-") as tmp:
        stats: dict = {}
        precompute(v, f, cache_dir=tmp, stats=stats)
        out.update({k: val for k, val in stats.items() if k not in ("cache_hit", "total_s")})
        out["cold_s"] = stats["total_s"]
        hit: dict = {}
        precompute(v, f, cache_dir=tmp, stats=hit)
        out["hit_s"] = hit["total_s"]
    rays = out["vertex_rays"] + out["floor_rays"]
    out["mrays_per_s"] = rays / (out["transfer_s"] + out["shadow_s"]) / 1e6
    return out

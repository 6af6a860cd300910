"""Generate the bundled objects in ``resources/objects/``.

Run once (again only to change them) with ``python tools/build_objects.py``.
Each object is written as a binary PLY in the object frame (millimetres, Z
up, centred in x and y, lowest point at z = 0) with per-vertex 8-bit sRGB
colours encoding its linear albedo.  Provenance is in
``resources/objects/README.md``.

* ``teapot.ply``: Newell's teapot (:mod:`tools.teapot`), 8x8 segments per
  patch, 200 mm from spout to handle, porcelain white.
* ``mug.ply``: a revolved body with a wall thickness (outer wall, rounded rim,
  inner wall, thick bottom) and a torus-section handle whose capped ends sink
  into the wall; 100 mm tall, red outside, cream inside.  Body and handle are
  each closed surfaces; they intersect rather than being joined.
* ``sphere.ply``: icosphere (4 subdivisions), radius 60 mm, grey 0.5.
* ``star.ply``: the paper's Eq. 17 object (:mod:`renderer.star_shape`) for
  seed :data:`STAR_SEED`, scaled to 150 mm, saturated blue.
"""
from __future__ import annotations

import sys
from pathlib import Path as _Path

ROOT = _Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # run as a script from the checkout
    sys.path.insert(0, str(ROOT))

import math
from pathlib import Path

import numpy as np
import trimesh

from renderer.atomic import atomic_path
from renderer.colour import linear_to_srgb
from renderer.objects import normalise_vertices
from renderer.star_shape import star_shape_mesh
from tools.teapot import teapot_mesh

OBJECTS_DIR = Path(__file__).resolve().parent.parent / "resources" / "objects"

#: Seed of the bundled star shape (numpy default_rng).  Among seeds 0-99 it
#: keeps the largest share (66%) of directions unclamped.
STAR_SEED = 98

#: Linear albedo of each bundled object (RGB).
TEAPOT_ALBEDO = (0.82, 0.80, 0.74)
MUG_ALBEDO = (0.55, 0.04, 0.03)
MUG_INSIDE_ALBEDO = (0.80, 0.75, 0.62)
SPHERE_ALBEDO = (0.5, 0.5, 0.5)
STAR_ALBEDO = (0.03, 0.22, 0.80)

# Mug dimensions, mm.
MUG_RADIUS = 40.0
MUG_HEIGHT = 100.0
MUG_WALL = 5.0
MUG_BOTTOM = 8.0
MUG_SEGMENTS = 64


def linear_to_srgb8(albedo) -> np.ndarray:
    """Encode linear values in [0, 1] as 8-bit sRGB (IEC 61966-2-1), uint8."""
    return np.round(np.clip(linear_to_srgb(np.clip(albedo, 0.0, 1.0)), 0.0, 1.0) * 255.0).astype(np.uint8)


def _polyline(points, step: float) -> list[tuple[float, float]]:
    """Resample a polyline so no segment is longer than ``step``."""
    out = [points[0]]
    for p, q in zip(points[:-1], points[1:]):
        n = max(1, math.ceil(math.dist(p, q) / step))
        out += [(p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n) for k in range(1, n + 1)]
    return out


def _arc(centre, radius, a0_deg, a1_deg, step: float) -> list[tuple[float, float]]:
    n = max(2, math.ceil(abs(math.radians(a1_deg - a0_deg)) * radius / step))
    return [(centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a))
            for a in np.radians(np.linspace(a0_deg, a1_deg, n + 1))]


def revolve(profile, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Surface of revolution of a profile about the Z axis.

    Parameters
    ----------
    profile : sequence of (r, z)
        Millimetres; a point with r = 0 becomes a single pole vertex (use it
        only at the ends).  Walking the profile with the solid on the left
        makes the faces' fronts point out of the solid.
    segments : int
        Number of steps around the axis.

    Returns
    -------
    vertices (N, 3) float64, faces (F, 3) int64.
    """
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    verts, rings = [], []
    for r, z in profile:
        if r == 0.0:
            rings.append([len(verts)] * segments)
            verts.append((0.0, 0.0, z))
        else:
            rings.append(list(range(len(verts), len(verts) + segments)))
            verts += [(r * math.cos(p), r * math.sin(p), z) for p in phi]
    faces = []
    for a, b in zip(rings[:-1], rings[1:]):
        for k in range(segments):
            k1 = (k + 1) % segments
            # edge along the profile x edge around the axis points outwards
            for tri in ((a[k], b[k1], b[k]), (a[k], a[k1], b[k1])):
                if len(set(tri)) == 3:
                    faces.append(tri)
    return np.array(verts), np.array(faces, dtype=np.int64)


def _orient_outwards(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip a closed surface's faces if its signed volume is negative."""
    if trimesh.Trimesh(verts, faces, process=False).volume < 0:
        return faces[:, ::-1].copy()
    return faces


def mug_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bundled mug: vertices (N, 3) mm, faces (F, 3), linear albedo (N, 3)."""
    R, H, t, b = MUG_RADIUS, MUG_HEIGHT, MUG_WALL, MUG_BOTTOM
    step = 5.0
    outside = _polyline([(0.0, 0.0), (R - 3.0, 0.0)], step)
    outside += _arc((R - 3.0, 3.0), 3.0, -90.0, 0.0, 1.5)[1:]
    outside += _polyline([(R, 3.0), (R, H - t / 2)], step)[1:]
    outside += _arc((R - t / 2, H - t / 2), t / 2, 0.0, 90.0, 1.0)[1:]
    inside = _arc((R - t / 2, H - t / 2), t / 2, 90.0, 180.0, 1.0)[1:]
    inside += _polyline([(R - t, H - t / 2), (R - t, b + 4.0)], step)[1:]
    inside += _arc((R - t - 4.0, b + 4.0), 4.0, 0.0, -90.0, 1.5)[1:]
    inside += _polyline([(R - t - 4.0, b), (0.0, b)], step)[1:]
    # r = 0 exactly at the two poles (the resampling leaves rounding there)
    profile = [(0.0 if abs(r) < 1e-9 else r, z) for r, z in outside + inside]
    body_v, body_f = revolve(profile, MUG_SEGMENTS)
    body_f = _orient_outwards(body_v, body_f)
    # vertices of the inner profile part are the ones after the outer part
    n_outer = 1 + (len(outside) - 1) * MUG_SEGMENTS
    body_c = np.empty((len(body_v), 3))
    body_c[:n_outer] = MUG_ALBEDO
    body_c[n_outer:] = MUG_INSIDE_ALBEDO

    handle_v, handle_f = _handle_mesh()
    handle_c = np.broadcast_to(MUG_ALBEDO, handle_v.shape)
    verts = np.concatenate([body_v, handle_v])
    faces = np.concatenate([body_f, handle_f + len(body_v)])
    return verts, faces, np.concatenate([body_c, handle_c])


def _handle_mesh(major: float = 26.0, minor: float = 5.0, along: int = 40,
                 around: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A capped section of a torus in the x-z plane at the mug's +X side; its
    end discs are centred mid-wall so they are hidden inside it."""
    cx, cz = MUG_RADIUS + 10.0, 55.0
    end_x = MUG_RADIUS - MUG_WALL / 2
    alpha_max = math.acos((end_x - cx) / major)
    alpha = np.linspace(-alpha_max, alpha_max, along + 1)
    beta = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    radial = np.stack([np.cos(alpha), np.zeros_like(alpha), np.sin(alpha)], axis=1)
    centre = np.array([cx, 0.0, cz]) + major * radial
    ring = (minor * (np.cos(beta)[None, :, None] * radial[:, None, :]
                     + np.sin(beta)[None, :, None] * np.array([0.0, 1.0, 0.0])))
    verts = (centre[:, None, :] + ring).reshape(-1, 3)
    faces = []
    for i in range(along):
        for k in range(around):
            k1 = (k + 1) % around
            a, b, c, d = i * around + k, i * around + k1, (i + 1) * around + k1, (i + 1) * around + k
            faces += [(a, b, c), (a, c, d)]
    start, end = len(verts), len(verts) + 1
    verts = np.concatenate([verts, centre[:1], centre[-1:]])
    last = along * around
    for k in range(around):
        k1 = (k + 1) % around
        faces.append((start, k1, k))
        faces.append((end, last + k, last + k1))
    faces = np.array(faces, dtype=np.int64)
    return verts, _orient_outwards(verts, faces)


def sphere_mesh(radius: float = 60.0, subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere of ``radius`` mm: vertices (N, 3), faces (F, 3)."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)


def star_mesh(size_mm: float = 150.0) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 17 object for :data:`STAR_SEED`, largest extent ``size_mm``.

    The clamped directions of Eq. 17 all sit at the centre; for storage they
    are merged into one vertex and the triangles that collapsed to a line or
    a point are dropped, which leaves the surface itself unchanged.
    """
    v, f = star_shape_mesh(np.random.default_rng(STAR_SEED), subdivisions=4, size_mm=size_mm)
    m = trimesh.Trimesh(v, f, process=True)
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def write_ply(path, vertices, faces, albedo) -> None:
    """Binary PLY with uint8 sRGB vertex colours, written atomically.

    Vertices are normalised into the object frame first.
    """
    verts = normalise_vertices(vertices)
    colours = linear_to_srgb8(np.broadcast_to(albedo, verts.shape))
    rgba = np.concatenate([colours, np.full((len(verts), 1), 255, np.uint8)], axis=1)
    mesh = trimesh.Trimesh(verts, faces, vertex_colors=rgba, process=False)
    data = mesh.export(file_type="ply", encoding="binary")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def build(out_dir=OBJECTS_DIR) -> list[Path]:
    """Write all bundled objects to ``out_dir``; returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    tv, tf = teapot_mesh(segments=8, size_mm=200.0)
    items = {
        "teapot.ply": (tv, tf, TEAPOT_ALBEDO),
        "mug.ply": mug_mesh(),
        "sphere.ply": (*sphere_mesh(), SPHERE_ALBEDO),
        "star.ply": (*star_mesh(), STAR_ALBEDO),
    }
    for name, (v, f, c) in items.items():
        path = out_dir / name
        write_ply(path, v, f, c)
        written.append(path)
    return written


def main() -> None:
    for path in build():
        print(f"wrote {path} ({path.stat().st_size // 1024} KiB)")


if __name__ == "__main__":
    main()

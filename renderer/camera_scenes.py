"""Line-rich synthetic photos with known cameras, for the camera estimate's
tests and benchmark (:mod:`benchmarks.camera`).

A small ray caster in numpy: every pixel's ray (from
:meth:`renderer.camera.PhotoCamera.pixel_rays`, so the truth is the camera
module's own geometry) meets axis-aligned boxes in the world frame of SPEC
section 1 (millimetres, Z up).  *Indoor*: the camera stands inside a room
whose floor, walls and ceiling are tiled, with a few boxes (furniture).
*Outdoor*: a paved ground plane, box buildings with window grids, a sky.
Faces are shaded by a fixed sun direction so that edges show; 2 x 2
supersampling smooths the edges of photos up to 1024 pixels.
"""
from __future__ import annotations

import math

import numpy as np

from .camera import PhotoCamera

_SUN = np.array([0.35, -0.55, 0.76])
_SUN = _SUN / np.linalg.norm(_SUN)


def _box_hit(origin, d, lo, hi, inside: bool):
    """Distance along unit rays ``d`` (N, 3) from ``origin`` (3,) to a box, and the axis hit.

    ``inside``: the rays start inside and leave the box (a room).
    Returns (t (N,), axis (N,) int, sign (N,) +-1 of the face normal pointing at the camera).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / d
        t2 = (hi - origin) / d
    tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
    if inside:
        t = np.nanmin(np.where(np.isnan(tmax), np.inf, tmax), axis=1)
        axis = np.nanargmin(np.where(np.isnan(tmax), np.inf, tmax), axis=1)
        sign = -np.sign(d[np.arange(len(d)), axis])
        return t, axis, sign
    tn = np.nanmax(np.where(np.isnan(tmin), -np.inf, tmin), axis=1)
    tf = np.nanmin(np.where(np.isnan(tmax), np.inf, tmax), axis=1)
    axis = np.nanargmax(np.where(np.isnan(tmin), -np.inf, tmin), axis=1)
    hit = (tn <= tf) & (tn > 1e-6)
    sign = -np.sign(d[np.arange(len(d)), axis])
    return np.where(hit, tn, np.inf), axis, sign


def _tiles(u, v, size, grout=0.06):
    """1 on a tile, 0.35 in the grout between tiles of ``size`` mm."""
    fu, fv = np.mod(u / size, 1.0), np.mod(v / size, 1.0)
    line = (fu < grout) | (fv < grout)
    return np.where(line, 0.35, 1.0)


def scene_boxes(kind: str, camera: PhotoCamera, seed: int) -> dict:
    """A random scene around ``camera``: ``{"room": (lo, hi) or None, "boxes": [(lo, hi, rgb, tile)]}``."""
    rng = np.random.default_rng(seed)
    eye = camera.position()
    boxes = []
    if kind == "indoor":
        lo = np.array([eye[0] - rng.uniform(2500, 5000), eye[1] - rng.uniform(800, 2000), 0.0])
        hi = np.array([eye[0] + rng.uniform(2500, 5000), eye[1] + rng.uniform(4000, 9000),
                       max(eye[2] + rng.uniform(400, 1500), 2600.0)])
        for _ in range(rng.integers(2, 5)):
            cx = rng.uniform(lo[0] + 600, hi[0] - 600)
            cy = rng.uniform(eye[1] + 1200, hi[1] - 400)
            sx, sy, sz = rng.uniform(300, 1200), rng.uniform(300, 900), rng.uniform(400, 1800)
            boxes.append((np.array([cx - sx, cy - sy, 0.0]), np.array([cx + sx, cy + sy, sz]),
                          rng.uniform(0.2, 0.9, 3), rng.uniform(150, 400)))
        return {"room": (lo, hi), "boxes": boxes, "tile": rng.uniform(300, 700)}
    for _ in range(rng.integers(4, 9)):
        cx = eye[0] + rng.uniform(-25000, 25000)
        cy = eye[1] + rng.uniform(6000, 40000)
        sx, sy, sz = rng.uniform(2000, 6000), rng.uniform(2000, 6000), rng.uniform(6000, 30000)
        boxes.append((np.array([cx - sx, cy - sy, 0.0]), np.array([cx + sx, cy + sy, sz]),
                      rng.uniform(0.3, 0.9, 3), rng.uniform(1500, 3500)))
    return {"room": None, "boxes": boxes, "tile": rng.uniform(400, 1200)}


def _shade(points, axis, sign, rgb, tile):
    """Colour of hit points on faces with normal ``sign`` along ``axis``."""
    normal = np.zeros(points.shape)
    normal[np.arange(len(points)), axis] = sign
    light = 0.35 + 0.65 * np.clip(normal @ _SUN, 0.0, 1.0)
    u = np.where(axis == 0, points[:, 1], points[:, 0])
    v = np.where(axis == 2, points[:, 1], points[:, 2])
    return (light * _tiles(u, v, tile))[:, None] * rgb[None, :]


def render_scene(kind: str, camera: PhotoCamera, width: int, height: int, seed: int = 0,
                 yaw_deg: float = 0.0) -> np.ndarray:
    """Render an indoor or outdoor scene through ``camera``.

    Parameters
    ----------
    kind : ``"indoor"`` or ``"outdoor"``.
    camera : the known camera (its pose, FOV and roll).
    width, height : image size in pixels.
    seed : picks the scene (:func:`scene_boxes`).
    yaw_deg : the scene is turned by this about the vertical through the
        camera (0: its walls face the camera squarely); pitch and roll, the
        truth, do not change.

    Returns
    -------
    (height, width, 3) float32, linear light.
    """
    scene = scene_boxes(kind, camera, seed)
    ss = 2 if max(width, height) <= 1024 else 1
    W, H = width * ss, height * ss
    eye = camera.position()
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    # rays turned about the vertical through the eye: the scene turns the other way
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = np.empty((H, W, 3), np.float32)
    cols = (np.arange(W) + 0.5) / ss
    step = max(1, 400_000 // W)
    for r0 in range(0, H, step):
        rows = (np.arange(r0, min(H, r0 + step)) + 0.5) / ss
        px = np.stack(np.meshgrid(cols, rows), axis=-1).reshape(-1, 2)
        d = camera.pixel_rays(px, width, height) @ turn.T
        n = len(d)
        best = np.full(n, np.inf)
        colour = np.zeros((n, 3))
        if scene["room"] is not None:
            lo, hi = scene["room"]
            t, axis, sign = _box_hit(eye, d, lo, hi, inside=True)
            p = eye + t[:, None] * d
            base = np.where((axis == 2)[:, None] & (sign > 0)[:, None], [0.7, 0.6, 0.5], [0.8, 0.8, 0.75])
            colour = _shade(p, axis, sign, np.ones(3), scene["tile"]) * base
            best = t
        else:
            sky = np.clip(d[:, 2], 0.0, 1.0)[:, None] * np.array([0.2, 0.3, 0.5]) + np.array([0.5, 0.6, 0.8])
            colour = sky
            down = d[:, 2] < -1e-9
            t = np.where(down, -eye[2] / np.where(down, d[:, 2], -1.0), np.inf)
            p = eye + np.where(np.isfinite(t), t, 0.0)[:, None] * d
            g = _shade(p, np.full(n, 2), np.ones(n), np.array([0.55, 0.52, 0.5]), scene["tile"])
            colour = np.where(np.isfinite(t)[:, None], g, colour)
            best = t
        for lo, hi, rgb, tile in scene["boxes"]:
            t, axis, sign = _box_hit(eye, d, lo, hi, inside=False)
            closer = t < best
            if closer.any():
                p = eye + t[closer, None] * d[closer]
                colour[closer] = _shade(p, axis[closer], sign[closer], rgb, tile)
                best = np.where(closer, t, best)
        out[r0:r0 + len(rows)] = colour.reshape(len(rows), W, 3)
    if ss > 1:
        out = out.reshape(height, ss, width, ss, 3).mean(axis=(1, 3))
    return np.ascontiguousarray(out, dtype=np.float32)


def random_camera(rng: np.random.Generator) -> PhotoCamera:
    """A camera of the benchmark's range: FOV 35-75, pitch 5-45, roll +-10 degrees, height 1-2 m."""
    return PhotoCamera(fov_y_deg=float(rng.uniform(35, 75)), height_mm=float(rng.uniform(1000, 2000)),
                       pitch_deg=float(rng.uniform(5, 45)), roll_deg=float(rng.uniform(-10, 10)))


def aspect_size(long_side: int, rng: np.random.Generator) -> tuple[int, int]:
    """(width, height) of a landscape 4:3 or 3:2 photo, or a portrait 3:4 one."""
    ratio = [(4, 3), (3, 2), (3, 4)][int(rng.integers(0, 3))]
    if ratio[0] >= ratio[1]:
        return long_side, int(round(long_side * ratio[1] / ratio[0]))
    return int(round(long_side * ratio[0] / ratio[1])), long_side


__all__ = ["render_scene", "scene_boxes", "random_camera", "aspect_size"]

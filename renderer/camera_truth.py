"""Ground truth for the camera benchmark (:mod:`benchmarks.camera`): crops of
panoramas at the sharpness their source supports, and how many of a photo's
line segments the **true** camera explains ("line-rich", independent of the
estimator of :mod:`renderer.vanishing`).

Frames and units are :mod:`renderer.vanishing`'s: pixels ``(col, row)`` with
centres at ``+0.5``, the principal point at the image centre, world Z up,
the camera at yaw 0 looking along world +Y; angles in degrees at this
module's interface.
"""
from __future__ import annotations

import math

import numpy as np

from .camera import PhotoCamera

#: a segment supports a direction when its angle to the line from its
#: midpoint to the direction's vanishing point is below this, degrees
SUPPORT_DEG = 1.5
#: a photo is line-rich when at least this many segments support the true
#: vertical direction and at least this many one true horizontal direction
LINE_RICH_MIN = 12
#: horizontal directions scanned (azimuth step, degrees, over 0-180)
AZIMUTH_STEP_DEG = 0.25
#: a segment counts for a horizontal direction only when it does not also
#: fit the directions this far away in azimuth (degrees): segments along the
#: horizon pass through every horizontal vanishing point and say nothing
AZIMUTH_EXCLUSIVE_DEG = 10.0


def _vps(camera: PhotoCamera, dirs_world: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    from .vanishing import project_direction, world_to_camera
    w, h = size
    f = 0.5 * h / math.tan(math.radians(camera.fov_y_deg) / 2.0)
    rot = world_to_camera(math.radians(camera.pitch_deg), math.radians(camera.roll_deg))
    return project_direction(np.asarray(dirs_world, dtype=np.float64) @ rot.T, f, 0.5 * w, 0.5 * h)


def true_line_support(seg: np.ndarray, camera: PhotoCamera, size: tuple[int, int]) -> dict:
    """How many segments point at the true camera's vanishing points.

    Parameters
    ----------
    seg : (N, 4) float64
        Segments ``[col1, row1, col2, row2]`` in pixels of the photo.
    camera : PhotoCamera
        The photo's true camera (FOV, pitch, roll; the scene's yaw unknown:
        every horizontal azimuth is scanned).
    size : (width, height) in pixels.

    Returns
    -------
    dict with ``vertical`` (int: segments within :data:`SUPPORT_DEG` of the
    vertical vanishing point), ``horizontal`` (int: the most segments that
    one horizontal direction gets, counting only those that fit it and not
    the directions :data:`AZIMUTH_EXCLUSIVE_DEG` away), ``azimuth_deg``
    (float: that direction's azimuth in the camera's yaw-0 frame) and
    ``line_rich`` (bool: both counts at least :data:`LINE_RICH_MIN`).
    """
    from .vanishing import segment_residuals
    seg = np.asarray(seg, dtype=np.float64).reshape(-1, 4)
    lim = math.sin(math.radians(SUPPORT_DEG))
    out = {"vertical": 0, "horizontal": 0, "azimuth_deg": math.nan, "line_rich": False}
    if not len(seg):
        return out
    vert = segment_residuals(seg, _vps(camera, [[0.0, 0.0, 1.0]], size))[:, 0] < lim
    az = np.arange(0.0, 180.0, AZIMUTH_STEP_DEG)
    a = np.radians(az)
    fits = segment_residuals(seg, _vps(camera, np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]),
                                       size)) < lim                      # (N, A)
    shift = int(round(AZIMUTH_EXCLUSIVE_DEG / AZIMUTH_STEP_DEG))
    # directions repeat every 180 degrees: rolling wraps correctly
    exclusive = fits & ~np.roll(fits, shift, axis=1) & ~np.roll(fits, -shift, axis=1) & ~vert[:, None]
    counts = exclusive.sum(axis=0)
    k = int(np.argmax(counts))
    out.update(vertical=int(vert.sum()), horizontal=int(counts[k]), azimuth_deg=float(az[k]))
    out["line_rich"] = out["vertical"] >= LINE_RICH_MIN and out["horizontal"] >= LINE_RICH_MIN
    return out


def native_crop_size(fov_y_deg: float, source_width: int, *, aspect: float = 4.0 / 3.0,
                     min_long: int = 256, max_long: int = 640) -> tuple[int, int]:
    """(width, height) in pixels of a crop as sharp as its panorama allows.

    The crop's pixel density at its centre, ``height / (2 tan(fov_y / 2))``
    pixels per radian, is set to the source's, ``source_width / 2 pi``
    (an equirect panorama ``source_width`` wide; a cube map of ``n`` pixels a
    face counts as ``4 n``), then the long side is clamped to
    ``[min_long, max_long]`` (below ``min_long`` the crop is upsampled: the
    target's photos are at least 256 px).
    """
    density = source_width / (2.0 * math.pi)
    h = 2.0 * math.tan(math.radians(fov_y_deg) / 2.0) * density
    long_side = int(np.clip(round(h * aspect), min_long, max_long))
    return long_side, int(round(long_side / aspect))


def sharp_crop(pano: np.ndarray, camera: PhotoCamera, yaw_deg: float, size: tuple[int, int]) -> np.ndarray:
    """A pinhole crop of ``pano`` with the camera's FOV, pitch and roll.

    Parameters
    ----------
    pano : (H, 2H, 3) float32 equirect panorama, linear light (any resolution).
    camera : PhotoCamera (FOV, pitch, roll used), degrees.
    yaw_deg : azimuth of the view in the panorama frame, degrees.
    size : (width, height) of the crop in pixels.

    Returns
    -------
    (height, width, 3) float32.  A panorama sharper than the crop needs is
    first area-filtered down to the crop's density (no aliasing).
    """
    import cv2
    from .panorama import crop_perspective
    w, h = size
    density = h / (2.0 * math.tan(math.radians(camera.fov_y_deg) / 2.0))
    need = int(2 ** math.ceil(math.log2(max(2.0 * math.pi * density, 64.0))))
    if pano.shape[1] > need:
        pano = cv2.resize(pano, (need, need // 2), interpolation=cv2.INTER_AREA)
    return crop_perspective(pano, yaw_deg=yaw_deg, pitch_deg=camera.pitch_deg, fov_y_deg=camera.fov_y_deg,
                            width=w, height=h, roll_deg=camera.roll_deg)


__all__ = ["true_line_support", "native_crop_size", "sharp_crop", "LINE_RICH_MIN", "SUPPORT_DEG"]

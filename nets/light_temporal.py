"""Temporally stable lighting over a shot: per-frame estimates smoothed in SH space.

The lighting estimate (:mod:`nets.light_prior`) of each frame of a shot is
made from that frame alone, so it moves from frame to frame more than the
light does: cells of the sky grid come into and leave the view, grain and
compression change the binned radiance, and the prior fills the unseen sky
a little differently each time.  The lighting itself, in a shot of a static
scene, only turns as the camera pans: each frame's estimate lives in that
frame's world frame (SPEC §1: +Y away from the camera), and a pan of the
camera by ``α`` about +Z turns the lighting in it by ``−α``.

:func:`stabilise` therefore

1. finds the camera's pan between consecutive frames from the images
   (:func:`pan_step`: the frames resampled onto world azimuth × elevation,
   where a pan is a shift along the azimuth, found by phase correlation),
2. turns every frame's estimate into the first frame's world frame (about +Z
   by the accumulated pan), where the lighting of a static scene is one
   lighting,
3. smooths there with a Gaussian over frames (``sigma`` frames; normalised
   over the frames that exist, so the ends of a shot are not darkened), and
4. turns each smoothed lighting back into its frame's world frame.

Everything is linear in the coefficients with non-negative weights and
rotations, so a mix of lightings with non-negative irradiance keeps a
non-negative irradiance (the SH Lighting node's window is not undone).
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

from renderer.sh import RGB_TO_LUMA, rotate_about_z

__all__ = ["pan_step", "PanTracker", "stabilise", "DEFAULT_SIGMA", "THUMB_WIDTH"]

#: Default Gaussian width of the smoothing, in frames (a third of a second at 24 fps).
DEFAULT_SIGMA = 8.0
#: Width the frames are reduced to before their pan is measured.
THUMB_WIDTH = 256
#: Below this phase-correlation response the measured shift is not trusted (no pan assumed).
MIN_RESPONSE = 0.05


def thumbnail(image: np.ndarray, width: int = THUMB_WIDTH) -> np.ndarray:
    """The log grey levels of a linear RGB frame (H, W, 3), ``width`` wide: (h, width) float32."""
    import cv2
    img = np.asarray(image, np.float32)
    grey = img[..., :3] @ RGB_TO_LUMA.astype(np.float32) if img.ndim == 3 else img
    h, w = grey.shape
    scale = min(1.0, width / float(w))
    if scale < 1.0:
        grey = cv2.resize(grey, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    return np.log(np.maximum(grey, 0.0) + 1e-3).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _cylinder_maps(height: int, width: int, fov_y_deg: float, pitch_deg: float):
    """cv2.remap maps from a frame (height × width, pinhole, pitched down) to a grid of
    world azimuth × elevation about +Z, and the grid's degrees per column."""
    f = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2.0)
    half_w = math.degrees(math.atan(0.5 * width / f)) * 0.8
    half_h = 0.5 * fov_y_deg * 0.8
    cols, rows = width, height
    az = np.radians(np.linspace(-half_w, half_w, cols))
    el = np.radians(-pitch_deg + np.linspace(half_h, -half_h, rows))
    a, e = np.meshgrid(az, el)
    d = np.stack([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)], -1)   # +Y ahead, +X right
    t = math.radians(pitch_deg)
    right, up, ahead = np.array([1.0, 0, 0]), np.array([0, math.sin(t), math.cos(t)]), \
        np.array([0, math.cos(t), -math.sin(t)])
    z = np.maximum(d @ ahead, 1e-6)
    map_x = (0.5 * width - 0.5 + f * (d @ right) / z).astype(np.float32)
    map_y = (0.5 * height - 0.5 - f * (d @ up) / z).astype(np.float32)
    return map_x, map_y, 2.0 * half_w / (cols - 1)


def pan_step(previous: np.ndarray, current: np.ndarray, *, fov_y_deg: float, pitch_deg: float) -> float:
    """The camera's pan (degrees about +Z, positive: turned left) from one frame to the next.

    Both frames are resampled onto a grid of world azimuth × elevation about the
    vertical (the camera's field of view and pitch known), where a pan is a plain
    shift along the azimuth; the shift is found by phase correlation.

    Parameters
    ----------
    previous, current : (h, w) float32
        :func:`thumbnail` of the two frames (the same size).
    fov_y_deg : float
        Vertical field of view of the frames.
    pitch_deg : float
        The camera's pitch (positive: looking down).

    Returns
    -------
    float
        The shift of ``current`` against ``previous`` in degrees of azimuth
        (content moving right: the camera turned left); 0 when the frames differ
        in size or the correlation is too weak to trust.
    """
    import cv2
    a, b = np.asarray(previous, np.float32), np.asarray(current, np.float32)
    if a.shape != b.shape or a.ndim != 2 or min(a.shape) < 8:
        return 0.0
    map_x, map_y, deg_per_col = _cylinder_maps(a.shape[0], a.shape[1], round(float(fov_y_deg), 4),
                                               round(float(pitch_deg), 4))
    wa = cv2.remap(a, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    wb = cv2.remap(b, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    window = cv2.createHanningWindow((wa.shape[1], wa.shape[0]), cv2.CV_32F)
    (dx, _dy), response = cv2.phaseCorrelate(wa - wa.mean(), wb - wb.mean(), window)
    if not np.isfinite(dx) or response < MIN_RESPONSE:
        return 0.0
    return float(dx) * deg_per_col


class PanTracker:
    """The camera's yaw over a shot, frame by frame (degrees, the first frame at 0).

    Each frame is measured against an anchor frame rather than only against the
    one before it, so that slow pans (a fraction of a pixel a frame) do not
    add up sub-pixel errors: the anchor moves on when the shift from it passes
    ``reanchor`` of the frame's width.
    """

    def __init__(self, reanchor: float = 0.08) -> None:
        self.reanchor = reanchor
        self.anchor: np.ndarray | None = None
        self.anchor_yaw = 0.0
        self.yaw = 0.0

    def add(self, thumb: np.ndarray, *, fov_y_deg: float, pitch_deg: float) -> float:
        """The yaw of the frame whose :func:`thumbnail` is ``thumb``."""
        if self.anchor is None or self.anchor.shape != thumb.shape:
            self.anchor, self.anchor_yaw = thumb, self.yaw
            return self.yaw
        self.yaw = self.anchor_yaw + pan_step(self.anchor, thumb, fov_y_deg=fov_y_deg, pitch_deg=pitch_deg)
        f = 0.5 * thumb.shape[0] / math.tan(math.radians(fov_y_deg) / 2.0)
        width_deg = 2.0 * math.degrees(math.atan(0.5 * thumb.shape[1] / f))
        if abs(self.yaw - self.anchor_yaw) > self.reanchor * width_deg:
            self.anchor, self.anchor_yaw = thumb, self.yaw
        return self.yaw


def stabilise(sh: Sequence[np.ndarray], sh_rgb: Sequence[np.ndarray], pan_deg: Sequence[float],
              sigma: float = DEFAULT_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """Smooth per-frame lightings over a shot (module docstring).

    Parameters
    ----------
    sh : sequence of (9,) float
        Each frame's monochrome lighting, in its own world frame, in shot order.
    sh_rgb : sequence of (9, 3) float
        The same frames' RGB lighting.
    pan_deg : sequence of float
        The camera's yaw per frame (degrees about +Z, positive left; any
        origin), e.g. the running sum of :func:`pan_step`.
    sigma : float
        Gaussian width in frames; ``inf`` gives one lighting for the whole
        shot (in its common frame), 0 leaves the estimates as they are.

    Returns
    -------
    (n, 9) float64, (n, 9, 3) float64
        The smoothed lightings, each in its own frame's world frame.
    """
    c = np.asarray(sh, np.float64).reshape(-1, 9)
    rgb = np.asarray(sh_rgb, np.float64).reshape(-1, 9, 3)
    yaw = np.asarray(pan_deg, np.float64).reshape(-1)
    n = c.shape[0]
    if rgb.shape[0] != n or yaw.size != n:
        raise ValueError(f"stabilise: {n} lightings, {rgb.shape[0]} RGB lightings and {yaw.size} yaws")
    if n == 0 or sigma <= 0:
        return c.copy(), rgb.copy()
    # the estimate of frame k, turned into frame 0's world: undo the pan since frame 0
    common = np.stack([rotate_about_z(c[k], yaw[k] - yaw[0]) for k in range(n)])
    common_rgb = np.stack([rotate_about_z(rgb[k], yaw[k] - yaw[0]) for k in range(n)])
    k = np.arange(n, dtype=np.float64)
    if math.isinf(sigma):
        weights = np.ones((n, n))
    else:
        weights = np.exp(-0.5 * ((k[:, None] - k[None, :]) / float(sigma)) ** 2)
    weights /= weights.sum(axis=1, keepdims=True)
    smooth = weights @ common
    smooth_rgb = np.einsum("ij,jab->iab", weights, common_rgb)
    out = np.stack([rotate_about_z(smooth[i], -(yaw[i] - yaw[0])) for i in range(n)])
    out_rgb = np.stack([rotate_about_z(smooth_rgb[i], -(yaw[i] - yaw[0])) for i in range(n)])
    return out, out_rgb

"""Equirectangular panoramas: perspective crops and the lighting of a crop.

Panorama convention (Blender's, shared with :mod:`renderer.sh`): row 0 is the
top (+Z); column ``u = (col + 0.5) / W`` maps to azimuth
``φ = (0.5 − u)·2π`` and row to elevation ``e = (0.5 − (row + 0.5) / H)·π``,
direction ``(cos φ cos e, sin φ cos e, sin e)``.  The image centre looks along
+X and azimuth grows towards +Y, i.e. to the *left* in the panorama image.

A crop is the pinhole view from the panorama's centre.  Its *yaw* is the
azimuth φ of its viewing direction in the panorama frame, in degrees (yaw 0 is
the centre column, +X; yaw 90 looks along +Y, a quarter of the width left of
the centre).  The photo of SPEC §1 has its camera looking horizontally along
world +Y, so the photo's world frame is the panorama frame turned about Z by
``90° − yaw`` (:func:`photo_frame_rotation`).
"""
from __future__ import annotations

import numpy as np

from .camera import look_at_pose
from .errors import InputError
from .sh import WindowInfo, luminance, project_equirect, rotate_sh, window_lighting

__all__ = [
    "camera_rotation",
    "camera_rays",
    "direction_to_equirect",
    "sample_equirect",
    "crop_perspective",
    "photo_frame_rotation",
    "panorama_coefficients",
    "crop_coefficients",
    "crop_lighting_unwindowed",
    "crop_lighting",
]


def camera_rotation(*, yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation of a camera looking at azimuth ``yaw``.

    Parameters
    ----------
    yaw_deg : float
        Azimuth of the viewing direction in degrees, counter-clockwise about
        +Z from +X (the frame's azimuth φ).
    pitch_deg : float
        Angle of the viewing direction below the horizontal, degrees, in
        (−90, 90) (positive looks down).
    roll_deg : float
        Roll about the viewing axis, degrees, as :func:`renderer.camera.look_at_pose`:
        positive turns the camera clockwise as the photographer sees it, so the
        horizon turns counter-clockwise in the image.

    Returns
    -------
    (3, 3) float64 array whose columns are the camera's +X (right), +Y (up)
    and +Z (backwards) axes in the world frame (OpenGL camera: it looks down
    −Z).
    """
    if not -90.0 < pitch_deg < 90.0:
        raise InputError(f"crop: pitch_deg must be in (-90, 90), got {pitch_deg}")
    yaw, pitch = np.radians([yaw_deg, pitch_deg])
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    return look_at_pose(np.zeros(3), forward, roll_deg)[:3, :3]


def camera_rays(*, fov_y_deg: float, width: int, height: int, rotation: np.ndarray) -> np.ndarray:
    """Unit world directions of the rays through the pixel centres of a pinhole.

    Parameters
    ----------
    fov_y_deg : float
        Vertical field of view in degrees, square pixels.
    width, height : int
        Image size in pixels.
    rotation : (3, 3) array
        Camera-to-world rotation (:func:`camera_rotation`).

    Returns
    -------
    (height, width, 3) float64 array of unit vectors; row 0 is the top.
    """
    focal = 0.5 * height / np.tan(0.5 * np.radians(fov_y_deg))
    x = (np.arange(width) + 0.5 - 0.5 * width) / focal
    y = (0.5 * height - (np.arange(height) + 0.5)) / focal
    cam = np.empty((height, width, 3))
    cam[..., 0] = x[None, :]
    cam[..., 1] = y[:, None]
    cam[..., 2] = -1.0
    cam /= np.linalg.norm(cam, axis=-1, keepdims=True)
    return cam @ np.asarray(rotation, dtype=np.float64).T


def direction_to_equirect(dirs: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous pixel coordinates of directions in an equirect panorama.

    Parameters
    ----------
    dirs : (..., 3) array
        Unit directions in the panorama frame.
    height, width : int
        Panorama size.

    Returns
    -------
    col, row : (...) float64 arrays
        Pixel coordinates where integer values are pixel centres
        (``col = u·W − 0.5``); ``col`` lies in [−0.5, W − 0.5), ``row`` in
        [−0.5, H − 0.5].
    """
    d = np.asarray(dirs, dtype=np.float64)
    phi = np.arctan2(d[..., 1], d[..., 0])
    elev = np.arcsin(np.clip(d[..., 2], -1.0, 1.0))
    u = np.mod(0.5 - phi / (2.0 * np.pi), 1.0)
    v = 0.5 - elev / np.pi
    return u * width - 0.5, v * height - 0.5


def sample_equirect(pano: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear lookup in a panorama, wrapping around in azimuth.

    Parameters
    ----------
    pano : (H, W, C) array
        Equirect panorama.
    col, row : (...) float arrays
        Pixel coordinates, integers at pixel centres.  Columns wrap (column
        −0.5 blends the last and the first column); rows are clamped to the
        first and last row at the poles.

    Returns
    -------
    (..., C) float32 array.
    """
    h, w = pano.shape[:2]
    col = np.asarray(col, dtype=np.float64)
    row = np.clip(np.asarray(row, dtype=np.float64), 0.0, h - 1.0)
    c0 = np.floor(col)
    r0 = np.minimum(np.floor(row), h - 2) if h > 1 else np.zeros_like(row)
    fc = (col - c0)[..., None]
    fr = (row - r0)[..., None]
    c0 = c0.astype(np.int64) % w
    c1 = (c0 + 1) % w
    r0 = r0.astype(np.int64)
    r1 = np.minimum(r0 + 1, h - 1)
    p = np.asarray(pano, dtype=np.float32)
    top = p[r0, c0] * (1.0 - fc) + p[r0, c1] * fc
    bottom = p[r1, c0] * (1.0 - fc) + p[r1, c1] * fc
    return (top * (1.0 - fr) + bottom * fr).astype(np.float32)


def _check_pano(pano: np.ndarray) -> np.ndarray:
    p = np.asarray(pano)
    if p.ndim != 3 or p.shape[0] < 2 or p.shape[1] < 2:
        raise InputError(f"panorama: expected an (H, W, C) image, got shape {p.shape}")
    return p


def crop_perspective(pano: np.ndarray, *, yaw_deg: float, pitch_deg: float, fov_y_deg: float,
                     width: int, height: int, roll_deg: float = 0.0) -> np.ndarray:
    """Pinhole view from the centre of an equirect panorama.

    Parameters
    ----------
    pano : (H, W, C) float32 array
        Equirect panorama in the module's convention, linear light.
    yaw_deg : float
        Azimuth of the viewing direction in the panorama frame, degrees:
        0 looks at the centre column (+X), positive turns left towards +Y.
    pitch_deg : float
        Viewing direction below the horizontal, degrees (positive looks down).
    fov_y_deg : float
        Vertical field of view, degrees, in (0, 180).
    width, height : int
        Size of the crop in pixels (square pixels).
    roll_deg : float
        Camera roll about the viewing axis, degrees; positive turns the
        horizon counter-clockwise in the crop (:func:`camera_rotation`).

    Returns
    -------
    (height, width, C) float32 array, bilinearly sampled (wrapping in azimuth).
    """
    p = _check_pano(pano)
    if not 0.0 < fov_y_deg < 180.0:
        raise InputError(f"crop: fov_y_deg must be in (0, 180), got {fov_y_deg}")
    if width < 1 or height < 1:
        raise InputError(f"crop: size must be positive, got {width}x{height}")
    rot = camera_rotation(yaw_deg=yaw_deg, pitch_deg=pitch_deg, roll_deg=roll_deg)
    rays = camera_rays(fov_y_deg=fov_y_deg, width=int(width), height=int(height), rotation=rot)
    col, row = direction_to_equirect(rays, p.shape[0], p.shape[1])
    return sample_equirect(p, col, row)


def photo_frame_rotation(yaw_deg: float) -> np.ndarray:
    """Rotation from the panorama frame to the world frame of a crop's photo.

    Parameters
    ----------
    yaw_deg : float
        Azimuth of the crop's viewing direction in the panorama frame, degrees.

    Returns
    -------
    (3, 3) float64 rotation ``R`` about +Z by ``90° − yaw``: ``R @ d`` is the
    photo-world direction of panorama direction ``d``; the crop's horizontal
    viewing direction goes to +Y (SPEC §1: +Y points away from the camera).
    """
    a = np.radians(90.0 - yaw_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def panorama_coefficients(pano: np.ndarray) -> np.ndarray:
    """The panorama projected onto the SH basis, in the panorama's frame: the
    part of :func:`crop_lighting_unwindowed` shared by every crop of it.

    Parameters
    ----------
    pano : (H, W), (H, W, 1) or (H, W, 3) float array
        Equirect panorama, linear light, in the units the photo is in.

    Returns
    -------
    (9,) or (9, C) float64 array (one column per channel of a 3-D ``pano``).
    """
    p = np.asarray(pano)
    if p.ndim == 3 and p.shape[2] not in (1, 3):
        raise InputError(f"panorama: expected 1 or 3 channels, got {p.shape[2]}")
    return project_equirect(p)


def crop_coefficients(coeffs: np.ndarray, yaw_deg: float) -> np.ndarray:
    """:func:`panorama_coefficients` rotated into the photo's world frame of a
    crop at ``yaw_deg`` (:func:`photo_frame_rotation`) and reduced to luminance
    (Rec. 709 weights) when they have three columns: (9,) float64."""
    out = rotate_sh(coeffs, photo_frame_rotation(yaw_deg))
    if out.ndim == 2:
        out = luminance(out) if out.shape[1] == 3 else out[:, 0]
    return out


def crop_lighting_unwindowed(pano: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Monochrome SH lighting of a crop's photo, before windowing.

    The whole panorama is projected onto the SH basis, rotated into the
    photo's world frame (:func:`photo_frame_rotation`) and reduced to
    luminance (Rec. 709 weights) when it has three channels
    (:func:`crop_coefficients` of :func:`panorama_coefficients`; for many
    crops of one panorama, project it once and call those two).

    Parameters
    ----------
    pano : (H, W), (H, W, 1) or (H, W, 3) float array
        Equirect panorama, linear light, in the units the photo is in (apply
        any exposure factor to the panorama before calling).
    yaw_deg : float
        Azimuth of the crop's viewing direction in the panorama frame, degrees.

    Returns
    -------
    (9,) float64 array: SH coefficients in the photo's world frame (Z up,
    +Y away from the camera), units of the panorama's radiance.
    """
    return crop_coefficients(panorama_coefficients(pano), yaw_deg)


def crop_lighting(pano: np.ndarray, yaw_deg: float) -> tuple[np.ndarray, WindowInfo]:
    """The true lighting of a crop's photo: windowed monochrome SH.

    :func:`crop_lighting_unwindowed`, then the weakest window that makes the
    radiance non-negative (:func:`renderer.sh.window_lighting`, SPEC §1).

    Parameters
    ----------
    pano : (H, W), (H, W, 1) or (H, W, 3) float array
        Equirect panorama, linear light, in the photo's units.
    yaw_deg : float
        Azimuth of the crop's viewing direction in the panorama frame, degrees.

    Returns
    -------
    c : (9,) float64 array
        Windowed coefficients, photo world frame.
    info : WindowInfo
        The window used (``info.as_dict()`` for files).
    """
    return window_lighting(crop_lighting_unwindowed(pano, yaw_deg))

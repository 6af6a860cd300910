"""The camera of a photograph and its floor geometry (SPEC section 1).

World frame: right-handed, Z up, the floor is the plane z = 0, millimetres.
Camera frame: OpenGL (looks down -Z, +Y up, +X right); a pose is the 4x4
camera-to-world matrix, as pyrender takes it.

Pixel coordinates are continuous ``(col, row)``: pixel ``(i, j)`` covers
``[i, i+1) x [j, j+1)``, so its centre is at ``(i + 0.5, j + 0.5)``; row 0 is
the top of the image; the image centre is ``(width/2, height/2)``.

A :class:`PhotoCamera` is a pinhole with square pixels, described as a
compositor sees a photo: vertical field of view, height above the floor,
pitch (down from horizontal) and roll.  It stands at ``(0, -h/tan(pitch), h)``
and looks at the world origin, so the floor origin is where the optical axis
meets the floor and +Y points away from the camera.

Defaults are the centre of the paper's training cameras (section 3.5: camera
point uniform in (-50, 50) x (-1300, -1100) x (600, 700) looking at the
origin, vertical FOV uniform in (46, 48) degrees): FOV 47 degrees, height
650 mm, pitch atan(650 / 1200) = 28.44 degrees (rounded to 0.01 degree: the
camera then stands 1200.1 mm from the origin along -Y), roll 0.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from renderer.errors import InputError

#: Below this pitch the look-at rule would put the camera implausibly far away
#: (h / tan(pitch) grows without bound and is undefined at 0): the camera
#: keeps the position it has at this pitch and only turns about its centre.
LOOKAT_MIN_PITCH_DEG = 10.0
#: Valid pitch range is the open interval (-PITCH_LIMIT_DEG, PITCH_LIMIT_DEG).
PITCH_LIMIT_DEG = 89.0
#: Valid vertical FOV is the open interval FOV_RANGE_DEG.
FOV_RANGE_DEG = (1.0, 170.0)

_FIELDS = ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg")


def look_at_pose(eye, target=(0.0, 0.0, 0.0), roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world pose of a camera at ``eye`` looking at ``target``.

    The camera's +Y is the world +Z projected onto the image plane (no roll),
    then the camera turns by ``roll_deg`` about its optical axis: positive
    roll turns it clockwise as the photographer sees it (looking through the
    camera), so the scene, and the horizon, turn counter-clockwise in the
    image by the same angle.

    Parameters
    ----------
    eye, target : (3,) float
        World points in millimetres; the view direction must not be vertical.
    roll_deg : float
        Roll about the optical axis in degrees.

    Returns
    -------
    (4, 4) float64 camera-to-world matrix, OpenGL camera frame.
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    norm = np.linalg.norm(forward)
    if norm == 0.0:
        raise ValueError("look_at_pose: eye and target coincide")
    forward /= norm
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-12:
        raise ValueError("look_at_pose: the view direction is vertical")
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.stack([right, up, -forward], axis=1)
    # Turning the camera clockwise about its forward axis is a rotation by
    # -roll about its +Z (backward) axis.
    r = math.radians(roll_deg)
    c, s = math.cos(r), math.sin(r)
    rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = rot @ rz
    pose[:3, 3] = eye
    return pose


def _camera_position(height_mm, pitch_deg) -> np.ndarray:
    pitch = max(pitch_deg, LOOKAT_MIN_PITCH_DEG)
    distance = height_mm / math.tan(math.radians(pitch))
    return np.array([0.0, -distance, height_mm])


@functools.lru_cache(maxsize=256, typed=True)
def _camera_pose(height_mm, pitch_deg, roll_deg) -> np.ndarray:
    """:meth:`PhotoCamera.pose` of these exact values (read-only; typed: a float32 field is its own key)."""
    eye = _camera_position(height_mm, pitch_deg)
    p = math.radians(pitch_deg)
    forward = np.array([0.0, math.cos(p), -math.sin(p)])
    pose = look_at_pose(eye, eye + forward, roll_deg)
    pose.setflags(write=False)
    return pose


@dataclass(frozen=True)
class PhotoCamera:
    """Pinhole camera of a photo (SPEC section 1 "camera of a photo").

    Attributes
    ----------
    fov_y_deg : float
        Vertical field of view in degrees, in (1, 170).
    height_mm : float
        Height of the camera centre above the floor in millimetres, > 0.
    pitch_deg : float
        Angle of the optical axis below the horizontal in degrees, in
        (-89, 89); positive looks down.  For pitch >= 10 degrees
        (:data:`LOOKAT_MIN_PITCH_DEG`) the camera stands at
        ``(0, -h/tan(pitch), h)`` and looks at the origin; below that it
        stays at its 10-degree position and turns about its centre.
    roll_deg : float
        Roll about the optical axis in degrees; positive turns the horizon
        counter-clockwise in the image (see :func:`look_at_pose`).
    """

    fov_y_deg: float = 47.0
    height_mm: float = 650.0
    pitch_deg: float = 28.44
    roll_deg: float = 0.0

    # ----------------------------------------------------------------- checks
    def validate(self) -> "PhotoCamera":
        """Raise :class:`InputError` naming the first bad field; return self."""
        for name in _FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise InputError(f"camera.{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise InputError(f"camera.{name}: must be finite, got {value!r}")
        lo, hi = FOV_RANGE_DEG
        if not lo < self.fov_y_deg < hi:
            raise InputError(f"camera.fov_y_deg: {self.fov_y_deg} is outside ({lo:g}, {hi:g}) degrees")
        if not self.height_mm > 0.0:
            raise InputError(f"camera.height_mm: {self.height_mm} must be > 0 mm")
        if not -PITCH_LIMIT_DEG < self.pitch_deg < PITCH_LIMIT_DEG:
            raise InputError(
                f"camera.pitch_deg: {self.pitch_deg} is outside "
                f"({-PITCH_LIMIT_DEG:g}, {PITCH_LIMIT_DEG:g}) degrees")
        return self

    # ------------------------------------------------------------------- pose
    def position(self) -> np.ndarray:
        """Camera centre in world millimetres, (3,) float64."""
        return _camera_position(self.height_mm, self.pitch_deg)

    def pose(self) -> np.ndarray:
        """Camera-to-world matrix, (4, 4) float64, OpenGL camera frame (a new array).

        For pitch >= :data:`LOOKAT_MIN_PITCH_DEG` the optical axis passes
        through the world origin.  Remembered per height, pitch and roll: the
        viewer's gizmo and the placement's picking ask for it many times a
        mouse move (the products of :func:`look_at_pose` took 0.37 ms a call).
        """
        return _camera_pose(self.height_mm, self.pitch_deg, self.roll_deg).copy()

    # ------------------------------------------------------------- projection
    def _focal_px(self, height: int) -> float:
        return 0.5 * height / math.tan(math.radians(self.fov_y_deg) / 2.0)

    def intrinsics(self, width: int, height: int) -> tuple[float, float, float, float]:
        """Pinhole intrinsics in pixels for a ``width`` x ``height`` image.

        Returns
        -------
        (fx, fy, cx, cy) : floats
            ``fx == fy`` (square pixels, the FOV is vertical); the principal
            point is the image centre ``(width/2, height/2)`` in the pixel
            convention of this module (centres at +0.5).
        """
        _check_size(width, height)
        f = self._focal_px(height)
        return f, f, 0.5 * width, 0.5 * height

    def projection(self, width: int, height: int, znear: float = 10.0,
                   zfar: float | None = 1.0e5) -> np.ndarray:
        """OpenGL projection matrix, as pyrender's PerspectiveCamera builds it.

        Parameters
        ----------
        width, height : int
            Image size in pixels; the aspect ratio is ``width / height``.
        znear, zfar : float
            Clip distances in millimetres; ``zfar=None`` gives the infinite
            projection.

        Returns
        -------
        (4, 4) float64 matrix mapping camera-frame points to clip space.
        """
        _check_size(width, height)
        if not (znear > 0.0 and (zfar is None or zfar > znear)):
            raise InputError(f"camera.projection: need 0 < znear < zfar, got {znear}, {zfar}")
        t = math.tan(math.radians(self.fov_y_deg) / 2.0)
        a = width / height
        m = np.zeros((4, 4))
        m[0, 0] = 1.0 / (a * t)
        m[1, 1] = 1.0 / t
        m[3, 2] = -1.0
        if zfar is None:
            m[2, 2] = -1.0
            m[2, 3] = -2.0 * znear
        else:
            m[2, 2] = (zfar + znear) / (znear - zfar)
            m[2, 3] = 2.0 * zfar * znear / (znear - zfar)
        return m

    def world_to_pixel(self, points, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Project world points into the image.

        Parameters
        ----------
        points : (..., 3) float
            World points in millimetres.
        width, height : int
            Image size in pixels.

        Returns
        -------
        pixels : (..., 2) float64
            ``[col, row]``; NaN where the point is not in front of the camera.
        depth : (..., ) float64
            Distance in front of the camera along the optical axis, mm
            (<= 0 for points at or behind the camera plane).
        """
        return project_points(points, self.pose(), self.intrinsics(width, height))

    def pixel_rays(self, pixels, width: int, height: int) -> np.ndarray:
        """World directions (unit, (..., 3) float64) of the rays through ``pixels``."""
        fx, fy, cx, cy = self.intrinsics(width, height)
        px = np.asarray(pixels, dtype=np.float64)
        local = np.stack([(px[..., 0] - cx) / fx, -(px[..., 1] - cy) / fy,
                          -np.ones(px.shape[:-1])], axis=-1)
        d = local @ self.pose()[:3, :3].T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def pixel_to_floor(self, pixels, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Intersect pixel rays with the floor z = 0.

        Parameters
        ----------
        pixels : (..., 2) float
            ``[col, row]`` in pixels.

        Returns
        -------
        points : (..., 3) float64
            Floor points in world millimetres (z = 0); NaN where invalid.
        valid : (...,) bool
            False where the ray does not meet the floor in front of the camera
            (at or above the horizon).
        """
        d = self.pixel_rays(pixels, width, height)
        eye = self.position()
        valid = d[..., 2] < -1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(valid, -eye[2] / d[..., 2], np.nan)
        points = eye + t[..., None] * d
        points[..., 2] = np.where(valid, 0.0, np.nan)
        return points, valid

    # ---------------------------------------------------------------- horizon
    def _horizon_coefficients(self, width: int, height: int) -> tuple[float, float, float]:
        """Line ``a*col + b*row + c = 0`` of pixels whose rays are horizontal;
        ``a*col + b*row + c < 0`` below the horizon (rays that go down)."""
        fx, fy, cx, cy = self.intrinsics(width, height)
        n = self.pose()[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world up, camera frame
        # ray (col, row) in camera frame: ((col-cx)/fx, -(row-cy)/fy, -1); its
        # world z is n . ray.
        a = n[0] / fx
        b = -n[1] / fy
        c = -n[0] * cx / fx + n[1] * cy / fy - n[2]
        return a, b, c

    def horizon_line(self, width: int, height: int):
        """The horizon (the floor's vanishing line) where it crosses the image.

        Returns
        -------
        ((x0, y0), (x1, y1)) or None
            End points in pixels of the horizon segment clipped to the image
            rectangle ``[0, width] x [0, height]``, ordered left to right
            (top to bottom if vertical).  With zero roll this runs across
            the whole width at one row.  None when the horizon does not cross
            the image (it lies above or below the whole picture), where a
            line inside the image would mean nothing.
        """
        a, b, c = self._horizon_coefficients(width, height)
        pts = []
        if abs(b) > 1e-15:
            for x in (0.0, float(width)):
                y = -(a * x + c) / b
                if -1e-9 <= y <= height + 1e-9:
                    pts.append((x, min(max(y, 0.0), float(height))))
        if abs(a) > 1e-15:
            for y in (0.0, float(height)):
                x = -(b * y + c) / a
                if -1e-9 <= x <= width + 1e-9:
                    pts.append((min(max(x, 0.0), float(width)), y))
        unique = []
        for p in pts:
            if all(abs(p[0] - q[0]) > 1e-6 or abs(p[1] - q[1]) > 1e-6 for q in unique):
                unique.append(p)
        if len(unique) < 2:
            return None
        unique.sort()
        return unique[0], unique[-1]

    def horizon_row(self, width: int, height: int) -> float:
        """Row (pixels, may lie outside the image) where the horizon crosses
        the image's centre column; the quantity :meth:`with_pitch_from_horizon`
        inverts.  ``row = cy - fy * tan(pitch) / cos(roll)``; +-inf when the
        horizon is vertical (roll of +-90 degrees)."""
        a, b, c = self._horizon_coefficients(width, height)
        if abs(b) < 1e-15:
            return math.copysign(math.inf, -(a * 0.5 * width + c))
        return -(a * 0.5 * width + c) / b

    def floor_visible(self, width: int, height: int) -> bool:
        """Whether any part of the image sees the floor.

        The floor is what lies below the horizon; the image is a rectangle,
        so some of it sees the floor exactly when one of its corners does.
        With zero roll that is the bottom edge, whose rays point
        ``pitch + fov/2`` below horizontal: the floor is out of view when
        ``pitch <= -fov/2`` (the camera looks up so far that the whole image
        is sky/ceiling above the horizon).
        """
        a, b, c = self._horizon_coefficients(width, height)
        corners = ((0.0, 0.0), (width, 0.0), (0.0, height), (width, height))
        return any(a * x + b * y + c < 0.0 for x, y in corners)

    def with_pitch_from_horizon(self, row: float, width: int, height: int) -> "PhotoCamera":
        """Camera with the pitch that puts the horizon at ``row``.

        ``row`` is where the horizon crosses the image's centre column (the
        row a user drags), in pixels; roll, FOV and height are kept.  The
        inverse of :meth:`horizon_line` at the centre column: with roll r,
        ``row = cy - fy * tan(pitch) / cos(r)``.  The pitch is clamped into
        the valid range.
        """
        if not math.isfinite(row):
            raise InputError(f"camera horizon row: must be finite, got {row!r}")
        _, fy, _, cy = self.intrinsics(width, height)
        cos_roll = math.cos(math.radians(self.roll_deg))
        if abs(cos_roll) < 1e-6:
            raise InputError("camera horizon row: the horizon is vertical at this roll; "
                             "a row cannot set the pitch")
        pitch = math.degrees(math.atan((cy - row) * cos_roll / fy))
        limit = PITCH_LIMIT_DEG - 1e-6
        pitch = min(max(pitch, -limit), limit)
        return dataclasses.replace(self, pitch_deg=pitch)

    # ------------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        """JSON-ready dict of the four fields (floats)."""
        return {name: float(getattr(self, name)) for name in _FIELDS}

    @classmethod
    def from_dict(cls, data) -> "PhotoCamera":
        """Build and validate a camera from :meth:`to_dict` output.

        Raises :class:`InputError` naming the field on a missing or unknown
        key, a non-number or an out-of-range value.
        """
        if not isinstance(data, dict):
            raise InputError(f"camera: expected an object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_FIELDS))
        if unknown:
            raise InputError(f"camera.{unknown[0]}: unknown field")
        missing = [name for name in _FIELDS if name not in data]
        if missing:
            raise InputError(f"camera.{missing[0]}: missing")
        return cls(**{name: data[name] for name in _FIELDS}).validate()


def _check_size(width, height) -> None:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise InputError(f"image {name}: expected a positive integer, got {v!r}")


def project_points(points, pose: np.ndarray, intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project world points through a pinhole camera (:meth:`PhotoCamera.world_to_pixel`).

    Parameters
    ----------
    points : (..., 3) float
        World points in millimetres.
    pose : (4, 4) float
        Camera-to-world, OpenGL frame (looks down -Z).
    intrinsics : (fx, fy, cx, cy)
        Pixels.

    Returns
    -------
    pixels : (..., 2) float64
        ``[col, row]``; NaN where the point is not in front of the camera.
    depth : (...) float64
        Distance in front of the camera along the optical axis, mm.
    """
    fx, fy, cx, cy = intrinsics
    local = (np.asarray(points, dtype=np.float64) - pose[:3, 3]) @ pose[:3, :3]
    depth = -local[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        col = cx + fx * local[..., 0] / depth
        row = cy - fy * local[..., 1] / depth
    pixels = np.stack([col, row], axis=-1)
    pixels[depth <= 0.0] = np.nan
    return pixels, depth

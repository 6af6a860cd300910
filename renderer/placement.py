"""Placement of a virtual object on the floor (SPEC section 1 "object placement").

An object is modelled in its object frame (millimetres, Z up, standing on
z = 0, see :mod:`renderer.objects`).  A :class:`Placement` puts it into the
world frame of a photo: uniform scale about the object-frame origin, then a
yaw about +Z (counter-clockwise seen from above, degrees), then a
translation along the floor::

    p_world = R_z(yaw) (scale * p_object) + (x_mm, y_mm, z_mm)

The object's lowest point is at height ``z_mm`` (0: standing on the floor;
more: set on top of another object, issue 16).  The yaw sense is the one of
:func:`renderer.prt.object_frame_lighting` and
:func:`renderer.prt.world_to_object_xy`: object-frame direction ``ω_o`` is
world direction ``R_z(yaw) ω_o``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

_FIELDS = ("x_mm", "y_mm", "yaw_deg", "scale", "z_mm")


@dataclass(frozen=True)
class Placement:
    """Position, yaw and uniform scale of an object on the floor.

    Attributes
    ----------
    x_mm, y_mm : float
        Position of the object-frame origin on the floor, world millimetres.
    yaw_deg : float
        Rotation about +Z in degrees, counter-clockwise seen from above.
    scale : float
        Uniform scale (object-frame mm times ``scale`` = world mm), > 0.
    z_mm : float
        Height of the object's base above the floor, mm, >= 0 (0: on the floor).
    """

    x_mm: float = 0.0
    y_mm: float = 0.0
    yaw_deg: float = 0.0
    scale: float = 1.0
    z_mm: float = 0.0

    def validate(self) -> Placement:
        """Raise :class:`InputError` naming the first bad field; return self."""
        for name in _FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise InputError(f"placement.{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise InputError(f"placement.{name}: must be finite, got {value!r}")
        if not self.scale > 0.0:
            raise InputError(f"placement.scale: {self.scale} must be > 0")
        if self.z_mm < 0.0:
            raise InputError(f"placement.z_mm: {self.z_mm} is below the floor (must be >= 0)")
        return self

    def rotation(self) -> np.ndarray:
        """(3, 3) float64 rotation ``R_z(yaw)`` (object frame to world frame)."""
        return self._matrix("rotation").copy()

    def object_to_world(self) -> np.ndarray:
        """(4, 4) float64 matrix taking object-frame points (mm) to world points (mm)."""
        return self._matrix("object_to_world").copy()

    def world_to_object(self) -> np.ndarray:
        """(4, 4) float64 inverse of :meth:`object_to_world`."""
        return self._matrix("world_to_object").copy()

    def object_to_world_points(self, points) -> np.ndarray:
        """Object-frame points (..., 3) mm to world points (..., 3) float64 mm."""
        p = np.asarray(points, dtype=np.float64)
        m = self._matrix("object_to_world")
        return p @ m[:3, :3].T + m[:3, 3]

    def world_to_object_points(self, points) -> np.ndarray:
        """World points (..., 3) mm to object-frame points (..., 3) float64 mm.

        ``R_z(-yaw) (p - (x, y, z)) / scale``.
        """
        p = np.asarray(points, dtype=np.float64)
        m = self._matrix("world_to_object")
        return p @ m[:3, :3].T + m[:3, 3]

    def _matrix(self, name: str) -> np.ndarray:
        """One of the matrices above, made once per placement (a frame asks for each a few dozen
        times) and kept beside the fields (not compared, hashed or shown); callers get copies."""
        kept = self.__dict__.get("_matrices")
        if kept is None:
            kept = {}
            object.__setattr__(self, "_matrices", kept)
        m = kept.get(name)
        if m is None:
            if name == "rotation":
                a = math.radians(float(self.yaw_deg))
                c, s = math.cos(a), math.sin(a)
                m = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            elif name == "object_to_world":
                m = np.eye(4)
                m[:3, :3] = self._matrix("rotation") * float(self.scale)
                m[:3, 3] = (float(self.x_mm), float(self.y_mm), float(self.z_mm))
            else:
                m = np.eye(4)
                rt = self._matrix("rotation").T / float(self.scale)
                m[:3, :3] = rt
                m[:3, 3] = -rt @ np.array([float(self.x_mm), float(self.y_mm), float(self.z_mm)])
            kept[name] = m
        return m

    def to_dict(self) -> dict:
        """JSON-ready dict of the fields (floats)."""
        return {name: float(getattr(self, name)) for name in _FIELDS}

    @classmethod
    def from_dict(cls, data) -> Placement:
        """Build and validate a placement from :meth:`to_dict` output.

        Missing fields take their defaults; an unknown field, a non-number,
        a non-finite value or a scale <= 0 raises :class:`InputError` naming
        the field.
        """
        if not isinstance(data, dict):
            raise InputError(f"placement: expected an object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_FIELDS))
        if unknown:
            raise InputError(f"placement.{unknown[0]}: unknown field")
        return cls(**{name: data[name] for name in _FIELDS if name in data}).validate()

"""Placing the object and setting the camera pitch with the mouse.

Gestures in the viewer (pixel positions are in the photo's pixels):

- click on the floor: the object jumps there; drag: it slides along the
  floor (grabbing it inside the drawn gizmo ring keeps the offset, so it
  does not jump: :meth:`PlacementController.gizmo_hit` tests the same
  projected polygon the viewer draws);
- Ctrl-drag: rotate (yaw, half a degree per pixel to the right);
  Shift-drag: scale (doubles every 150 pixels upwards);
- drag the horizon line: the camera pitch follows it
  (``PhotoCamera.with_pitch_from_horizon``).

Each drag is one undo step: every move pushes a :class:`SetParamsCommand`
with the same merge key, which merges into the first.  Everything is
inactive when the graph has no object (or no camera) node.
"""
from __future__ import annotations

import itertools
import math
from typing import Callable

import numpy as np

from .commands import SetParamsCommand
from .document import Document
from . import scene

DEG_PER_PX = 0.5
SCALE_DOUBLING_PX = 150.0
#: radius of the placement gizmo's ring on the floor (times the object's scale)
GIZMO_RADIUS_MM = 120.0


class PlacementController:
    """Turns mouse gestures into undoable parameter edits.

    ``on_drag(active)`` is called when a drag starts (True) and ends
    (False): the window evaluates only the viewed port while dragging and
    everything (thumbnails) when the drag ends.
    """

    _sessions = itertools.count(1)

    def __init__(self, doc: Document, on_drag: Callable[[bool], None] | None = None) -> None:
        self.doc = doc
        self.on_drag = on_drag or (lambda active: None)
        self.mode: str | None = None     # "slide", "rotate", "scale", "horizon"
        self._session = 0
        self._start = (0.0, 0.0)
        self._offset = (0.0, 0.0)
        self._start_values: dict[str, float] = {}
        self.size = (0, 0)
        self._camera_key = None
        self._camera = None

    # ------------------------------------------------------------- queries
    def camera(self):
        """The graph's photo camera (memoised on its parameters: the overlay
        asks on every repaint)."""
        cam_id = scene.camera_node(self.doc.graph)
        if cam_id is None:
            return None
        p = self.doc.graph.nodes[cam_id].params
        key = tuple(p.get(k) for k in scene.CAMERA_PARAMS)
        if key != self._camera_key:
            self._camera_key, self._camera = key, scene.photo_camera(self.doc.graph)
        return self._camera

    def object_id(self) -> str | None:
        return scene.object_node(self.doc.graph)

    def active(self) -> bool:
        """Placement needs an object node and a valid camera."""
        return self.object_id() is not None and self.camera() is not None

    def object_position(self) -> tuple[float, float, float, float] | None:
        """``(x, y, yaw, scale)`` of the object node (mm, mm, degrees, factor)."""
        node_id = self.object_id()
        if node_id is None:
            return None
        p = self.doc.graph.nodes[node_id].params
        return (float(p.get("x", 0.0)), float(p.get("y", 0.0)), float(p.get("yaw", 0.0)), float(p.get("scale", 1.0)))

    def gizmo_ring(self, width: int, height: int):
        """The gizmo ring the viewer draws: photo pixels ``(N, 2)`` of the floor
        circle of ``GIZMO_RADIUS_MM * scale`` around the object, or None when
        there is no object or part of the circle is behind the camera (then
        nothing is drawn and nothing can be grabbed)."""
        pos, cam = self.object_position(), self.camera()
        if pos is None or cam is None:
            return None
        x, y, _, s = pos
        ring = scene.floor_ellipse(cam, x, y, GIZMO_RADIUS_MM * max(s, 1e-3), width, height)
        return ring if np.all(np.isfinite(ring)) else None

    def gizmo_hit(self, col: float, row: float, width: int, height: int, tolerance_px: float = 0.0) -> bool:
        """Whether photo pixel ``(col, row)`` is inside the drawn gizmo ring (the
        projected polygon, even-odd rule) or within ``tolerance_px`` of its line."""
        ring = self.gizmo_ring(width, height)
        if ring is None:
            return False
        return point_in_ring(ring, col, row, tolerance_px)

    def horizon_hit(self, col: float, row: float, width: int, height: int, tolerance_px: float) -> bool:
        """Whether photo pixel ``(col, row)`` is on the drawn horizon line."""
        cam = self.camera()
        if cam is None:
            return False
        line = cam.horizon_line(width, height)
        if line is None:
            return False
        (x0, y0), (x1, y1) = line
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length == 0:
            return False
        t = max(0.0, min(1.0, ((col - x0) * dx + (row - y0) * dy) / length ** 2))
        return math.hypot(col - (x0 + t * dx), row - (y0 + t * dy)) <= tolerance_px

    # ------------------------------------------------------------- gestures
    def press(self, col: float, row: float, width: int, height: int, *, rotate: bool = False,
              scale: bool = False, horizon_tolerance_px: float = 0.0, ring_tolerance_px: float = 0.0) -> bool:
        """Start a gesture at photo pixel ``(col, row)`` of a ``width`` × ``height``
        photo; returns whether one started.  ``ring_tolerance_px``: how far
        outside the gizmo ring's line a press still grabs the object."""
        self.size = (width, height)
        self._session = next(self._sessions)
        if horizon_tolerance_px > 0 and self.horizon_hit(col, row, width, height, horizon_tolerance_px) \
                and scene.camera_node(self.doc.graph) is not None:
            self.mode = "horizon"
            self.on_drag(True)
            self._set_pitch(row)
            return True
        if not self.active():
            return False
        x, y, yaw, s = self.object_position()
        self._start = (col, row)
        self._start_values = {"yaw": yaw, "scale": s}
        if rotate or scale:
            self.mode = "rotate" if rotate else "scale"
            self.on_drag(True)
            return True
        point = scene.floor_point(self.camera(), col, row, width, height)
        if point is None:
            return False  # above the horizon: nothing to stand on
        near = self.gizmo_hit(col, row, width, height, ring_tolerance_px)
        self._offset = (x - point[0], y - point[1]) if near else (0.0, 0.0)
        self.mode = "slide"
        self.on_drag(True)
        self._move_to(point)
        return True

    def move(self, col: float, row: float) -> None:
        """Continue the gesture (the newest position wins)."""
        if self.mode is None:
            return
        width, height = self.size
        if self.mode == "horizon":
            self._set_pitch(row)
        elif self.mode == "slide":
            point = scene.floor_point(self.camera(), col, row, width, height)
            if point is not None:
                self._move_to(point)
        elif self.mode == "rotate":
            yaw = self._start_values["yaw"] + (col - self._start[0]) * DEG_PER_PX * 1280 / max(width, 1)
            yaw = (yaw + 180.0) % 360.0 - 180.0
            self._set({"yaw": yaw}, "Rotate object")
        elif self.mode == "scale":
            factor = 2.0 ** (-(row - self._start[1]) / SCALE_DOUBLING_PX * 720 / max(height, 1))
            self._set({"scale": self._start_values["scale"] * factor}, "Scale object")

    def release(self) -> None:
        if self.mode is not None:
            self.mode = None
            self.on_drag(False)

    def place_at(self, col: float, row: float, width: int, height: int, extra: dict | None = None) -> bool:
        """Put the object at photo pixel ``(col, row)`` in one step (a drop);
        ``extra`` parameters (e.g. the object file) go in the same step."""
        node_id = self.object_id()
        cam = self.camera()
        if node_id is None or cam is None:
            return False
        point = scene.floor_point(cam, col, row, width, height)
        values = dict(extra or {})
        if point is not None:
            values.update(self._clamped({"x": point[0], "y": point[1]}))
        if not values:
            return False
        return self.doc.execute(SetParamsCommand(self.doc.graph, node_id, values, "Place object"))

    # ------------------------------------------------------------- edits
    def _move_to(self, point: tuple[float, float]) -> None:
        self._set({"x": point[0] + self._offset[0], "y": point[1] + self._offset[1]}, "Move object")

    def _clamped(self, values: dict[str, float]) -> dict[str, float]:
        node_id = self.object_id()
        schema = self.doc.graph.nodes[node_id].schema
        out = {}
        for name, v in values.items():
            p = schema.param(name)
            if p is None:
                continue
            if p.minimum is not None:
                v = max(v, p.minimum)
            if p.maximum is not None:
                v = min(v, p.maximum)
            out[name] = round(float(v), 3)
        return out

    def _set(self, values: dict[str, float], text: str) -> None:
        node_id = self.object_id()
        if node_id is None:
            return
        values = self._clamped(values)
        if values:
            self.doc.execute(SetParamsCommand(self.doc.graph, node_id, values, text, merge_key=("place", self._session)))

    def _set_pitch(self, row: float) -> None:
        cam_id = scene.camera_node(self.doc.graph)
        cam = self.camera()
        if cam_id is None or cam is None:
            return
        width, height = self.size
        try:
            pitch = scene.pitch_for_horizon(cam, row, width, height)
        except Exception:  # noqa: BLE001 - a vertical horizon (roll 90°) cannot set the pitch
            return
        p = self.doc.graph.nodes[cam_id].schema.param("pitch_deg")
        if p is not None:
            if p.minimum is not None:
                pitch = max(pitch, p.minimum)
            if p.maximum is not None:
                pitch = min(pitch, p.maximum)
        self.doc.execute(SetParamsCommand(self.doc.graph, cam_id, {"pitch_deg": round(pitch, 4)}, "Camera pitch",
                                          merge_key=("horizon", self._session)))


def point_in_ring(ring, col: float, row: float, tolerance_px: float = 0.0) -> bool:
    """Whether ``(col, row)`` is inside the closed polygon ``ring`` ``(N, 2)``
    (even-odd rule) or within ``tolerance_px`` of one of its edges."""
    pts = np.asarray(ring, dtype=np.float64)
    a, b = pts, np.roll(pts, -1, axis=0)
    ya, yb = a[:, 1], b[:, 1]
    crosses = (ya > row) != (yb > row)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (row - ya) * (b[:, 0] - a[:, 0]) / (yb - ya)
    if int(np.count_nonzero(crosses & (col < x_at))) % 2 == 1:
        return True
    if tolerance_px <= 0:
        return False
    d = b - a
    length2 = np.maximum((d ** 2).sum(axis=1), 1e-12)
    t = np.clip(((col - a[:, 0]) * d[:, 0] + (row - a[:, 1]) * d[:, 1]) / length2, 0.0, 1.0)
    dist = np.hypot(a[:, 0] + t * d[:, 0] - col, a[:, 1] + t * d[:, 1] - row)
    return bool(dist.min() <= tolerance_px)

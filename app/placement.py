"""Selecting and placing objects and setting the camera pitch with the mouse.

Gestures in the viewer (pixel positions are in the photo's pixels):

- click an object: it is selected (the ray through the pixel against the
  floor and every placed object, :func:`renderer.picking.pick`); the gizmo
  ring is drawn around the selected one at the height of its base;
- drag it: it follows the point under the cursor (the ray against the floor
  and the *other* objects) and is kept out of the others
  (:func:`renderer.picking.slide_to_contact`): it slides to contact, steps
  down off an edge, and climbs onto another object when the cursor is on
  that object (set down there from above,
  :func:`renderer.picking.rest_height`).  On the floor it keeps the offset
  between its origin and the floor point under the press (no jump when it is
  grabbed); onto another object, the offset between its origin and the point
  of its surface that was pressed.  Grabbing inside the selected one's gizmo
  ring grabs it too (:meth:`PlacementController.gizmo_hit` tests the polygon
  the viewer draws);
- click on empty floor: the selected object jumps there (set down from
  above: onto what is under its footprint, else the floor), and a drag goes
  on sliding it;
- Ctrl-drag: rotate the object under the cursor, else the selected one (yaw,
  half a degree per pixel to the right); Shift-drag: scale it (doubles every
  150 pixels upwards);
- drag the horizon line: the camera pitch follows it
  (``PhotoCamera.with_pitch_from_horizon``);
- drag the light handle (a sun on the floor beyond the gizmo ring, towards
  the light's dominant direction, :meth:`PlacementController.light_handle`):
  the light comes round with it, and the shadows go round the other side of
  the object.  An estimate (SH Lighting's mode ``estimate``) is given that
  azimuth (``light_azimuth`` 'given', ``light_azimuth_deg``) and estimated
  again; any other lighting is turned (``yaw_deg``).  A photo rarely shows
  where its light is (docs/lighting.md, "ceilings"); its real shadows do, and
  the user lines the object's up with them;
- Ctrl+Shift-drag along a real shadow on the floor, from the foot of what casts
  it towards its tip: the light comes from the other way, so that the
  object's shadow falls in the direction drawn (set as the handle sets it).

Each drag is one undo step: every move pushes a :class:`SetParamsCommand`
(``x``, ``y`` and ``z``) with the same merge key, which merges into the
first.  Objects whose node has no prepared mesh (a test node type, a missing
file) are placed on the floor as before: the click point, no contact.
Everything is inactive when the graph has no object (or no camera) node.
"""
from __future__ import annotations

import itertools
import math
from typing import Callable

import numpy as np

from renderer.sh import l1_azimuth

from .commands import SetParamsCommand
from .document import Document
from .light_handle import handle_point
from . import scene

DEG_PER_PX = 0.5
SCALE_DOUBLING_PX = 150.0
#: radius of the placement gizmo's ring on the floor (times the object's scale)
GIZMO_RADIUS_MM = 120.0
#: the light handle's distance from the object, in gizmo radii
LIGHT_HANDLE_RADII = 1.7


class PlacementController:
    """Turns mouse gestures into undoable parameter edits.

    ``on_drag(active)`` is called when a drag starts (True) and ends
    (False): the window evaluates only the viewed port while dragging and
    everything (thumbnails) when the drag ends.  ``selected`` is the object
    node the gestures move (:meth:`object_id`: the selected one while it is
    an object of the graph, else the last object).
    """

    _sessions = itertools.count(1)

    def __init__(self, doc: Document, on_drag: Callable[[bool], None] | None = None,
                 prepared: Callable[[str], object] | None = None,
                 lighting: Callable[[], tuple[np.ndarray, float] | None] | None = None) -> None:
        self.doc = doc
        self.on_drag = on_drag or (lambda active: None)
        self.prepared = prepared         # node id -> its prepared object (None: not evaluated yet)
        #: the light node's last evaluated SH (9,) and the ``yaw_deg`` it was evaluated with, or None
        self.lighting = lighting or (lambda: None)
        self.mode: str | None = None     # "slide", "rotate", "scale", "horizon", "box", "light", "shadow"
        #: a "shadow" gesture's line, photo pixels ((col, row) pressed, (col, row) now); None otherwise
        self.shadow_line: tuple[tuple[float, float], tuple[float, float]] | None = None
        self.selected: str | None = None
        self._session = 0
        self._start = (0.0, 0.0)
        self._offset = (0.0, 0.0)
        self._box: str | None = None     # the Real Box node a "box" gesture moves
        self._box_gesture = "slide"      # ... and how: "slide", "rotate" or "scale"
        self._surface_offset = (0.0, 0.0)
        self._start_values: dict[str, float] = {}
        self.size = (0, 0)
        self._camera_key = None
        self._camera = None
        self._objects_key = None
        self._objects: list = []
        self.last_move = None            # the last renderer.picking.Move of a drag (None: on the floor, no contact)

    # ------------------------------------------------------------- queries
    def camera(self):
        """The graph's photo camera, as the render uses it (memoised on its values: the
        overlay asks on every repaint)."""
        cam_id = scene.camera_node(self.doc.graph)
        if cam_id is None:
            return None
        values = scene.camera_values(self.doc.graph, cam_id)      # auto mode: the values the render used
        key = tuple(values.get(k) for k in scene.CAMERA_PARAMS)
        if key != self._camera_key:
            self._camera_key, self._camera = key, scene.photo_camera(self.doc.graph)
        return self._camera

    @property
    def camera_key(self):
        """A key that changes whenever :meth:`camera` does (for the viewer's memoised overlays)."""
        self.camera()
        return self._camera_key

    def object_id(self) -> str | None:
        """The object node the gestures move: the selected one, else the last."""
        return scene.selected_object(self.doc.graph, self.selected)

    def select(self, node_id: str | None) -> bool:
        """Select object node ``node_id`` (ignored unless it is one); returns whether it is selected."""
        if node_id is not None and node_id in scene.object_nodes(self.doc.graph):
            self.selected = node_id
            return True
        return False

    def active(self) -> bool:
        """Placement needs an object node and a valid camera."""
        return self.object_id() is not None and self.camera() is not None

    def objects(self) -> list:
        """The placed objects of the graph (:func:`app.scene.placed_objects`,
        with ``prepared`` when given: in the app, the prepared objects of the
        last evaluation, so a graph still being evaluated has none yet and
        clicks work on the floor), memoised on the object nodes' parameters."""
        g = self.doc.graph
        ids = scene.object_nodes(g)
        got = {n: self.prepared(n) for n in ids} if self.prepared is not None else None
        key = (g.base_dir, tuple((n, repr(sorted(g.nodes[n].params.items())), id(got[n]) if got else 0) for n in ids))
        if key != self._objects_key:
            self._objects_key = key
            self._objects = scene.placed_objects(g, None if got is None else got.get)
        return self._objects

    def _placeable(self) -> bool:
        """Whether the selected object is one of :meth:`objects` (contact applies)."""
        node_id = self.object_id()
        return node_id is not None and any(o.name == node_id for o in self.objects())

    def object_position(self) -> tuple[float, float, float, float] | None:
        """``(x, y, yaw, scale)`` of the object node (mm, mm, degrees, factor)."""
        node_id = self.object_id()
        if node_id is None:
            return None
        p = self.doc.graph.nodes[node_id].params
        return (float(p.get("x", 0.0)), float(p.get("y", 0.0)), float(p.get("yaw", 0.0)), float(p.get("scale", 1.0)))

    def object_height(self) -> float:
        """``z`` of the selected object (mm above the floor; 0 for nodes without one)."""
        node_id = self.object_id()
        return float(self.doc.graph.nodes[node_id].params.get("z", 0.0)) if node_id is not None else 0.0

    def gizmo_ring(self, width: int, height: int):
        """The gizmo ring the viewer draws: photo pixels ``(N, 2)`` of the
        circle of ``GIZMO_RADIUS_MM * scale`` around the selected object at the
        height of its base, or None when there is no object or part of the
        circle is behind the camera (then nothing is drawn and nothing can be grabbed)."""
        pos, cam = self.object_position(), self.camera()
        if pos is None or cam is None:
            return None
        x, y, _, s = pos
        z = self.object_height()
        key = (x, y, s, z, tuple(cam.to_dict().values()), int(width), int(height))
        memo = getattr(self, "_ring_memo", None)
        if memo is not None and memo[0] == key:      # each paint and each press asks again
            return memo[1]
        r = GIZMO_RADIUS_MM * max(s, 1e-3)
        t = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
        pts = np.stack([x + r * np.cos(t), y + r * np.sin(t), np.full_like(t, z)], axis=-1)
        ring, _ = cam.world_to_pixel(pts, width, height)
        ring = ring if np.all(np.isfinite(ring)) else None
        if ring is not None:
            ring.setflags(write=False)
        self._ring_memo = (key, ring)
        return ring

    def light_azimuth(self) -> float | None:
        """Azimuth of the light's dominant direction on the floor, degrees counter-clockwise from
        +X (world frame), as the light node's ``yaw_deg`` is now: the last evaluated SH turned by
        the yaw set since.  None without a light node the handle can turn, before the light was
        evaluated, or for a light without an azimuth (from straight above, or ambient)."""
        node_id = scene.light_node(self.doc.graph)
        params = self.doc.graph.nodes[node_id].params if node_id is not None else {}
        if params.get("mode") == "estimate" and params.get("light_azimuth") == "given":
            # given: the user's azimuth itself (the estimate puts the light there), turned by yaw_deg
            return float(params["light_azimuth_deg"]) + float(params.get("yaw_deg", 0.0))
        got = self.lighting() if node_id is not None else None
        if got is None:
            return None
        c, yaw_evaluated = got
        az = l1_azimuth(c)           # None: from straight above, or ambient
        if az is None:
            return None
        return az + float(self.doc.graph.nodes[node_id].params.get("yaw_deg", 0.0)) - yaw_evaluated

    def light_handle(self, width: int, height: int, min_px: float = 0.0) -> tuple[float, float] | None:
        """Photo pixel ``(col, row)`` of the light handle: on the floor at the height of the
        selected object's base, :data:`LIGHT_HANDLE_RADII` gizmo radii from it towards
        :meth:`light_azimuth`, or farther so that it is at least ``min_px`` pixels from the
        object's centre in the photo; None when there is none or it is behind the camera."""
        az, pos, cam = self.light_azimuth(), self.object_position(), self.camera()
        if az is None or pos is None or cam is None:
            return None
        z = self.object_height()
        key = (az, pos, z, self._camera_key, int(width), int(height), float(min_px))
        memo = getattr(self, "_handle_memo", None)
        if memo is not None and memo[0] == key:      # each paint, hover and press asks again
            return memo[1]
        x, y, _, scale = pos
        at = handle_point(cam, (x, y, z), az, LIGHT_HANDLE_RADII * GIZMO_RADIUS_MM * max(scale, 1e-3),
                          width, height, min_px)
        self._handle_memo = (key, at)
        return at

    def light_hit(self, col: float, row: float, width: int, height: int, tolerance_px: float,
                  min_px: float = 0.0) -> bool:
        """Whether photo pixel ``(col, row)`` is within ``tolerance_px`` of the light handle
        (:meth:`light_handle` with ``min_px``)."""
        at = self.light_handle(width, height, min_px)
        return at is not None and math.hypot(col - at[0], row - at[1]) <= tolerance_px

    def gizmo_hit(self, col: float, row: float, width: int, height: int, tolerance_px: float = 0.0) -> bool:
        """Whether photo pixel ``(col, row)`` is inside the drawn gizmo ring (the
        projected polygon, even-odd rule) or within ``tolerance_px`` of its line."""
        ring = self.gizmo_ring(width, height)
        if ring is None:
            return False
        return point_in_ring(ring, col, row, tolerance_px)

    def pick(self, col: float, row: float, width: int, height: int, exclude=()):
        """:func:`renderer.picking.pick` at photo pixel ``(col, row)`` against the
        floor and the graph's placed objects (None above the horizon, or without a camera)."""
        cam = self.camera()
        if cam is None:
            return None
        from renderer.picking import pick
        return pick(cam, width, height, (col, row), self.objects(), exclude=exclude)

    def object_at(self, col: float, row: float, width: int, height: int) -> str | None:
        """The object node drawn at photo pixel ``(col, row)``, or None."""
        hit = self.pick(col, row, width, height)
        return hit.name if hit is not None and hit.kind == "object" else None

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
              scale: bool = False, horizon_tolerance_px: float = 0.0, ring_tolerance_px: float = 0.0,
              light_tolerance_px: float = 0.0, light_min_px: float = 0.0, shadow_line: bool = False) -> bool:
        """Start a gesture at photo pixel ``(col, row)`` of a ``width`` × ``height``
        photo; returns whether one started.  ``ring_tolerance_px``: how far
        outside the gizmo ring's line a press still grabs the object;
        ``light_tolerance_px``: how far from the light handle a press grabs it
        (:meth:`light_handle` with ``light_min_px``); ``shadow_line``: draw a real
        shadow's direction on the floor for the light to match (module docstring)."""
        self.size = (width, height)
        self._session = next(self._sessions)
        self.last_move = None
        if shadow_line:
            return self._press_shadow_line(col, row)
        if light_tolerance_px > 0 and self.light_hit(col, row, width, height, light_tolerance_px, light_min_px):
            self._start_light("light", scene.light_node(self.doc.graph), self.light_azimuth())
            return True
        if horizon_tolerance_px > 0 and self.horizon_hit(col, row, width, height, horizon_tolerance_px) \
                and scene.camera_node(self.doc.graph) is not None:
            self.mode = "horizon"
            self.on_drag(True)
            self._set_pitch(row)
            return True
        if not self.active():
            return self._press_box(col, row, rotate, scale)
        hit = self.pick(col, row, width, height) if self.objects() else None
        under = hit.name if hit is not None and hit.kind == "object" else None
        near = self.gizmo_hit(col, row, width, height, ring_tolerance_px)
        if under is None and not near and self._press_box(col, row, rotate, scale):
            return True      # a real box's outline, off the objects and the gizmo: slide, turn or scale it
        self.selected = under if under is not None else self.object_id()
        grabbed = under is not None or near
        x, y, yaw, s = self.object_position()
        self._start = (col, row)
        self._start_values = {"yaw": yaw, "scale": s}
        if rotate or scale:
            self.mode = "rotate" if rotate else "scale"
            self.on_drag(True)
            return True
        target = self._target(col, row)
        if target is None:
            if not grabbed:
                return False  # above the horizon: nothing to stand on
            self._offset = (0.0, 0.0)
        else:
            point, _ = target
            self._offset = (x - point[0], y - point[1]) if grabbed else (0.0, 0.0)
        # onto another object, the object keeps the offset of the point it was grabbed at
        self._surface_offset = ((x - float(hit.point_world[0]), y - float(hit.point_world[1]))
                                if under is not None else self._offset)
        self.mode = "slide"
        self.on_drag(True)
        if not grabbed:
            self._drop_at(target[0])
        return True

    def move(self, col: float, row: float) -> None:
        """Continue the gesture (the newest position wins)."""
        if self.mode is None:
            return
        if self.mode == "horizon":
            self._set_pitch(row)
        elif self.mode == "box":
            self._move_box(col, row)
        elif self.mode == "light":
            self._turn_light(col, row)
        elif self.mode == "shadow":
            self._match_shadow(col, row)
        elif self.mode == "slide":
            target = self._target(col, row)
            if target is not None:
                point, on_object = target
                off = self._surface_offset if on_object else self._offset
                self._slide_to((point[0] + off[0], point[1] + off[1]), on_object)
        elif self.mode == "rotate":
            self._set({"yaw": self._dragged_yaw(col)}, "Rotate object")
        elif self.mode == "scale":
            self._set({"scale": self._start_values["scale"] * self._drag_factor(row)}, "Scale object")

    def _dragged_yaw(self, col: float) -> float:
        """The yaw (degrees, in [-180, 180)) a rotate gesture that started at ``self._start`` gives
        at column ``col``: :data:`DEG_PER_PX` a pixel of a 1280-wide photo."""
        yaw = self._start_values["yaw"] + (col - self._start[0]) * DEG_PER_PX * 1280 / max(self.size[0], 1)
        return (yaw + 180.0) % 360.0 - 180.0

    def _drag_factor(self, row: float) -> float:
        """The scale factor a scale gesture gives at row ``row``: double per
        :data:`SCALE_DOUBLING_PX` up on a 720-high photo."""
        return 2.0 ** (-(row - self._start[1]) / SCALE_DOUBLING_PX * 720 / max(self.size[1], 1))

    def real_box_at(self, col: float, row: float, width: int, height: int) -> str | None:
        """The Real Box node whose outline holds photo pixel ``(col, row)`` (the nearest first), or None."""
        cam = self.camera()
        if cam is None:
            return None
        import cv2
        found = []
        for box in scene.real_boxes(self.doc.graph):
            v, _ = box.world_triangles()
            px, depth = cam.world_to_pixel(v.astype(np.float64), width, height)
            if np.any(depth <= 0) or not np.all(np.isfinite(px)):
                continue
            hull = cv2.convexHull(px.astype(np.float32))[:, 0, :]
            if point_in_ring(hull, col, row):
                found.append((float(depth.min()), box.name))
        return min(found)[1] if found else None

    def _press_box(self, col: float, row: float, rotate: bool = False, scale: bool = False) -> bool:
        """Start a gesture on the real box under ``(col, row)`` (mode ``box``): slide it on the floor,
        or with ``rotate`` turn it, with ``scale`` scale its three sizes, as the objects' gestures."""
        width, height = self.size
        name = self.real_box_at(col, row, width, height)
        point = scene.floor_point(self.camera(), col, row, width, height) if name is not None else None
        if point is None:
            return False
        p = self.doc.graph.nodes[name].params
        self._box = name
        self._box_gesture = "rotate" if rotate else "scale" if scale else "slide"
        self._offset = (float(p["x"]) - point[0], float(p["y"]) - point[1])
        self._start = (col, row)
        self._start_values = {k: float(p[k]) for k in ("yaw", "width_mm", "depth_mm", "height_mm")}
        self.mode = "box"
        self.on_drag(True)
        return True

    def grabbed_box(self) -> str | None:
        """The Real Box node a ``box`` gesture moves (None in any other mode)."""
        return self._box if self.mode == "box" else None

    def _move_box(self, col: float, row: float) -> None:
        width, height = self.size
        if self._box not in self.doc.graph.nodes:
            return
        if self._box_gesture == "rotate":
            self._set({"yaw": self._dragged_yaw(col)}, "Rotate real box", self._box)
        elif self._box_gesture == "scale":
            factor = self._drag_factor(row)
            self._set({k: self._start_values[k] * factor for k in ("width_mm", "depth_mm", "height_mm")},
                      "Scale real box", self._box)
        else:
            point = scene.floor_point(self.camera(), col, row, width, height)
            if point is not None:
                self._set({"x": point[0] + self._offset[0], "y": point[1] + self._offset[1]}, "Move real box",
                          self._box)

    def _turn_light(self, col: float, row: float) -> None:
        """The light turned so that its handle points at the floor under ``(col, row)``."""
        width, height = self.size
        pos, node_id = self.object_position(), scene.light_node(self.doc.graph)
        point = scene.floor_point(self.camera(), col, row, width, height)
        if pos is None or node_id is None or point is None:
            return
        dx, dy = point[0] - pos[0], point[1] - pos[1]
        if math.hypot(dx, dy) < 1e-6:
            return
        self._aim_light(math.degrees(math.atan2(dy, dx)), "Turn light", node_id)

    def _aim_light(self, azimuth_deg: float, text: str, node_id: str) -> None:
        """The light made to come from ``azimuth_deg`` (world frame, degrees): an estimate is
        estimated again with that azimuth given (``light_azimuth`` 'given', the prior that knows
        where the light is: docs/lighting.md); any other lighting is turned (``yaw_deg``)."""
        params = self.doc.graph.nodes[node_id].params
        wrap = lambda a: (a + 180.0) % 360.0 - 180.0        # noqa: E731
        if params.get("mode") == "estimate" and "light_azimuth" in params:
            self._set({"light_azimuth": "given",
                       "light_azimuth_deg": wrap(azimuth_deg - float(params.get("yaw_deg", 0.0)))}, text, node_id)
        else:
            self._set({"yaw_deg": wrap(self._start_values["yaw_deg"] + azimuth_deg - self._start_values["azimuth"])},
                      text, node_id)

    def _press_shadow_line(self, col: float, row: float) -> bool:
        """Start a "shadow" gesture at ``(col, row)``: on the floor, with a light the handle turns."""
        width, height = self.size
        node_id = scene.light_node(self.doc.graph)
        az = self.light_azimuth()
        start = scene.floor_point(self.camera(), col, row, width, height) if self.camera() is not None else None
        if node_id is None or az is None or start is None:
            return False
        self._start = start
        self.shadow_line = ((col, row), (col, row))
        self._start_light("shadow", node_id, az)
        return True

    def _start_light(self, mode: str, node_id: str, azimuth_deg: float) -> None:
        """Start a gesture that aims the light (:meth:`_aim_light` turns ``yaw_deg`` from these)."""
        self._start_values = {"yaw_deg": float(self.doc.graph.nodes[node_id].params.get("yaw_deg", 0.0)),
                              "azimuth": azimuth_deg}
        self.mode = mode
        self.on_drag(True)

    def _match_shadow(self, col: float, row: float) -> None:
        """The light turned to come from the far side of the line drawn so far: a shadow falls
        away from its light, so its direction on the floor is the light's azimuth + 180°."""
        width, height = self.size
        node_id = scene.light_node(self.doc.graph)
        self.shadow_line = (self.shadow_line[0], (col, row)) if self.shadow_line else None
        point = scene.floor_point(self.camera(), col, row, width, height)
        if node_id is None or point is None:
            return
        dx, dy = point[0] - self._start[0], point[1] - self._start[1]
        if math.hypot(dx, dy) < 1.0:                       # under a millimetre: no direction yet
            return
        self._aim_light(math.degrees(math.atan2(dy, dx)) + 180.0, "Match light to shadow", node_id)

    def release(self) -> None:
        self.shadow_line = None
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
    def _target(self, col: float, row: float):
        """``((x, y), on_object)``: where the cursor ray meets the floor or an
        object other than the selected one, or None (nothing: above the horizon)."""
        width, height = self.size
        if self._placeable():
            hit = self.pick(col, row, width, height, exclude=(self.object_id(),))
            if hit is None:
                return None
            return (float(hit.point_world[0]), float(hit.point_world[1])), hit.kind == "object"
        point = scene.floor_point(self.camera(), col, row, width, height)
        return None if point is None else (point, False)

    def _drop_at(self, point: tuple[float, float]) -> None:
        """The selected object set down at ``point`` from above (a click on the floor)."""
        values = {"x": point[0], "y": point[1]}
        if self._placeable():
            from renderer.picking import rest_height
            values["z"] = rest_height(self.objects(), self.object_id(), point[0], point[1])
        self._set(values, "Move object")

    def _slide_to(self, target: tuple[float, float], on_object: bool) -> None:
        """Move the selected object towards ``target`` with the contact rules
        (climb when the cursor is on another object, else slide to contact)."""
        if not self._placeable():
            self._set({"x": target[0], "y": target[1]}, "Move object")
            return
        from renderer import picking
        objs, node_id = self.objects(), self.object_id()
        x, y, _, _ = self.object_position()
        if on_object:
            z = picking.rest_height(objs, node_id, target[0], target[1])
            move = picking.Move(target[0], target[1], z, climbed=True)
        else:
            move = picking.slide_to_contact(objs, node_id, (x, y), target, start_z=self.object_height())
        self.last_move = move
        self._set({"x": move.x, "y": move.y, "z": move.z}, "Move object")

    def _clamped(self, values: dict[str, float], node_id: str | None = None) -> dict[str, float]:
        """``values`` within the parameters' ranges of ``node_id`` (default: the object's), rounded to
        3 decimals; names the node has not are dropped."""
        node_id = node_id or self.object_id()
        schema = self.doc.graph.nodes[node_id].schema
        out = {}
        for name, v in values.items():
            p = schema.param(name)
            if p is None:
                continue
            if isinstance(v, str):           # a choice: as it is
                out[name] = v
                continue
            if p.minimum is not None:
                v = max(v, p.minimum)
            if p.maximum is not None:
                v = min(v, p.maximum)
            out[name] = round(float(v), 3)
        return out

    def _set(self, values: dict[str, float], text: str, node_id: str | None = None) -> None:
        """One step of the gesture: ``values`` (clamped) on ``node_id`` (default: the object)."""
        node_id = node_id or self.object_id()
        if node_id is None:
            return
        values = self._clamped(values, node_id)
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

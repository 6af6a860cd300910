"""The viewer: the composite or any port, pan and zoom at any image size,
exposure, channel choice and false colour for signed layers; the horizon
line and the object's placement gizmo drawn over the photo, and the mouse
gestures of :mod:`app.placement`.

Navigation as in Nuke and Natron: wheel zooms about the cursor, middle-drag
or Alt-drag pans, F fits, H shows 1:1.  While the pointer is over the
picture the gestures are listed in a small overlay, in the status bar
(:attr:`ViewerCanvas.status_hint`) and in the tooltip (:func:`gesture_lines`).

Size: the canvas and its tool bar are one widget pair that share the picture, the readout and the overlay state.
"""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QColor, QFont, QImage, QKeySequence, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QHBoxLayout, QLabel, QSlider, QToolButton,
                               QVBoxLayout, QWidget)

from . import scene, theme
from .display import (FrameEncoder, channel_choices, describe, layer_array, pick_channel,
                      shrink_picture, stack_layers, to_rgb8)
from .display_reduce import ReducedFrames
from .placement import GIZMO_RADIUS_MM, PlacementController
from .settings import set_viewer_roi, viewer_roi
from .viewer_roi import HANDLE_TOLERANCE_PX, RoiEditor, RoiPicture, paint_roi, roi_gesture_lines, roi_readout

HORIZON_TOLERANCE_PX = 7.0
#: a press this many screen pixels outside the gizmo ring's line still grabs it
RING_TOLERANCE_PX = 2.0
#: the light handle's drawn radius, and how far from its centre a press grabs it, screen pixels
LIGHT_HANDLE_PX = 7.0
LIGHT_TOLERANCE_PX = 10.0
#: the light handle is drawn at least this far from the object's centre, screen pixels
LIGHT_MIN_DISTANCE_PX = 60.0
#: Shortest time between two graph edits of a placement drag, ms (30 a second at most).
MOVE_INTERVAL_MS = 33
#: Overlay-only repaints (gizmo, horizon, light handle) follow edits at most this often, ms; a
#: new picture's repaint draws them too and takes the place of a pending one.
OVERLAY_INTERVAL_MS = 40
#: Pictures of more pixels than this are converted for display at the size they are shown at
#: when that is at most :data:`DISPLAY_REDUCED_MAX_SCALE` of theirs (ViewerPanel._shown_size):
#: a 1080p or 4K frame in a fitted view, not a drag's proxy frame.
DISPLAY_COPY_MIN_PIXELS = 1_500_000
DISPLAY_REDUCED_MAX_SCALE = 0.9

#: the viewer's mouse gestures (what app/placement.py does), for the hint overlay,
#: the status bar and the tooltip: (gesture, what it does, needs an object / a camera)
GESTURES = (("click", "select the object under the cursor", "object"),
            ("drag", "move the object (it stops at the others, climbs onto one)", "object"),
            ("Ctrl-drag", "rotate it", "object"),
            ("Shift-drag", "scale it", "object"),
            ("drag the horizon", "camera pitch", "camera"),
            ("drag the sun handle", "turn the light (the shadows turn round the object)", "light"),
            ("Ctrl+Shift-drag along a real shadow", "turn the light to cast the object's that way", "light"),
            ("drag a real box's outline", "slide the box (Ctrl turns, Shift scales it)", "box"),
            ("wheel · middle-drag", "zoom · pan  (F fit, H 1:1)", ""))


def gesture_lines(placement: PlacementController | None = None) -> list[str]:
    """The gestures as ``"Ctrl-drag = rotate it"`` lines; with a placement
    controller, only those that do something in its graph."""
    has = {"": True, "object": True, "camera": True, "box": True, "light": True}
    if placement is not None:
        from . import scene
        has = {"": True, "object": placement.active(), "camera": placement.camera() is not None,
               "box": placement.camera() is not None and bool(scene.real_boxes(placement.doc.graph)),
               "light": placement.active() and placement.light_azimuth() is not None}
    return [f"{g} = {what}" for g, what, need in GESTURES if has[need]]


def _pixel(camera, x: float, y: float, z: float, width: int, height: int) -> tuple[float, float] | None:
    """Pixel of world point ``(x, y, z)``, or None behind the camera."""
    px, depth = camera.world_to_pixel(np.array([x, y, z]), width, height)
    return (float(px[0]), float(px[1])) if float(depth) > 0.0 else None


class ViewerCanvas(QWidget):
    """Draws one picture with overlays; mouse gestures go to the placement
    controller.  Signals: ``files_dropped(list, QPointF)`` (paths and the
    photo pixel they were dropped on, or None), ``hover(str)`` (pixel readout)."""

    files_dropped = Signal(list, object)
    hover = Signal(str)
    zoom_changed = Signal(float)
    #: ``object_grabbed(node_id)``: a gesture started on the object (the window selects its node)
    object_grabbed = Signal(str)
    #: ``status_hint(text)``: the gesture hint when the pointer enters, ``""`` when it leaves
    status_hint = Signal(str)
    #: ``roi_changed(done)``: the region of interest moved (``done``: its drag ended)
    roi_changed = Signal(bool)

    def __init__(self, placement: PlacementController, parent=None) -> None:
        super().__init__(parent)
        self.placement = placement
        self.setMouseTracking(True)
        self.setAcceptDrops(True)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMinimumSize(320, 200)
        self.array: np.ndarray | None = None     # float (H, W, C) being shown
        self.rgb8: np.ndarray | None = None
        self.proxy = 1                           # the picture is at 1/proxy of image_size()
        #: the full-resolution layout (W, H) when the picture is a copy reduced to the size it is
        #: shown at (a large photo in a fitted view, ViewerPanel.refresh); None: ``rgb8`` × proxy
        self.layout: tuple[int, int] | None = None
        self.qimage: QImage | None = None
        self.zoom = 1.0
        self.offset = QPointF(0, 0)
        self.fit_mode = True
        self.message = "No image — open a photo (Ctrl+Shift+O) or drop one here"
        self.error: str | None = None
        self.caption = ""
        self.show_overlays = True
        self.photo_size: tuple[int, int] | None = None
        self._pan_from: QPointF | None = None
        self._picture_serial = 0
        self._scaled_key = None
        self._scaled: QImage | None = None
        # overlay-only repaints (gizmo, horizon) follow edits at most at 25 Hz: every
        # repaint is Python work on the GUI thread that holds the GIL the worker needs
        self._overlay_timer = QTimer(self)
        self._overlay_timer.setSingleShot(True)
        self._overlay_timer.setInterval(OVERLAY_INTERVAL_MS)
        self._overlay_timer.timeout.connect(self.update)
        # a placement drag's mouse moves edit the graph at most MOVE_INTERVAL_MS apart: the first
        # at once, the newest of those in between when the interval ends (each edit picks,
        # slides, edits the graph and repaints: at 60 moves a second, half a core beside the
        # worker, whose frames come 15-25 times a second and take only the newest position)
        self._pending_move: tuple[float, float] | None = None
        self._move_timer = QTimer(self)
        self._move_timer.setSingleShot(True)
        self._move_timer.setInterval(MOVE_INTERVAL_MS)
        self._move_timer.timeout.connect(self._apply_pending_move)
        self.setCursor(Qt.CursorShape.CrossCursor)
        self.pointer_inside = False
        self.roi = RoiEditor()                   # the region of interest (app/viewer_roi.py)
        self.setToolTip("<b>Viewer gestures</b><br>" + "<br>".join(gesture_lines()))

    def gesture_hint(self) -> str:
        """One line for the status bar: the gestures that work on this graph."""
        return "Viewer: " + " · ".join(self.gesture_lines())

    def gesture_lines(self) -> list[str]:
        """:func:`gesture_lines` of this graph, and the ROI's while it is on."""
        return gesture_lines(self.placement) + roi_gesture_lines(self.roi)

    def enterEvent(self, event) -> None:  # noqa: N802
        self.pointer_inside = True
        self.status_hint.emit(self.gesture_hint())
        self.update()
        super().enterEvent(event)

    def leaveEvent(self, event) -> None:  # noqa: N802
        self.pointer_inside = False
        self.status_hint.emit("")
        self.update()
        super().leaveEvent(event)

    # ------------------------------------------------------------- picture
    def set_picture(self, rgb8: np.ndarray | None, array: np.ndarray | None, proxy: int = 1,
                    layout: tuple[int, int] | None = None) -> None:
        """Show an ``(H, W, 3)`` uint8 picture of ``array`` (kept for readouts).

        ``proxy``: the picture is a frame evaluated at 1/proxy of the photo's
        resolution (a drag's proxy frame): it covers the rectangle of the
        full-resolution picture (:meth:`image_size` is the full size), smoothly
        scaled, so zoom, pan and overlays do not move.  ``layout`` (W, H): the
        picture is a reduced copy of a frame of that full-resolution size.
        """
        old = self.image_size()
        self.array, self.rgb8, self.proxy = array, rgb8, max(1, int(proxy))
        self.layout = None if rgb8 is None or layout is None else (int(layout[0]), int(layout[1]))
        if rgb8 is None:
            self.qimage = None
        else:
            h, w = rgb8.shape[:2]
            self.qimage = QImage(rgb8.data, w, h, 3 * w, QImage.Format.Format_RGB888)
        self._picture_serial += 1
        if rgb8 is not None and (self.fit_mode or old is None):
            self.fit()
        self._overlay_timer.stop()        # this repaint draws the overlays as they are now
        self.update()

    def request_overlay_update(self) -> None:
        """Repaint soon (the overlays changed); many requests make one repaint."""
        if not self._overlay_timer.isActive():
            self._overlay_timer.start()

    def image_size(self) -> tuple[int, int] | None:
        """The picture's size in its full-resolution layout (a proxy frame's times its scale)."""
        if self.rgb8 is None:
            return None
        return self.layout or (self.rgb8.shape[1] * self.proxy, self.rgb8.shape[0] * self.proxy)

    def shown_size(self, layout: tuple[int, int]) -> tuple[int, int]:
        """The on-screen size (pixels) of a picture of ``layout`` (W, H): at the fitted zoom in
        fit mode, else at the current zoom."""
        w, h = layout
        zoom = self.zoom
        if self.fit_mode and self.width() >= 2 and self.height() >= 2:
            zoom = max(min((self.width() - 20) / w, (self.height() - 20) / h), 1e-3)
        return max(1, round(w * zoom)), max(1, round(h * zoom))

    def geometry_size(self) -> tuple[int, int] | None:
        """The size the camera geometry is computed at (the photo's, else the picture's)."""
        return self.photo_size or self.image_size()

    # ------------------------------------------------------------- view
    def fit(self) -> None:
        size = self.image_size()
        self.fit_mode = True
        if size is None or self.width() < 2 or self.height() < 2:
            return
        w, h = size
        self.zoom = min((self.width() - 20) / w, (self.height() - 20) / h)
        self.zoom = max(self.zoom, 1e-3)
        self.offset = QPointF((self.width() - w * self.zoom) / 2, (self.height() - h * self.zoom) / 2)
        self.zoom_changed.emit(self.zoom)
        self.update()

    def one_to_one(self) -> None:
        size = self.image_size()
        if size is None:
            return
        self.fit_mode = False
        self.zoom = 1.0
        self.offset = QPointF((self.width() - size[0]) / 2, (self.height() - size[1]) / 2)
        self.zoom_changed.emit(self.zoom)
        self.update()

    def zoom_about(self, factor: float, at: QPointF) -> None:
        new = min(64.0, max(0.01, self.zoom * factor))
        image_pt = (at - self.offset) / self.zoom
        self.zoom = new
        self.offset = at - image_pt * new
        self.fit_mode = False
        self.zoom_changed.emit(self.zoom)
        self.update()

    def to_image(self, p: QPointF) -> QPointF:
        return (p - self.offset) / self.zoom

    def to_widget(self, p: QPointF) -> QPointF:
        return p * self.zoom + self.offset

    def _photo_scale(self) -> tuple[float, float]:
        """Photo pixels per picture pixel (the picture may be a smaller layer)."""
        img, geo = self.image_size(), self.geometry_size()
        if img is None or geo is None:
            return 1.0, 1.0
        return geo[0] / img[0], geo[1] / img[1]

    def widget_to_photo(self, p: QPointF) -> tuple[float, float]:
        q = self.to_image(p)
        sx, sy = self._photo_scale()
        return q.x() * sx, q.y() * sy

    def photo_to_widget(self, col: float, row: float) -> QPointF:
        sx, sy = self._photo_scale()
        return self.to_widget(QPointF(col / sx, row / sy))

    def photo_points_to_widget(self, points) -> list[QPointF]:
        """:meth:`photo_to_widget` of photo pixels ``(N, 2)`` (``[col, row]``), in one pass."""
        sx, sy = self._photo_scale()
        kx, ky, ox, oy = self.zoom / sx, self.zoom / sy, self.offset.x(), self.offset.y()
        return [QPointF(c * kx + ox, r * ky + oy) for c, r in np.asarray(points, np.float64).tolist()]

    def resizeEvent(self, event) -> None:  # noqa: N802
        if self.fit_mode:
            self.fit()
        super().resizeEvent(event)

    # ------------------------------------------------------------- painting
    def paintEvent(self, event) -> None:  # noqa: N802
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(28, 28, 28))
        if self.qimage is None:
            p.setPen(theme.TEXT_DIM)
            p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, self.message)
        else:
            size = self.image_size()
            target = QRectF(self.offset.x(), self.offset.y(), size[0] * self.zoom, size[1] * self.zoom)
            if self.zoom < 1.0 or self.proxy > 1 or self.layout is not None:
                # scale once per picture and zoom: overlay repaints (every
                # mouse move of a drag) then only blit; a proxy frame is scaled
                # smoothly (not as pixels) even when it is enlarged
                key = (self._picture_serial, round(self.zoom, 6))
                if key != self._scaled_key:
                    tw, th = max(1, round(target.width())), max(1, round(target.height()))
                    # Area averaging at non-integer ratios costs 15 ms a frame at
                    # 1280x720 -> 900 px; down to half size bilinear samples every
                    # source pixel and looks the same, at a fifth of the time; below
                    # half, an integer area step first (8 ms -> 1 ms at 1080p).
                    self._scaled_rgb = self.rgb8 if (th, tw) == self.rgb8.shape[:2] else \
                        shrink_picture(self.rgb8, tw, th)
                    self._scaled = QImage(self._scaled_rgb.data, tw, th, 3 * tw, QImage.Format.Format_RGB888)
                    self._scaled_key = key
                p.drawImage(target.topLeft(), self._scaled)
            else:
                p.drawImage(target, self.qimage)
            p.setPen(QPen(QColor(70, 70, 70), 1))
            p.drawRect(target.adjusted(-1, -1, 1, 1))
            if self.show_overlays:
                p.setRenderHint(QPainter.RenderHint.Antialiasing)
                self._draw_horizon(p)
                self._draw_real_boxes(p)
                self._draw_gizmo(p)
                self._draw_light_handle(p)
            self._draw_shadow_line(p)
            paint_roi(p, self)
        self._draw_hud(p)
        p.end()

    def _draw_horizon(self, p: QPainter) -> None:
        cam = self.placement.camera()
        geo = self.geometry_size()
        if cam is None or geo is None:
            return
        key = (self.placement.camera_key, geo)
        if getattr(self, "_horizon_memo", (None,))[0] != key:      # every paint of a drag asks
            self._horizon_memo = (key, cam.horizon_line(*geo))
        line = self._horizon_memo[1]
        if line is None:
            return
        a, b = self.photo_to_widget(*line[0]), self.photo_to_widget(*line[1])
        p.setPen(QPen(QColor(0, 0, 0, 140), 3))
        p.drawLine(a, b)
        pen = QPen(QColor(90, 210, 255), 1.4, Qt.PenStyle.DashLine)
        p.setPen(pen)
        p.drawLine(a, b)
        label = f"horizon · pitch {cam.pitch_deg:.1f}° · drag to set"
        at = a + QPointF(8, -8)
        box = p.fontMetrics().boundingRect(label).adjusted(-4, -2, 4, 2).translated(at.toPoint())
        p.fillRect(box, QColor(0, 0, 0, 150))
        p.setPen(QColor(150, 225, 255))
        p.drawText(at, label)

    def _draw_real_boxes(self, p: QPainter) -> None:
        """The outline of every Real Box of the scene (they are never drawn in the composite)."""
        from . import scene
        cam = self.placement.camera()
        geo = self.geometry_size()
        boxes = scene.real_boxes(self.placement.doc.graph) if cam is not None and geo is not None else []
        for box in boxes:
            v, _ = box.world_triangles()
            pts = [_pixel(cam, *map(float, corner), *geo) for corner in v]
            edges = box.object.edges.tolist()
            for pen in (QPen(QColor(0, 0, 0, 140), 3), QPen(QColor(120, 230, 140), 1.2, Qt.PenStyle.DashLine)):
                p.setPen(pen)
                for a, b in edges:
                    if pts[a] is not None and pts[b] is not None:
                        p.drawLine(self.photo_to_widget(*pts[a]), self.photo_to_widget(*pts[b]))
            tops = [q for q, corner in zip(pts, v) if q is not None and corner[2] > 0]
            if tops:
                at = self.photo_to_widget(*min(tops, key=lambda q: q[1])) + QPointF(4, -6)
                p.setPen(QColor(150, 240, 165))
                p.drawText(at, f"real box: {box.name}")

    def _draw_gizmo(self, p: QPainter) -> None:
        pos = self.placement.object_position()
        cam = self.placement.camera()
        geo = self.geometry_size()
        if pos is None or cam is None or geo is None:
            return
        x, y, yaw, s = pos
        ring = self.placement.gizmo_ring(*geo)    # the polygon the press hit test uses
        if ring is None:
            return
        poly = QPolygonF(self.photo_points_to_widget(ring))
        active = self.placement.mode in ("slide", "rotate", "scale")     # the object is being moved
        colour = theme.ACCENT if active else QColor(242, 143, 28, 170)
        p.setPen(QPen(QColor(0, 0, 0, 120), 3))
        p.drawPolygon(poly)
        p.setPen(QPen(colour, 1.6))
        p.drawPolygon(poly)
        t = math.radians(yaw)
        z = self.placement.object_height()     # the ring, its centre and its tip at the object's base
        key = (pos, z, self.placement.camera_key, geo)
        if getattr(self, "_gizmo_memo", (None,))[0] != key:        # every paint of a drag asks
            self._gizmo_memo = (key, [_pixel(cam, px, py, z, *geo) for px, py in
                                      ((x, y), (x + GIZMO_RADIUS_MM * s * math.sin(t),
                                                y - GIZMO_RADIUS_MM * s * math.cos(t)))])
        centre, tip = self._gizmo_memo[1]
        if centre is None:
            return
        c = self.photo_to_widget(*centre)
        p.drawLine(c - QPointF(6, 0), c + QPointF(6, 0))
        p.drawLine(c - QPointF(0, 6), c + QPointF(0, 6))
        if tip is not None:
            p.setPen(QPen(colour, 2.2))
            p.drawLine(c, self.photo_to_widget(*tip))
        if active:
            p.setPen(QColor(255, 220, 170))
            height = f"  z {z:.0f}" if z else ""
            p.drawText(c + QPointF(10, 18), f"x {x:.0f}  y {y:.0f}{height} mm  yaw {yaw:.0f}°  ×{s:.2f}")

    def _draw_light_handle(self, p: QPainter) -> None:
        """The sun the light handle is: a dashed line from the object's centre, a disc with rays."""
        geo = self.geometry_size()
        pos, cam = self.placement.object_position(), self.placement.camera()
        at = self.placement.light_handle(*geo, self._light_min_px()) if geo is not None and pos is not None else None
        centre = _pixel(cam, pos[0], pos[1], self.placement.object_height(), *geo) if at is not None else None
        if at is None or centre is None:
            return
        sun, c = self.photo_to_widget(*at), self.photo_to_widget(*centre)
        active = self.placement.mode == "light"
        colour = QColor(255, 214, 64) if active else QColor(255, 206, 84, 200)
        p.setPen(QPen(QColor(0, 0, 0, 110), 3, Qt.PenStyle.DashLine))
        p.drawLine(c, sun)
        p.setPen(QPen(colour, 1.4, Qt.PenStyle.DashLine))
        p.drawLine(c, sun)
        r = LIGHT_HANDLE_PX
        p.setPen(QPen(QColor(0, 0, 0, 140), 1.2))
        p.setBrush(colour)
        p.drawEllipse(sun, r * 0.6, r * 0.6)
        p.setPen(QPen(colour, 1.6))
        for k in range(8):
            t = math.pi * k / 4
            d = QPointF(math.cos(t), math.sin(t))
            p.drawLine(sun + d * (r * 0.9), sun + d * (r * 1.5))
        p.setBrush(Qt.BrushStyle.NoBrush)
        if active:
            az = self.placement.light_azimuth()
            yaw = self.doc_light_yaw()
            p.setPen(QColor(255, 230, 160))
            p.drawText(sun + QPointF(12, -10), f"light {az:.0f}°" + (f"  (yaw_deg {yaw:.0f}°)" if yaw is not None
                                                                        else ""))

    def _draw_shadow_line(self, p: QPainter) -> None:
        """A "shadow" gesture's line (drawn even with the overlays off: it is the gesture itself)."""
        line = self.placement.shadow_line if self.placement.mode == "shadow" else None
        if line is None:
            return
        a, b = (self.photo_to_widget(*q) for q in line)
        d = b - a
        length = math.hypot(d.x(), d.y())
        colour = QColor(255, 214, 64)
        for pen in (QPen(QColor(0, 0, 0, 140), 3.5), QPen(colour, 1.8)):
            p.setPen(pen)
            p.drawLine(a, b)
            if length > 8.0:                                # an arrowhead at the shadow's tip
                u = d / length
                n = QPointF(-u.y(), u.x())
                p.drawLine(b, b - u * 10.0 + n * 5.0)
                p.drawLine(b, b - u * 10.0 - n * 5.0)
        p.setPen(QColor(255, 230, 160))
        p.drawText(b + QPointF(10, 16), "shadow: the light comes from the other way")

    def _light_min_px(self) -> float:
        """:data:`LIGHT_MIN_DISTANCE_PX` in photo pixels."""
        return LIGHT_MIN_DISTANCE_PX * self._photo_scale()[0] / self.zoom

    def doc_light_yaw(self) -> float | None:
        """The light node's ``yaw_deg`` (None without a light node the handle turns)."""
        from . import scene
        node_id = scene.light_node(self.placement.doc.graph)
        return None if node_id is None else float(self.placement.doc.graph.nodes[node_id].params["yaw_deg"])

    def _draw_hud(self, p: QPainter) -> None:
        font = QFont(p.font())
        font.setPointSizeF(8.0)
        p.setFont(font)
        if self.pointer_inside and self.show_overlays and self.qimage is not None \
                and self.placement.mode is None and self.roi.part is None:
            self._draw_gestures(p)
        if self.caption:
            p.setPen(QColor(0, 0, 0, 160))
            p.drawText(QPointF(11, 19), self.caption)
            p.setPen(QColor(220, 220, 220))
            p.drawText(QPointF(10, 18), self.caption)
        if self.error:
            box = QRectF(10, self.height() - 58, self.width() - 20, 48)
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QColor(90, 25, 20, 220))
            p.drawRoundedRect(box, 4, 4)
            p.setPen(QColor(255, 190, 180))
            p.drawText(box.adjusted(10, 4, -10, -4), Qt.TextFlag.TextWordWrap | Qt.AlignmentFlag.AlignVCenter,
                       "⚠ " + self.error)

    def gesture_box(self) -> QRectF:
        """Where the gesture overlay goes: bottom left, above the error box."""
        lines = self.gesture_lines()
        fm = self.fontMetrics()
        w = max(fm.horizontalAdvance(t) for t in lines) + 16
        h = fm.height() * len(lines) + 10
        bottom = self.height() - (66 if self.error else 10)
        return QRectF(10, bottom - h, w, h)

    def _draw_gestures(self, p: QPainter) -> None:
        lines = self.gesture_lines()
        box = self.gesture_box()
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(QColor(0, 0, 0, 140))
        p.drawRoundedRect(box, 4, 4)
        p.setPen(QColor(215, 215, 215))
        lh = p.fontMetrics().height()
        for k, text in enumerate(lines):
            p.drawText(QRectF(box.left() + 8, box.top() + 5 + k * lh, box.width() - 8, lh),
                       Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft, text)

    # ------------------------------------------------------------- mouse
    def mousePressEvent(self, event) -> None:  # noqa: N802
        pos = event.position()
        self.setFocus()
        if event.button() == Qt.MouseButton.MiddleButton or (
                event.button() == Qt.MouseButton.LeftButton and event.modifiers() & Qt.KeyboardModifier.AltModifier):
            self._pan_from = pos
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            return
        if event.button() == Qt.MouseButton.LeftButton and self.qimage is not None and self.roi.enabled \
                and self.roi.press(*self.widget_to_photo(pos), self._roi_tolerance(), self.geometry_size()):
            self.update()
            return
        if event.button() == Qt.MouseButton.LeftButton and self.qimage is not None:
            geo = self.geometry_size()
            col, row = self.widget_to_photo(pos)
            sx, _ = self._photo_scale()
            mods = event.modifiers()
            ctrl, shift = (bool(mods & m) for m in (Qt.KeyboardModifier.ControlModifier,
                                                    Qt.KeyboardModifier.ShiftModifier))
            self.placement.press(col, row, *geo, rotate=ctrl and not shift, scale=shift and not ctrl,
                                 shadow_line=ctrl and shift,
                                 horizon_tolerance_px=HORIZON_TOLERANCE_PX * sx / self.zoom,
                                 ring_tolerance_px=RING_TOLERANCE_PX * sx / self.zoom,
                                 # the sun is an overlay: hidden, it is not there to grab
                                 light_tolerance_px=LIGHT_TOLERANCE_PX * sx / self.zoom if self.show_overlays else 0.0,
                                 light_min_px=self._light_min_px())
            if self.placement.mode in ("slide", "rotate", "scale") and self.placement.object_id():
                self.object_grabbed.emit(self.placement.object_id())
            elif self.placement.mode == "box":
                self.object_grabbed.emit(self.placement.grabbed_box())
            elif self.placement.mode in ("light", "shadow"):
                from . import scene
                self.object_grabbed.emit(scene.light_node(self.placement.doc.graph))
            self.update()

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        pos = event.position()
        if self._pan_from is not None:
            self.offset += pos - self._pan_from
            self._pan_from = pos
            self.fit_mode = False
            self.update()
            return
        if self.roi.part is not None:
            self.roi.move(*self.widget_to_photo(pos))
            self.roi_changed.emit(False)
            return
        if self.placement.mode is not None:
            self._pending_move = self.widget_to_photo(pos)
            if not self._move_timer.isActive():
                self._apply_pending_move()
            return
        self._readout(pos)
        cursor = self.roi.cursor(*self.widget_to_photo(pos), self._roi_tolerance()) if self.qimage else None
        if cursor is not None:
            self.setCursor(cursor)
            return
        geo = self.geometry_size()
        if geo is not None and self.show_overlays:
            col, row = self.widget_to_photo(pos)
            sx, _ = self._photo_scale()
            on_line = self.placement.horizon_hit(col, row, *geo, HORIZON_TOLERANCE_PX * sx / self.zoom)
            if not on_line and self.placement.light_hit(col, row, *geo, LIGHT_TOLERANCE_PX * sx / self.zoom,
                                                        self._light_min_px()):
                self.setCursor(Qt.CursorShape.PointingHandCursor)
                return
            on_object = not on_line and (self.placement.gizmo_hit(col, row, *geo, RING_TOLERANCE_PX * sx / self.zoom)
                                         or self.placement.object_at(col, row, *geo) is not None)
            self.setCursor(Qt.CursorShape.SizeVerCursor if on_line else
                           Qt.CursorShape.OpenHandCursor if on_object else Qt.CursorShape.CrossCursor)

    def apply_pending_move(self) -> None:
        """The newest move of a placement drag now, if one is waiting: the evaluation is free and
        has nothing newer to evaluate (:attr:`app.evaluation.EvalService.before_next`).  The
        interval's timer is left as it runs (restarting a running QTimer from that slot made Qt's
        GLib dispatcher deliver its timer events thousands of times a second)."""
        self._apply_pending_move(restart=False)

    def _apply_pending_move(self, restart: bool = True) -> None:
        """The newest move of a placement drag, if one is waiting; then no other for an interval."""
        pending, self._pending_move = self._pending_move, None
        if pending is None or self.placement.mode is None:
            return
        self.placement.move(*pending)
        self.request_overlay_update()
        if restart:
            self._move_timer.start()

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        self._move_timer.stop()
        self._apply_pending_move()       # the drag ends where the mouse was last
        self._move_timer.stop()
        if self._pan_from is not None:
            self._pan_from = None
            self.setCursor(Qt.CursorShape.CrossCursor)
            return
        if self.roi.part is not None:
            self.roi.release()
            self.roi_changed.emit(True)
            self.update()
            return
        self.placement.release()
        self.update()

    def _roi_tolerance(self) -> float:
        """:data:`HANDLE_TOLERANCE_PX` screen pixels in photo pixels."""
        return HANDLE_TOLERANCE_PX * self._photo_scale()[0] / self.zoom

    def wheelEvent(self, event) -> None:  # noqa: N802
        self.zoom_about(1.2 ** (event.angleDelta().y() / 120.0), event.position())

    def _readout(self, pos: QPointF) -> None:
        if self.array is None:
            return
        q = self.to_image(pos) / self.proxy
        col, row = int(math.floor(q.x())), int(math.floor(q.y()))
        h, w = self.array.shape[:2]
        if h == 1 and w == 1:
            col, row = 0, 0
        if 0 <= col < w and 0 <= row < h:
            v = self.array[row, col]
            vals = " ".join(f"{float(x):.4f}" for x in v[:4])
            self.hover.emit(f"x {col} y {row}  [{vals}]" + (" …" if v.shape[0] > 4 else ""))

    # ------------------------------------------------------------- drops
    def dragEnterEvent(self, event) -> None:  # noqa: N802
        if event.mimeData().hasUrls() and any(scene.classify_file(u.toLocalFile()) for u in event.mimeData().urls()):
            event.acceptProposedAction()

    def dragMoveEvent(self, event) -> None:  # noqa: N802
        event.acceptProposedAction()

    def dropEvent(self, event) -> None:  # noqa: N802
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        at = None
        if self.qimage is not None:
            at = self.widget_to_photo(event.position())
        event.acceptProposedAction()
        self.files_dropped.emit(paths, at)


class ViewerPanel(QWidget):
    """The viewer with its tool bar (what is shown, layer, channel, exposure, gamma,
    OpenColorIO display and view, false colour, overlays, fit)."""

    back_to_composite = Signal()
    files_dropped = Signal(list, object)
    #: the port chosen for the A/B wipe, ``(node, port)`` or None
    wipe_changed = Signal(object)

    def __init__(self, placement: PlacementController, parent=None) -> None:
        super().__init__(parent)
        self.canvas = ViewerCanvas(placement)
        self.canvas.files_dropped.connect(self.files_dropped)
        self.value = None
        self.proxy = 1
        self._encoder = FrameEncoder()     # a drag's composites: converted again where they changed
        self._reducer = ReducedFrames()    # the same, for large frames reduced to the size shown
        self.target: tuple[str, str] | None = None
        self.default_target: tuple[str, str] | None = None
        bar = QWidget()
        bar.setObjectName("viewerBar")
        bar.setStyleSheet("#viewerBar { background: #2c2c2c; border-bottom: 1px solid #1a1a1a; }")
        # Two rows (what is shown; how it is shown), as Nuke's viewer has, so the window
        # fits a 1366 px laptop screen beside the panels.
        rows = QVBoxLayout(bar)
        rows.setContentsMargins(6, 3, 6, 3)
        rows.setSpacing(3)
        row, row2 = QHBoxLayout(), QHBoxLayout()
        for r in (row, row2):
            r.setSpacing(6)
            rows.addLayout(r)
        self.target_label = QLabel("—")
        self.target_label.setMinimumWidth(140)
        self.home = QToolButton()
        self.home.setText("Composite")
        self.home.setToolTip("Show the viewer node's image again")
        self.home.clicked.connect(self.back_to_composite)
        self.layer = QComboBox()
        self.layer.setToolTip("Layer of a layer stack")
        self.layer.setMinimumContentsLength(10)
        self.channel = QComboBox()
        self.channel.setToolTip("Channels shown (R, G, B, luminance, single channels)")
        self.exposure = QDoubleSpinBox()
        self.exposure.setRange(-16.0, 16.0)
        self.exposure.setSingleStep(0.25)
        self.exposure.setDecimals(2)
        self.exposure.setPrefix("f/ ")
        self.exposure.setToolTip("Exposure in stops (display only)")
        self.exposure_slider = QSlider(Qt.Orientation.Horizontal)
        self.exposure_slider.setRange(-160, 160)
        self.exposure_slider.setFixedWidth(120)
        self.display = QComboBox()
        self.display.setToolTip("Display (OpenColorIO studio config): how the monitor encodes")
        self.view = QComboBox()
        self.view.setToolTip("View transform: Un-tone-mapped, or an ACES 2.0 tone mapping")
        self.gamma = QDoubleSpinBox()
        self.gamma.setRange(0.2, 5.0)
        self.gamma.setSingleStep(0.1)
        self.gamma.setDecimals(2)
        self.gamma.setValue(1.0)
        self.gamma.setPrefix("γ ")
        self.gamma.setToolTip("Display gamma after the view (display only)")
        self._fill_displays()
        for combo in (self.display, self.view):   # OCIO's names are long; the full name is in the list
            combo.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
            combo.setMinimumContentsLength(12)
        self.wipe = QComboBox()
        self.wipe.setToolTip("A/B wipe: show another port's picture right of the wipe line")
        self.wipe.addItem("no wipe")
        self.wipe.setMinimumContentsLength(10)
        self.wipe_at = QSlider(Qt.Orientation.Horizontal)
        self.wipe_at.setRange(0, 1000)
        self.wipe_at.setValue(500)
        self.wipe_at.setFixedWidth(90)
        self.wipe_at.setToolTip("Where the wipe line is (left: this port, right: the wipe's)")
        self.wipe_value = None
        self.false_colour = QToolButton()
        self.false_colour.setText("± false colour")
        self.false_colour.setCheckable(True)
        self.false_colour.setToolTip("Signed layers: negative blue, positive orange")
        self.overlays = QCheckBox("overlays")
        self.overlays.setChecked(True)
        self.overlays.setToolTip("Horizon line and object gizmo")
        self.roi_button = QToolButton()
        self.roi_button.setText("ROI")
        self.roi_button.setCheckable(True)
        self.roi_button.setToolTip("Region of interest (Alt+W): drag a rectangle over the picture; only its pixels "
                                   "are converted for display, with their min, max and mean below the picture. "
                                   "Drag its edges, corners or centre to adjust it; off shows the whole picture")
        self.roi_label = QLabel("")
        self.roi_label.setObjectName("dim")
        self.roi_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.roi_label.setContentsMargins(6, 1, 6, 1)
        self.roi_label.setVisible(False)
        self.roi_picture = RoiPicture()
        fit = QToolButton()
        fit.setText("Fit")
        fit.setToolTip("Fit the image (F)")
        fit.clicked.connect(self.canvas.fit)
        one = QToolButton()
        one.setText("1:1")
        one.setToolTip("Actual pixels (H)")
        one.clicked.connect(self.canvas.one_to_one)
        self.zoom_label = QLabel("100%")
        self.zoom_label.setObjectName("dim")
        self.zoom_label.setMinimumWidth(44)
        for w in (self.target_label, self.home, self.layer, self.channel, self.wipe, self.wipe_at):
            row.addWidget(w)
        row.addStretch(1)
        for w in (self.zoom_label, fit, one):
            row.addWidget(w)
        for w in (QLabel("exposure"), self.exposure, self.exposure_slider, self.gamma, self.display, self.view,
                  self.false_colour, self.overlays, self.roi_button):
            row2.addWidget(w)
        row2.addStretch(1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(0)
        layout.addWidget(bar)
        layout.addWidget(self.canvas, 1)
        layout.addWidget(self.roi_label)
        self.layer.currentTextChanged.connect(lambda _: self.refresh())
        self.channel.currentTextChanged.connect(lambda _: self.refresh(keep_channels=True))
        self.exposure.valueChanged.connect(self._exposure_changed)
        self.exposure_slider.valueChanged.connect(lambda v: self.exposure.setValue(v / 10.0))
        self.false_colour.toggled.connect(lambda _: self.refresh(keep_channels=True))
        self.display.currentTextChanged.connect(self._display_changed)
        self.view.currentTextChanged.connect(lambda _: self.refresh(keep_channels=True))
        self.gamma.valueChanged.connect(lambda _: self.refresh(keep_channels=True))
        self.wipe.currentTextChanged.connect(lambda _: self.wipe_changed.emit(self.wipe_target()))
        self.wipe_at.valueChanged.connect(lambda _: self.refresh(keep_channels=True))
        self.overlays.toggled.connect(self._overlays)
        self.canvas.zoom_changed.connect(lambda z: self.zoom_label.setText(f"{z * 100:.0f}%"))
        self.canvas.zoom_changed.connect(self._on_zoom)
        self.roi_button.toggled.connect(self._roi_toggled)
        self.canvas.roi_changed.connect(self._roi_edited)
        self.canvas.roi.roi = viewer_roi()[1]
        if viewer_roi()[0]:
            self.roi_button.setChecked(True)
            self.canvas.roi.armed = self.canvas.roi.roi is None
        for keys, slot in (("F", self.canvas.fit), ("H", self.canvas.one_to_one), ("Alt+W", self.roi_button.toggle)):
            act = QAction(self)
            act.setShortcut(QKeySequence(keys))
            act.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            act.triggered.connect(slot)
            self.addAction(act)

    def set_wipe_choices(self, ports: list[str]) -> None:
        """The ports offered for the A/B wipe (``node.port``), keeping the current choice."""
        current = self.wipe.currentText()
        items = ["no wipe"] + list(ports)
        if [self.wipe.itemText(i) for i in range(self.wipe.count())] == items:
            return
        self.wipe.blockSignals(True)
        self.wipe.clear()
        self.wipe.addItems(items)
        self.wipe.setCurrentText(current if current in items else "no wipe")
        self.wipe.blockSignals(False)

    def wipe_target(self) -> tuple[str, str] | None:
        """The wipe's port, or None."""
        text = self.wipe.currentText()
        if not text or text == "no wipe" or "." not in text:
            return None
        node, port = text.rsplit(".", 1)
        return (node, port)

    def set_wipe_value(self, value) -> None:
        """The wipe port's value (shown right of the wipe line with the same display settings)."""
        self.wipe_value = value
        self.refresh(keep_channels=True)

    def _shown_size(self, array: np.ndarray) -> tuple[int, int] | None:
        """The size ``array`` is converted at, reduced in linear light first
        (:class:`app.display_reduce.ReducedFrames`), when it is large (over
        :data:`DISPLAY_COPY_MIN_PIXELS`) and shown at most :data:`DISPLAY_REDUCED_MAX_SCALE` of
        its size with no wipe: a 4K frame in a fitted view costs 8 ms against 47 ms to encode
        it whole and 23 ms to scale its 8-bit picture, and a drag's 1080p frame redoes only the
        shown pixels around the object.  None: convert it as it is."""
        h, w = array.shape[:2]
        if h * w < DISPLAY_COPY_MIN_PIXELS or self.wipe_target() is not None:
            return None
        tw, th = self.canvas.shown_size((w * self.proxy, h * self.proxy))
        if tw > w * DISPLAY_REDUCED_MAX_SCALE or th > h * DISPLAY_REDUCED_MAX_SCALE:
            return None
        return tw, th

    def _on_zoom(self, _zoom: float) -> None:
        """A reduced picture shown larger than it is: convert the frame again at the new size."""
        c = self.canvas
        if c.layout is not None and c.rgb8 is not None:
            tw, th = c.shown_size(c.layout)
            if tw > c.rgb8.shape[1] * 1.05 or th > c.rgb8.shape[0] * 1.05:
                self.refresh(keep_channels=True)

    def _wiped(self, rgb8: np.ndarray, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """``rgb8`` with the wipe port's picture right of the wipe line (a 1 px line marks it);
        with an ROI ``box`` (layer pixels, half-open) only inside it."""
        if self.wipe_target() is None or self.wipe_value is None:
            return rgb8
        other = layer_array(self.wipe_value, None)
        if other is None or other.shape[:2] != rgb8.shape[:2]:
            return rgb8
        h, w = rgb8.shape[:2]
        x0, y0, x1, y1 = box or (0, 0, w, h)
        channel = pick_channel(self.channel.currentText(), channel_choices(other))
        b8 = to_rgb8(other[y0:y1, x0:x1], channel=channel, exposure=self.exposure.value(),
                     false_colour=self.false_colour.isChecked(), display=self.display.currentText(),
                     view=self.view.currentText(), gamma=self.gamma.value())
        x = int(round(self.wipe_at.value() / 1000.0 * w))
        lo = max(x, x0)
        out = rgb8.copy()
        out[y0:y1, lo:x1] = b8[:, lo - x0:]
        if 0 < x < w and x0 <= x - 1 < x1:
            out[y0:y1, x - 1] = (255, 255, 255)
        return np.ascontiguousarray(out)

    # ------------------------------------------------------------- region of interest
    def _roi_toggled(self, on: bool) -> None:
        """The ROI button (Alt+W): on arms a draw and keeps the whole picture, dimmed, around it."""
        self.canvas.roi.set_enabled(on)
        self.roi_picture.reset(self.canvas.rgb8 if on else None)
        self.roi_label.setVisible(on)
        set_viewer_roi(on, self.canvas.roi.roi)
        self.refresh(keep_channels=True)

    def _roi_edited(self, done: bool) -> None:
        """The ROI was dragged (``done``: released, remembered in the settings)."""
        if done:
            set_viewer_roi(self.canvas.roi.enabled, self.canvas.roi.roi)
        self.refresh(keep_channels=True)

    def _roi_photo_size(self, array: np.ndarray) -> tuple[int, int]:
        """The photo's size for ``array`` (the camera's; else the layer's, times the proxy)."""
        return self.canvas.photo_size or (array.shape[1] * self.proxy, array.shape[0] * self.proxy)

    def _roi_readout(self, array: np.ndarray | None) -> None:
        """The ROI's place and its statistics below the picture (:func:`app.viewer_roi.roi_readout`)."""
        if self.canvas.roi.enabled:
            size = None if array is None else self._roi_photo_size(array)
            self.roi_label.setText(roi_readout(self.canvas.roi, array, size))

    def _fill_displays(self) -> None:
        """The studio config's displays and the current one's views; sRGB, un-tone-mapped
        first.  Without OpenColorIO only that pair is offered."""
        from .display import DEFAULT_DISPLAY, DEFAULT_VIEW
        try:
            from renderer.colour_management import displays
            names = list(displays())
        except Exception:  # noqa: BLE001  (no OpenColorIO: the built-in sRGB path only)
            names = [DEFAULT_DISPLAY]
        self.display.blockSignals(True)
        self.display.addItems(names)
        self.display.setCurrentText(DEFAULT_DISPLAY)
        self.display.blockSignals(False)
        self._display_changed(DEFAULT_DISPLAY, refresh=False)
        self.view.setCurrentText(DEFAULT_VIEW)

    def _display_changed(self, display: str, refresh: bool = True) -> None:
        from .display import DEFAULT_VIEW
        try:
            from renderer.colour_management import views
            names = list(views(display))
        except Exception:  # noqa: BLE001
            names = [DEFAULT_VIEW]
        current = self.view.currentText()
        self.view.blockSignals(True)
        self.view.clear()
        self.view.addItems(names)
        self.view.setCurrentText(current if current in names else (DEFAULT_VIEW if DEFAULT_VIEW in names
                                                                    else names[0]))
        self.view.blockSignals(False)
        if refresh:
            self.refresh(keep_channels=True)

    def _exposure_changed(self, v: float) -> None:
        self.exposure_slider.blockSignals(True)
        self.exposure_slider.setValue(int(round(v * 10)))
        self.exposure_slider.blockSignals(False)
        self.refresh(keep_channels=True)

    def _overlays(self, on: bool) -> None:
        self.canvas.show_overlays = on
        self.canvas.update()

    def set_value(self, target: tuple[str, str] | None, value, error: str | None = None, proxy: int = 1) -> None:
        """Show ``value`` (the evaluated ``target`` port), evaluated at 1/``proxy`` resolution."""
        changed_target = target != self.target
        self.target, self.value, self.proxy = target, value, proxy
        name = f"{target[0]}.{target[1]}" if target else "—"
        is_default = target == self.default_target
        self.target_label.setText(("▶ " if is_default else "◆ ") + name)
        self.home.setEnabled(not is_default and self.default_target is not None)
        self.canvas.error = error
        layers = stack_layers(value)
        self.layer.blockSignals(True)
        if layers != [self.layer.itemText(i) for i in range(self.layer.count())]:
            current = self.layer.currentText()
            self.layer.clear()
            self.layer.addItems(layers)
            if current in layers:
                self.layer.setCurrentText(current)
        self.layer.setVisible(bool(layers))
        self.layer.blockSignals(False)
        self.refresh(keep_channels=not changed_target)

    def refresh(self, keep_channels: bool = False) -> None:
        """Convert the current value to a picture with the current settings."""
        value, target = self.value, self.target
        array = layer_array(value, self.layer.currentText() or None)
        name = f"{target[0]}.{target[1]}" if target else ""
        if array is None:
            self.canvas.set_picture(None, None)
            self.canvas.caption = ""
            if value is not None:
                self.canvas.message = f"{name}: {describe(value)} (no picture)"
            elif self.canvas.error is None:
                self.canvas.message = "No image — open a photo (Ctrl+Shift+O) or drop one here"
            else:
                self.canvas.message = ""
            self._roi_readout(None)
            self.canvas.update()
            return
        choices = channel_choices(array)
        current = self.channel.currentText()
        if [self.channel.itemText(i) for i in range(self.channel.count())] != choices:
            self.channel.blockSignals(True)
            self.channel.clear()
            self.channel.addItems(choices)
            if current:
                self.channel.setCurrentText(pick_channel(current, choices))
            self.channel.blockSignals(False)
        channel = self.channel.currentText() or choices[0]
        settings = dict(channel=channel, exposure=self.exposure.value(), false_colour=self.false_colour.isChecked(),
                        display=self.display.currentText(), view=self.view.currentText(), gamma=self.gamma.value())
        if not keep_channels:
            self.roi_picture.reset()       # another port or layer: a new picture around the ROI
        roi, box, layout = self.canvas.roi.active_roi(), None, None
        if roi is None:
            shown = self._shown_size(array)
            if shown is not None:
                layout = (array.shape[1] * self.proxy, array.shape[0] * self.proxy)
                rgb8 = self._reducer.picture(array, *shown, **settings)
            else:
                rgb8 = self._encoder.encode(array, **settings)
        else:
            rgb8, box = self.roi_picture.picture(array, roi, self._roi_photo_size(array), settings, self.proxy)
        if self.proxy == 1 and (roi is None or box is not None):
            rgb8 = self._wiped(rgb8, box)         # a reduced picture has no wipe (_shown_size)
        self.canvas.set_picture(rgb8, array, proxy=self.proxy, layout=layout)
        self._roi_readout(array)
        layer = f" [{self.layer.currentText()}]" if self.layer.isVisible() and self.layer.currentText() else ""
        proxy = f" (proxy 1/{self.proxy})" if self.proxy > 1 else ""
        self.canvas.caption = f"{name}{layer}  {array.shape[1]}×{array.shape[0]}{proxy}  {channel}"

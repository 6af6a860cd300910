"""The viewer's region of interest (issue 17), as in Nuke's viewer.

The ROI button on the viewer's tool bar (or Alt+W) turns it on and arms a
draw: the next left-drag over the picture draws the rectangle (a click
without a drag keeps the one there was).  While it is on, its edges and
corners (and the small square at its centre, which moves it) can be dragged;
every other press goes to the object placement gestures as before.  Turning
it off shows the whole picture again.

The rectangle is kept in photo pixels, ``(x0, y0, x1, y1)`` integers,
half-open, so it stays put through zoom, pan, proxy frames and layers of
another resolution (:func:`app.display_roi.roi_box` maps it to a layer's
pixels).  :class:`RoiEditor` is the geometry and the drag state (no
widgets); :func:`paint_roi` draws it over a :class:`app.viewer.ViewerCanvas`.
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QPainter, QPen

from .display import to_rgb8
from .display_roi import dimmed, format_roi_statistics, roi_box, roi_statistics, to_rgb8_roi

#: a press this many screen pixels from an edge, a corner or the centre grabs it
HANDLE_TOLERANCE_PX = 6.0

_CURSORS = {"l": Qt.CursorShape.SizeHorCursor, "r": Qt.CursorShape.SizeHorCursor,
            "t": Qt.CursorShape.SizeVerCursor, "b": Qt.CursorShape.SizeVerCursor,
            "tl": Qt.CursorShape.SizeFDiagCursor, "br": Qt.CursorShape.SizeFDiagCursor,
            "tr": Qt.CursorShape.SizeBDiagCursor, "bl": Qt.CursorShape.SizeBDiagCursor,
            "move": Qt.CursorShape.SizeAllCursor, "draw": Qt.CursorShape.CrossCursor}


class RoiEditor:
    """The region of interest and its drag gestures, in photo pixels.

    Attributes
    ----------
    enabled : bool
        The ROI is on (the viewer converts only its pixels).
    roi : (x0, y0, x1, y1) int or None
        Photo pixels, half-open; None: none drawn yet.
    armed : bool
        The next left-drag draws a new rectangle (set when it is turned on).
    part : str or None
        What the current drag holds: ``"draw"``, ``"move"``, or the edges
        it moves (``"l"``, ``"tr"``, …); None: no ROI drag.
    """

    def __init__(self) -> None:
        self.enabled = False
        self.roi: tuple[int, int, int, int] | None = None
        self.armed = False
        self.part: str | None = None
        self._start = (0.0, 0.0)
        self._start_roi: tuple[float, float, float, float] | None = None
        self._live: tuple[float, float, float, float] | None = None
        self._bounds = (0, 0)

    def set_enabled(self, on: bool) -> None:
        """Turn the ROI on (arming a draw) or off (it is kept for next time)."""
        self.enabled, self.armed, self.part = bool(on), bool(on), None

    def active_roi(self) -> tuple[float, float, float, float] | None:
        """The rectangle the viewer shows now (the live one during a drag), or None when off."""
        if not self.enabled:
            return None
        return self._live if self.part is not None and self._live is not None else self.roi

    def hit(self, col: float, row: float, tolerance: float) -> str | None:
        """The handle at photo pixel ``(col, row)`` within ``tolerance`` photo pixels:
        ``"move"`` (the centre), an edge or a corner (``"l"``, ``"tr"``, …), or None."""
        if not self.enabled or self.roi is None:
            return None
        x0, y0, x1, y1 = self.roi
        cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        if abs(col - cx) <= tolerance and abs(row - cy) <= tolerance:
            return "move"
        if not (x0 - tolerance <= col <= x1 + tolerance and y0 - tolerance <= row <= y1 + tolerance):
            return None
        v = "t" if abs(row - y0) <= tolerance else "b" if abs(row - y1) <= tolerance else ""
        h = "l" if abs(col - x0) <= tolerance else "r" if abs(col - x1) <= tolerance else ""
        return (v + h) or None

    def press(self, col: float, row: float, tolerance: float, bounds: tuple[int, int]) -> bool:
        """A left press at photo pixel ``(col, row)``; ``bounds`` is the photo's
        ``(W, H)``.  True when the ROI takes it (a handle, or a draw while armed);
        False: it is the placement gestures' press."""
        part = self.hit(col, row, tolerance)
        if part is None and not (self.enabled and self.armed):
            return False
        self.part = part or "draw"
        self._start, self._bounds = (col, row), bounds
        self._start_roi = tuple(map(float, self.roi)) if self.roi else None
        self._live = self._start_roi if part else None
        return True

    def move(self, col: float, row: float) -> None:
        """The pointer of an ROI drag is at photo pixel ``(col, row)``."""
        if self.part is None:
            return
        w, h = self._bounds
        col, row = min(max(col, 0.0), float(w)), min(max(row, 0.0), float(h))
        sx, sy = self._start
        if self.part == "draw":
            self._live = (min(sx, col), min(sy, row), max(sx, col), max(sy, row))
            return
        x0, y0, x1, y1 = self._start_roi
        dx, dy = col - sx, row - sy
        if self.part == "move":
            dx = min(max(dx, -x0), w - x1)
            dy = min(max(dy, -y0), h - y1)
            self._live = (x0 + dx, y0 + dy, x1 + dx, y1 + dy)
            return
        x0 += dx if "l" in self.part else 0.0
        x1 += dx if "r" in self.part else 0.0
        y0 += dy if "t" in self.part else 0.0
        y1 += dy if "b" in self.part else 0.0
        self._live = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))

    def release(self) -> bool:
        """End the drag; True when the rectangle changed.  It is rounded to whole
        photo pixels; one narrower or lower than a pixel is dropped (the one
        there was stays), and a draw disarms."""
        part, live = self.part, self._live
        self.part, self._live = None, None
        if part is None:
            return False
        if part == "draw":
            self.armed = False
        if live is None:
            return False
        w, h = self._bounds
        box = (max(0, round(live[0])), max(0, round(live[1])), min(w, round(live[2])), min(h, round(live[3])))
        if box[2] - box[0] < 1 or box[3] - box[1] < 1 or box == self.roi:
            return False
        self.roi = box
        return True

    def cursor(self, col: float, row: float, tolerance: float) -> Qt.CursorShape | None:
        """The cursor over photo pixel ``(col, row)``, None where the ROI has nothing there."""
        part = self.hit(col, row, tolerance)
        if part is None and self.enabled and self.armed:
            part = "draw"
        return _CURSORS.get(part) if part else None


class RoiPicture:
    """The viewer's picture while an ROI is on: the last full frame, dimmed,
    around the ROI's pixels converted with the current settings."""

    def __init__(self) -> None:
        self.base: np.ndarray | None = None       # (H, W, 3) uint8, dimmed
        self._sized: np.ndarray | None = None     # the base at another layer's size

    def reset(self, rgb8: np.ndarray | None = None) -> None:
        """Take ``rgb8`` (the full picture shown now) as the picture around the
        ROI; None: convert the next layer once, in full."""
        self.base, self._sized = (None if rgb8 is None else dimmed(rgb8)), None

    def outside(self, array: np.ndarray, settings: dict, proxy: int = 1) -> np.ndarray:
        """The dimmed picture at ``array``'s size: the base, scaled to a proxy
        frame (``proxy`` > 1); a full frame of another size (another photo) is
        converted once, in full, as the new base."""
        h, w = array.shape[:2]
        if self.base is not None and self.base.shape[:2] != (h, w) and proxy == 1:
            self.base = None
        if self.base is None:
            self.base = dimmed(to_rgb8(array, **settings))
        if self.base.shape[:2] == (h, w):
            return self.base
        if self._sized is None or self._sized.shape[:2] != (h, w):
            import cv2
            self._sized = np.ascontiguousarray(cv2.resize(self.base, (w, h), interpolation=cv2.INTER_AREA))
        return self._sized

    def picture(self, array: np.ndarray, roi, photo_size: tuple[int, int], settings: dict,
                proxy: int = 1) -> tuple[np.ndarray, tuple[int, int, int, int] | None]:
        """``(rgb8, box)``: the picture of ``array`` (``(H, W, C)`` float, linear;
        a frame at 1/``proxy`` resolution) with only the ROI (photo pixels)
        converted by :func:`app.display.to_rgb8` with ``settings``, and the ROI's
        box in ``array``'s pixels (None: the ROI misses it, all dimmed)."""
        box = roi_box(roi, photo_size, array.shape)
        outside = self.outside(array, settings, proxy)
        if box is None:
            return outside.copy(), None
        return to_rgb8_roi(array, box, outside, **settings), box


def roi_gesture_lines(editor: RoiEditor) -> list[str]:
    """The ROI's gestures for the viewer's hint overlay while it is on."""
    if not editor.enabled:
        return []
    if editor.armed:
        return ["drag = draw the region of interest (Alt+W off)"]
    return ["drag the ROI's edges · corners · centre = adjust it (Alt+W off)"]


def roi_readout(editor: RoiEditor, array: np.ndarray | None, photo_size: tuple[int, int] | None) -> str:
    """The viewer's ROI line: where it is (photo pixels) and the min, max and
    mean of ``array``'s linear values in it (:func:`app.display_roi.roi_statistics`)."""
    roi = editor.active_roi()
    if array is None:
        return "ROI"
    if roi is None:
        return "ROI: drag over the picture to draw it"
    stats = roi_statistics(array, roi, photo_size)
    return (f"x {roi[0]:.0f}–{roi[2]:.0f}  y {roi[1]:.0f}–{roi[3]:.0f} (photo px)  "
            + format_roi_statistics(stats))


def paint_roi(p: QPainter, canvas) -> None:
    """Draw the ROI of ``canvas.roi`` (a :class:`RoiEditor`) over the canvas: the
    rectangle, its corner handles, the centre square and its size; while armed
    with none drawn yet, a line saying what to do."""
    editor: RoiEditor = canvas.roi
    roi = editor.active_roi()
    if not editor.enabled:
        return
    if roi is None or editor.armed and editor.part is None:
        text = "ROI: drag over the picture to draw the region of interest (Alt+W: off)"
        at = QPointF(10, 36)
        box = p.fontMetrics().boundingRect(text).adjusted(-4, -2, 4, 2).translated(at.toPoint())
        p.fillRect(box, QColor(0, 0, 0, 150))
        p.setPen(QColor(255, 225, 120))
        p.drawText(at, text)
    if roi is None:
        return
    a, b = canvas.photo_to_widget(roi[0], roi[1]), canvas.photo_to_widget(roi[2], roi[3])
    rect = QRectF(a, b).normalized()
    p.setBrush(Qt.BrushStyle.NoBrush)
    p.setPen(QPen(QColor(0, 0, 0, 150), 3))
    p.drawRect(rect)
    p.setPen(QPen(QColor(255, 225, 120), 1.2, Qt.PenStyle.DashLine))
    p.drawRect(rect)
    p.setPen(QPen(QColor(255, 225, 120), 1.2))
    for corner in (rect.topLeft(), rect.topRight(), rect.bottomLeft(), rect.bottomRight(), rect.center()):
        p.drawRect(QRectF(corner - QPointF(3, 3), corner + QPointF(3, 3)))
    label = f"ROI {round(roi[2] - roi[0])}×{round(roi[3] - roi[1])}"
    p.drawText(rect.topLeft() + QPointF(2, -5), label)

"""A quick mask painter for overriding a mask port (shadow, alpha,
reflection mask): brush, eraser, clear, fill, reset, over the photo.

The mask is a float32 ``(H, W)`` array in [0, 1]; the brush moves pixels
towards its value with a soft edge, the eraser towards 0.  The window saves
the result as a 16-bit greyscale PNG beside the graph (linear values, sRGB
encoded by ``renderer.image_io.write_image`` and decoded back on load, so the
round trip is exact to 16 bits) and references it as a file override.
"""
from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QImage, QPainter, QPen
from PySide6.QtWidgets import (QButtonGroup, QDialog, QDialogButtonBox, QDoubleSpinBox, QHBoxLayout, QLabel,
                               QPushButton, QSlider, QToolButton, QVBoxLayout, QWidget)


def stamp(mask: np.ndarray, col: float, row: float, radius: float, value: float, hardness: float = 0.6) -> None:
    """Paint one soft round dab into ``mask`` in place (centre in pixels,
    radius in pixels, value in [0, 1]; hardness 1 is a hard edge)."""
    h, w = mask.shape
    r = max(radius, 0.5)
    x0, x1 = max(0, int(col - r - 1)), min(w, int(col + r + 2))
    y0, y1 = max(0, int(row - r - 1)), min(h, int(row + r + 2))
    if x0 >= x1 or y0 >= y1:
        return
    ys, xs = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(xs + 0.5 - col, ys + 0.5 - row)
    soft = max(r * (1.0 - hardness), 1e-3)
    weight = np.clip((r - d) / soft, 0.0, 1.0).astype(np.float32)
    region = mask[y0:y1, x0:x1]
    region += (np.float32(value) - region) * weight


def stroke(mask: np.ndarray, a: tuple[float, float], b: tuple[float, float], radius: float, value: float,
           hardness: float = 0.6) -> None:
    """Dabs every quarter radius along the segment from ``a`` to ``b``."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    steps = max(1, int(length / max(radius * 0.25, 0.5)))
    for k in range(steps + 1):
        t = k / steps
        stamp(mask, a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, radius, value, hardness)


class MaskCanvas(QWidget):
    """Shows the background with the mask in red over it; paints with the mouse."""

    def __init__(self, mask: np.ndarray, background: np.ndarray | None, parent=None) -> None:
        super().__init__(parent)
        self.mask = mask
        self.background = background if background is not None else np.full(mask.shape + (3,), 60, np.uint8)
        self.radius = 30.0
        self.hardness = 0.6
        self.value = 1.0
        self.erase = False
        self._last: tuple[float, float] | None = None
        self._cursor: QPointF | None = None
        self.setMouseTracking(True)
        self.setMinimumSize(480, 300)
        self._rebuild()

    def _rebuild(self) -> None:
        m = np.clip(self.mask, 0.0, 1.0)[..., None]
        tint = np.array([255, 60, 40], np.float32)
        rgb = self.background.astype(np.float32) * (1 - 0.6 * m) + tint * (0.6 * m)
        self._rgb = np.ascontiguousarray(rgb.astype(np.uint8))
        h, w = self.mask.shape
        self._image = QImage(self._rgb.data, w, h, 3 * w, QImage.Format.Format_RGB888)
        self.update()

    def _frame(self) -> tuple[float, QPointF]:
        h, w = self.mask.shape
        s = min(self.width() / w, self.height() / h)
        return s, QPointF((self.width() - w * s) / 2, (self.height() - h * s) / 2)

    def to_mask(self, p: QPointF) -> tuple[float, float]:
        s, o = self._frame()
        return ((p.x() - o.x()) / s, (p.y() - o.y()) / s)

    def paint_segment(self, a: tuple[float, float], b: tuple[float, float]) -> None:
        stroke(self.mask, a, b, self.radius, 0.0 if self.erase else self.value, self.hardness)
        self._rebuild()

    def clear(self) -> None:
        self.mask[...] = 0.0
        self._rebuild()

    def fill(self) -> None:
        self.mask[...] = self.value
        self._rebuild()

    def paintEvent(self, event) -> None:  # noqa: N802
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(28, 28, 28))
        s, o = self._frame()
        h, w = self.mask.shape
        p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform)
        p.drawImage(QRectF(o.x(), o.y(), w * s, h * s), self._image)
        if self._cursor is not None:
            p.setRenderHint(QPainter.RenderHint.Antialiasing)
            p.setPen(QPen(QColor(255, 255, 255, 200), 1.2))
            p.drawEllipse(self._cursor, self.radius * s, self.radius * s)
        p.end()

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if event.button() == Qt.MouseButton.LeftButton:
            self._last = self.to_mask(event.position())
            self.paint_segment(self._last, self._last)

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        self._cursor = event.position()
        if self._last is not None and event.buttons() & Qt.MouseButton.LeftButton:
            here = self.to_mask(event.position())
            self.paint_segment(self._last, here)
            self._last = here
        self.update()

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        self._last = None


class MaskPainter(QDialog):
    """Paint a mask; ``mask`` holds the result when the dialog is accepted."""

    def __init__(self, title: str, mask: np.ndarray, background: np.ndarray | None, parent=None) -> None:
        super().__init__(parent)
        self.setWindowTitle(title)
        self.initial = mask.astype(np.float32).copy()
        self.mask = self.initial.copy()
        self.canvas = MaskCanvas(self.mask, background)
        tools = QHBoxLayout()
        group = QButtonGroup(self)
        self.brush_button = QToolButton()
        self.brush_button.setText("Brush (B)")
        self.brush_button.setShortcut("B")
        self.eraser_button = QToolButton()
        self.eraser_button.setText("Eraser (E)")
        self.eraser_button.setShortcut("E")
        for b in (self.brush_button, self.eraser_button):
            b.setCheckable(True)
            group.addButton(b)
            tools.addWidget(b)
        self.brush_button.setChecked(True)
        group.buttonToggled.connect(lambda *_: setattr(self.canvas, "erase", self.eraser_button.isChecked()))
        size = QSlider(Qt.Orientation.Horizontal)
        size.setRange(1, 400)
        size.setValue(int(self.canvas.radius))
        size.setFixedWidth(140)
        size.valueChanged.connect(lambda v: setattr(self.canvas, "radius", float(v)))
        hard = QSlider(Qt.Orientation.Horizontal)
        hard.setRange(0, 100)
        hard.setValue(int(self.canvas.hardness * 100))
        hard.setFixedWidth(90)
        hard.valueChanged.connect(lambda v: setattr(self.canvas, "hardness", v / 100.0))
        value = QDoubleSpinBox()
        value.setRange(0.0, 1.0)
        value.setSingleStep(0.05)
        value.setValue(1.0)
        value.valueChanged.connect(lambda v: setattr(self.canvas, "value", float(v)))
        for w in (QLabel("size"), size, QLabel("hardness"), hard, QLabel("value"), value):
            tools.addWidget(w)
        for text, slot in (("Clear", self.canvas.clear), ("Fill", self.canvas.fill), ("Reset", self.reset)):
            b = QPushButton(text)
            b.clicked.connect(slot)
            tools.addWidget(b)
        tools.addStretch(1)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addLayout(tools)
        layout.addWidget(self.canvas, 1)
        layout.addWidget(buttons)
        self.resize(980, 640)

    def reset(self) -> None:
        self.mask[...] = self.initial
        self.canvas._rebuild()

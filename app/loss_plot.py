"""A live loss curve (QPainter; no plotting library in the app)."""
from __future__ import annotations

import math

from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QWidget

from . import theme


class LossPlot(QWidget):
    """Loss against step, log scale on the loss axis when it spans more than
    a factor of 10."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.values: list[float] = []
        self.setMinimumHeight(180)

    def clear(self) -> None:
        self.values = []
        self.update()

    def add(self, value: float) -> None:
        if math.isfinite(value):
            self.values.append(float(value))
            self.update()

    def set_values(self, values: list[float]) -> None:
        self.values = [float(v) for v in values if math.isfinite(v)]
        self.update()

    def paintEvent(self, event) -> None:  # noqa: N802
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), QColor(30, 30, 30))
        area = QRectF(54, 12, self.width() - 66, self.height() - 36)
        p.setPen(QPen(QColor(70, 70, 70), 1))
        p.drawRect(area)
        if len(self.values) < 2:
            p.setPen(theme.TEXT_DIM)
            p.drawText(area, Qt.AlignmentFlag.AlignCenter, "the loss curve appears here while training runs")
            p.end()
            return
        lo, hi = min(self.values), max(self.values)
        log = lo > 0 and hi / lo > 10
        f = (lambda v: math.log10(v)) if log else (lambda v: v)
        a, b = f(lo), f(hi)
        if b - a < 1e-12:
            a, b = a - 0.5, b + 0.5
        n = len(self.values)
        path = QPainterPath()
        for k, v in enumerate(self.values):
            pt = QPointF(area.left() + area.width() * k / (n - 1), area.bottom() - area.height() * (f(v) - a) / (b - a))
            if k == 0:
                path.moveTo(pt)
            else:
                path.lineTo(pt)
        p.setPen(QPen(theme.ACCENT, 1.6))
        p.drawPath(path)
        p.setPen(theme.TEXT_DIM)
        for frac in (0.0, 0.5, 1.0):
            v = a + (b - a) * frac
            label = f"{10 ** v:.3g}" if log else f"{v:.3g}"
            y = area.bottom() - area.height() * frac
            p.drawText(QRectF(0, y - 8, 50, 16), Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter, label)
        p.drawText(QRectF(area.left(), area.bottom() + 4, area.width(), 16), Qt.AlignmentFlag.AlignCenter,
                   f"step (n = {n}){'  · log scale' if log else ''}  · last {self.values[-1]:.4g}")
        p.end()

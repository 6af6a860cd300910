"""The layer inspector: a thumbnail of every output of every node (from the
worker's last full evaluation), marked when overridden or failed; click to
show the port full size in the viewer, right-click to override it."""
from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QRectF, QSize, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFont, QIcon, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import QListView, QListWidget, QListWidgetItem, QMenu, QVBoxLayout, QWidget, QLabel

from nodes.types import PortType

from . import theme
from .display import describe
from .document import Document
from .evaluation import EvalResult
from .node_items import type_colour

TILE = QSize(128, 84)


def _tile(thumb: np.ndarray | None, port_type: PortType, text: str, overridden: bool, failed: bool) -> QPixmap:
    pm = QPixmap(TILE)
    pm.fill(QColor(30, 30, 30))
    p = QPainter(pm)
    p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform)
    if thumb is not None:
        h, w = thumb.shape[:2]
        img = QImage(np.ascontiguousarray(thumb).data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()
        s = min(TILE.width() / w, TILE.height() / h)
        r = QRectF((TILE.width() - w * s) / 2, (TILE.height() - h * s) / 2, w * s, h * s)
        p.drawImage(r, img)
    else:
        head, _, rest = text.partition("\n")
        font = QFont(p.font())
        font.setPointSizeF(7.5)
        font.setBold(True)
        p.setFont(font)
        p.setPen(type_colour(port_type))
        p.drawText(QRectF(6, 4, TILE.width() - 12, 14), Qt.AlignmentFlag.AlignLeft, head)
        font.setBold(False)
        font.setPointSizeF(6.5)
        p.setFont(font)
        p.setPen(QColor(170, 170, 170))
        p.drawText(QRectF(6, 20, TILE.width() - 12, TILE.height() - 26),
                   Qt.AlignmentFlag.AlignLeft | Qt.TextFlag.TextWordWrap, rest)
    p.fillRect(QRectF(0, TILE.height() - 4, TILE.width(), 4), type_colour(port_type))
    if failed:
        p.setPen(QPen(theme.ERROR, 3))
        p.drawRect(QRectF(1.5, 1.5, TILE.width() - 3, TILE.height() - 3))
    elif overridden:
        p.setPen(QPen(theme.OVERRIDE, 3))
        p.drawRect(QRectF(1.5, 1.5, TILE.width() - 3, TILE.height() - 3))
        p.fillRect(QRectF(TILE.width() - 34, 2, 32, 14), theme.OVERRIDE)
        p.setPen(QColor(30, 20, 0))
        p.drawText(QRectF(TILE.width() - 34, 2, 32, 14), Qt.AlignmentFlag.AlignCenter, "OVR")
    p.end()
    return pm


#: Full results come at most this often into the layer list (seconds).  A viewer drag's frames are
#: not full results, but each step of a parameter held on its spin box's arrow, or of a scrubbed
#: timeline, is one, and each rebuilt the list (a tile and a range a port: 51–63 ms at 1080p).
REBUILD_INTERVAL_S = 0.25


class LayersPanel(QWidget):
    """Signals ``view_requested(node, port)`` and
    ``override_requested(node, port, kind)``."""

    view_requested = Signal(str, str)
    override_requested = Signal(str, str, str)

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.doc = doc
        self.list = QListWidget()
        self.list.setViewMode(QListView.ViewMode.IconMode)
        self.list.setIconSize(TILE)
        self.list.setResizeMode(QListView.ResizeMode.Adjust)
        self.list.setMovement(QListView.Movement.Static)
        self.list.setSpacing(4)
        self.list.setUniformItemSizes(True)
        self.list.setWordWrap(True)
        self.list.setGridSize(QSize(TILE.width() + 12, TILE.height() + 34))
        self.list.setContextMenuPolicy(Qt.ContextMenuPolicy.CustomContextMenu)
        self.list.customContextMenuRequested.connect(self._menu)
        self.list.itemClicked.connect(self._clicked)
        self.hint = QLabel("Thumbnails appear after the first evaluation.  Click one to view it; "
                           "right-click to override it.")
        self.hint.setObjectName("dim")
        self.hint.setWordWrap(True)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(self.hint)
        layout.addWidget(self.list, 1)
        self.items: dict[tuple[str, str], QListWidgetItem] = {}
        self._thumbs: dict[tuple[str, str], np.ndarray | None] = {}
        self._values: dict[tuple[str, str], object] = {}
        self._failed: dict[str, str] = {}
        self._said: dict[tuple[str, str], tuple[object, str]] = {}    # port -> (value, its description)
        # a burst of full results (a parameter stepped, a timeline scrubbed): the list (thumbnails,
        # each layer's range) is rebuilt at once for the first, then at most REBUILD_INTERVAL_S apart
        self._rebuilt_at = -1e9
        self._rebuild_timer = QTimer(self)
        self._rebuild_timer.setSingleShot(True)
        self._rebuild_timer.timeout.connect(self.rebuild)
        doc.graph_event.connect(self._on_event)
        doc.graph_replaced.connect(self._clear)

    def _clear(self) -> None:
        self._thumbs, self._values, self._failed, self._said = {}, {}, {}, {}
        self.rebuild()

    def _on_event(self, event) -> None:
        if event.kind in ("node_added", "node_removed", "override_changed"):
            self.rebuild()

    def show_result(self, result: EvalResult) -> None:
        if not result.full:
            return
        self._thumbs.update(result.thumbnails)
        self._values.update(result.values)
        self._failed = dict(result.failed)
        wait = self._rebuilt_at + REBUILD_INTERVAL_S - time.monotonic()
        if wait <= 0.0:
            self.rebuild()
        elif not self._rebuild_timer.isActive():
            self._rebuild_timer.start(max(1, int(wait * 1000.0)))

    def _describe(self, key, value) -> str:
        """:func:`describe` of a port's value, once per value object (a 1080p layer's range
        takes milliseconds to find, and every full result rebuilds the whole list)."""
        if value is None:
            return ""
        known = self._said.get(key)
        if known is not None and known[0] is value:
            return known[1]
        text = describe(value)
        self._said[key] = (value, text)
        return text

    def rebuild(self) -> None:
        self._rebuild_timer.stop()
        self._rebuilt_at = time.monotonic()
        g = self.doc.graph
        selected = self.selected()
        self.list.clear()
        self.items = {}
        for node_id in g.topological_order():
            node = g.nodes[node_id]
            for port in node.schema.outputs:
                key = (node_id, port.name)
                overridden = port.name in node.overrides
                failed = node_id in self._failed
                value = self._values.get(key)
                said = self._describe(key, value)
                text = self._failed.get(node_id, "") if failed else (
                    f"{port.type.value}\n{said}" if value is not None else f"{port.type.value}\n(not evaluated)")
                pm = _tile(self._thumbs.get(key), port.type, text[:140], overridden, failed)
                label = f"{node_id}.{port.name}" + (" ◆" if overridden else "")
                item = QListWidgetItem(QIcon(pm), label)
                item.setData(Qt.ItemDataRole.UserRole, key)
                tip = f"<b>{node_id}.{port.name}</b> ({port.type.value})<br>{port.description}"
                if value is not None:
                    tip += f"<br>{said}"
                if overridden:
                    ov = node.overrides[port.name]
                    tip += f"<br><span style='color:#ffaa28'>overridden by {ov.kind}: {ov.path or ov.value}</span>"
                if failed:
                    tip += f"<br><span style='color:#ff6a5a'>{self._failed[node_id]}</span>"
                item.setToolTip(tip)
                self.list.addItem(item)
                self.items[key] = item
                if key == selected:
                    item.setSelected(True)
        self.hint.setVisible(not self._thumbs)

    def selected(self) -> tuple[str, str] | None:
        items = self.list.selectedItems()
        return tuple(items[0].data(Qt.ItemDataRole.UserRole)) if items else None

    def _clicked(self, item: QListWidgetItem) -> None:
        node_id, port = item.data(Qt.ItemDataRole.UserRole)
        self.view_requested.emit(node_id, port)

    def _menu(self, pos) -> None:
        item = self.list.itemAt(pos)
        if item is None:
            return
        node_id, port = item.data(Qt.ItemDataRole.UserRole)
        node = self.doc.graph.nodes.get(node_id)
        if node is None:
            return
        ptype = node.schema.output(port).type
        menu = QMenu(self)
        menu.addAction("View full size", lambda: self.view_requested.emit(node_id, port))
        menu.addSeparator()
        if ptype in (PortType.IMAGE, PortType.MASK, PortType.STACK):
            menu.addAction("Override from file…", lambda: self.override_requested.emit(node_id, port, "file"))
        if ptype in (PortType.IMAGE, PortType.MASK, PortType.SH, PortType.SH_RGB):
            menu.addAction("Override with a constant…", lambda: self.override_requested.emit(node_id, port, "constant"))
        if ptype == PortType.MASK:
            menu.addAction("Paint a mask…", lambda: self.override_requested.emit(node_id, port, "paint"))
        clear = menu.addAction("Clear override", lambda: self.override_requested.emit(node_id, port, "clear"))
        clear.setEnabled(port in node.overrides)
        menu.exec(self.list.mapToGlobal(pos))

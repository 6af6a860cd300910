"""Graphics items of the node editor: nodes, typed ports and links.

Ports are coloured by type (``nodes.types.TYPE_COLOURS``); a node shows its
last evaluation time or that it came from the cache, its error, its bypass
state (dimmed, crossed like Nuke's disabled nodes), its overridden ports
(an orange diamond and an ``OVR`` badge) and the inputs it needs that are not
connected (a yellow ⚠ badge, the port's label in yellow, the tooltip saying
why: ``nodes.evaluate.missing_inputs``).
"""
from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QBrush, QColor, QFont, QFontMetrics, QPainter, QPainterPath, QPainterPathStroker, QPen, QPolygonF
from PySide6.QtWidgets import QGraphicsEllipseItem, QGraphicsItem, QGraphicsPathItem, QStyle

from nodes.schema import NodeSchema
from nodes.types import TYPE_COLOURS, PortType

from . import theme

NODE_WIDTH = 176.0
HEADER_H = 24.0
ROW_H = 18.0
FOOTER_H = 18.0
PORT_R = 5.5
#: the warning badge of a node with a needed input unconnected
WARNING = QColor(250, 205, 60)


def node_height(schema: NodeSchema) -> float:
    """The height of a node of this type (its rows of ports, header and footer)."""
    rows = max(len(schema.inputs), len(schema.outputs), 1)
    return HEADER_H + rows * ROW_H + 6 + FOOTER_H


def type_colour(t: PortType) -> QColor:
    r, g, b = TYPE_COLOURS.get(t, (255, 255, 255))
    return QColor(r, g, b)


class PortItem(QGraphicsEllipseItem):
    """An input or output port (a child of its :class:`NodeItem`)."""

    def __init__(self, node: "NodeItem", name: str, port_type: PortType, is_output: bool,
                 optional: bool, description: str) -> None:
        super().__init__(-PORT_R, -PORT_R, 2 * PORT_R, 2 * PORT_R, node)
        self.node = node
        self.name = name
        self.port_type = port_type
        self.is_output = is_output
        self.optional = optional
        self.overridden = False
        self.highlight: QColor | None = None
        colour = type_colour(port_type)
        self.setBrush(QBrush(colour.darker(160) if optional and not is_output else colour))
        self.setPen(QPen(QColor(20, 20, 20), 1.2))
        self.setAcceptHoverEvents(True)
        self.setZValue(2)
        direction = "output" if is_output else ("optional input" if optional else "input")
        self.base_tip = f"<b>{node.node_id}.{name}</b> — {port_type.value} {direction}<br>{description}"
        self.setToolTip(self.base_tip)
        self.setCursor(Qt.CursorShape.CrossCursor)

    def scene_anchor(self) -> QPointF:
        return self.scenePos()

    def set_highlight(self, colour: QColor | None) -> None:
        self.highlight = colour
        self.update()

    def hoverEnterEvent(self, event) -> None:  # noqa: N802
        self.setScale(1.35)
        super().hoverEnterEvent(event)

    def hoverLeaveEvent(self, event) -> None:  # noqa: N802
        self.setScale(1.0)
        super().hoverLeaveEvent(event)

    def paint(self, painter: QPainter, option, widget=None) -> None:
        super().paint(painter, option, widget)
        if self.highlight is not None:
            painter.setPen(QPen(self.highlight, 2.2))
            painter.setBrush(Qt.BrushStyle.NoBrush)
            painter.drawEllipse(QPointF(0, 0), PORT_R + 3, PORT_R + 3)


class NodeItem(QGraphicsItem):
    """One node of the graph."""

    def __init__(self, node_id: str, schema: NodeSchema) -> None:
        super().__init__()
        self.node_id = node_id
        self.schema = schema
        self.bypassed = False
        self.error: str | None = None
        self.status = ""          # "12.3 ms", "cache", ""
        self.cached = False
        self.notes: list[str] = []
        self.missing: dict[str, str] = {}   # input port -> why it is needed
        self.links: list[LinkItem] = []
        self.setFlags(QGraphicsItem.GraphicsItemFlag.ItemIsMovable | QGraphicsItem.GraphicsItemFlag.ItemIsSelectable
                      | QGraphicsItem.GraphicsItemFlag.ItemSendsGeometryChanges)
        self.setZValue(1)
        self.setAcceptHoverEvents(True)
        self.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)   # NodeEditor's note
        self.height = node_height(schema)
        self.inputs: dict[str, PortItem] = {}
        self.outputs: dict[str, PortItem] = {}
        for k, p in enumerate(schema.inputs):
            item = PortItem(self, p.name, p.type, False, p.optional, p.description)
            item.setPos(0.0, HEADER_H + 3 + (k + 0.5) * ROW_H)
            self.inputs[p.name] = item
        for k, p in enumerate(schema.outputs):
            item = PortItem(self, p.name, p.type, True, False, p.description)
            item.setPos(NODE_WIDTH, HEADER_H + 3 + (k + 0.5) * ROW_H)
            self.outputs[p.name] = item
        self._update_tooltip()

    # ------------------------------------------------------------- state
    def set_overrides(self, ports: set[str]) -> None:
        for name, item in self.outputs.items():
            item.overridden = name in ports
        self._update_tooltip()
        self.update()

    def set_missing(self, missing: dict[str, str]) -> None:
        """The inputs the node needs that are not connected (port -> why)."""
        if missing != self.missing:
            self.missing = dict(missing)
            for name, port in self.inputs.items():
                why = self.missing.get(name)
                port.setToolTip(port.base_tip + (f"<br><span style='color:#facd3c'>⚠ {why}</span>" if why else ""))
            self._update_tooltip()
            self.update()

    def warning_rect(self) -> QRectF | None:
        """Where the ⚠ badge is drawn (node coordinates), None without one."""
        if not self.missing:
            return None
        right = NODE_WIDTH - 4 - (38 if self.overridden_ports() else 0)
        return QRectF(right - 18, 4, 18, HEADER_H - 8)

    def overridden_ports(self) -> list[str]:
        return [n for n, p in self.outputs.items() if p.overridden]

    def set_bypassed(self, on: bool) -> None:
        self.bypassed = on
        self.update()

    def set_run(self, status: str, cached: bool, error: str | None, notes: list[str] | None = None) -> None:
        self.status, self.cached, self.error = status, cached, error
        self.notes = list(notes or [])
        self._update_tooltip()
        self.update()

    def _update_tooltip(self) -> None:
        s = self.schema
        lines = [f"<b>{self.node_id}</b> — {s.title} (<i>{s.type_id}</i> v{s.version})", s.description]
        if self.error:
            lines.append(f"<span style='color:#ff6a5a'>error: {self.error}</span>")
        for port, why in self.missing.items():
            lines.append(f"<span style='color:#facd3c'>⚠ input '{port}' {why}</span>")
        if self.status:
            lines.append(f"last run: {self.status}")
        for n in self.notes:
            lines.append(f"note: {n}")
        ovr = self.overridden_ports() if self.outputs else []
        if ovr:
            lines.append(f"<span style='color:#ffaa28'>overridden: {', '.join(ovr)}</span>")
        self.setToolTip("<br>".join(lines))

    # ------------------------------------------------------------- geometry
    def boundingRect(self) -> QRectF:  # noqa: N802
        return QRectF(-PORT_R - 4, -4, NODE_WIDTH + 2 * PORT_R + 8, self.height + 10)

    def shape(self) -> QPainterPath:
        path = QPainterPath()
        path.addRoundedRect(QRectF(0, 0, NODE_WIDTH, self.height), 5, 5)
        return path

    def itemChange(self, change, value):  # noqa: N802
        if change == QGraphicsItem.GraphicsItemChange.ItemPositionHasChanged:
            for link in self.links:
                link.update_path()
        return super().itemChange(change, value)

    # ------------------------------------------------------------- painting
    def paint(self, painter: QPainter, option, widget=None) -> None:
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        rect = QRectF(0, 0, NODE_WIDTH, self.height)
        selected = bool(option.state & QStyle.StateFlag.State_Selected)
        # drop shadow
        painter.setPen(Qt.PenStyle.NoPen)
        painter.setBrush(QColor(0, 0, 0, 90))
        painter.drawRoundedRect(rect.translated(3, 4), 5, 5)
        # body and header
        body = QColor(58, 58, 58) if not self.bypassed else QColor(46, 46, 46)
        painter.setBrush(body)
        painter.drawRoundedRect(rect, 5, 5)
        header = QPainterPath()
        header.addRoundedRect(QRectF(0, 0, NODE_WIDTH, HEADER_H), 5, 5)
        header.addRect(QRectF(0, HEADER_H - 6, NODE_WIDTH, 6))
        head_colour = theme.category_colour(self.schema.category)
        if self.bypassed:
            head_colour = head_colour.darker(180)
        painter.fillPath(header.simplified(), head_colour)
        # title
        title_font = QFont(painter.font())
        title_font.setBold(True)
        title_font.setPointSizeF(8.5)
        painter.setFont(title_font)
        painter.setPen(QColor(240, 240, 240) if not self.bypassed else QColor(150, 150, 150))
        fm = QFontMetrics(title_font)
        ovr_w = 34 if self.overridden_ports() else 0
        badge_w = ovr_w + (22 if self.missing else 0)
        title = fm.elidedText(self.node_id, Qt.TextElideMode.ElideRight, int(NODE_WIDTH - 16 - badge_w))
        painter.drawText(QRectF(8, 0, NODE_WIDTH - 16 - badge_w, HEADER_H),
                         Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft, title)
        if ovr_w:
            b = QRectF(NODE_WIDTH - ovr_w - 4, 5, ovr_w, HEADER_H - 10)
            painter.setPen(Qt.PenStyle.NoPen)
            painter.setBrush(theme.OVERRIDE)
            painter.drawRoundedRect(b, 3, 3)
            small = QFont(title_font)
            small.setPointSizeF(6.5)
            painter.setFont(small)
            painter.setPen(QColor(30, 20, 0))
            painter.drawText(b, Qt.AlignmentFlag.AlignCenter, "OVR")
        warn = self.warning_rect()
        if warn is not None:
            painter.setPen(QPen(QColor(40, 30, 0), 1))
            painter.setBrush(WARNING)
            painter.drawPolygon(QPolygonF([QPointF(warn.center().x(), warn.top()), warn.bottomRight(),
                                           warn.bottomLeft()]))
            bang = QFont(title_font)
            bang.setPointSizeF(7.0)
            painter.setFont(bang)
            painter.setPen(QColor(40, 30, 0))
            painter.drawText(warn.adjusted(0, 3, 0, 1), Qt.AlignmentFlag.AlignCenter, "!")
        # port labels
        label_font = QFont(painter.font())
        label_font.setBold(False)
        label_font.setPointSizeF(7.5)
        painter.setFont(label_font)
        for name, item in self.inputs.items():
            painter.setPen(WARNING if name in self.missing else
                           QColor(200, 200, 200) if not item.optional else QColor(150, 150, 150))
            y = item.pos().y()
            painter.drawText(QRectF(12, y - ROW_H / 2, NODE_WIDTH / 2, ROW_H),
                             Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft, name)
        for name, item in self.outputs.items():
            y = item.pos().y()
            text = name
            if item.overridden:
                painter.setPen(theme.OVERRIDE)
                self._diamond(painter, QPointF(NODE_WIDTH - 14, y))
                r = QRectF(NODE_WIDTH / 2 - 22, y - ROW_H / 2, NODE_WIDTH / 2, ROW_H)
            else:
                painter.setPen(QColor(220, 220, 220))
                r = QRectF(NODE_WIDTH / 2 - 12, y - ROW_H / 2, NODE_WIDTH / 2, ROW_H)
            painter.drawText(r, Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignRight, text)
        # footer: last run
        foot = QRectF(8, self.height - FOOTER_H, NODE_WIDTH - 16, FOOTER_H - 2)
        painter.setPen(QPen(QColor(75, 75, 75), 1))
        painter.drawLine(QPointF(4, self.height - FOOTER_H), QPointF(NODE_WIDTH - 4, self.height - FOOTER_H))
        if self.error:
            painter.setPen(theme.ERROR)
            text = QFontMetrics(label_font).elidedText("⚠ " + self.error, Qt.TextElideMode.ElideRight, int(foot.width()))
        elif self.status:
            painter.setPen(QColor(120, 170, 230) if self.cached else theme.OK)
            text = ("◌ " if self.cached else "● ") + self.status
        else:
            painter.setPen(theme.TEXT_DIM)
            text = self.schema.title
        painter.drawText(foot, Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft, text)
        if self.bypassed:
            painter.setPen(QPen(theme.ACCENT, 2.5))
            painter.drawLine(QPointF(6, self.height - 4), QPointF(NODE_WIDTH - 6, 4))
        # outline
        if self.error:
            painter.setPen(QPen(theme.ERROR, 2.2))
        elif selected:
            painter.setPen(QPen(theme.ACCENT, 2.2))
        else:
            painter.setPen(QPen(QColor(22, 22, 22), 1.2))
        painter.setBrush(Qt.BrushStyle.NoBrush)
        painter.drawRoundedRect(rect, 5, 5)

    @staticmethod
    def _diamond(painter: QPainter, c: QPointF, r: float = 4.0) -> None:
        painter.save()
        painter.setBrush(theme.OVERRIDE)
        painter.setPen(Qt.PenStyle.NoPen)
        painter.drawPolygon(QPolygonF([c + QPointF(0, -r), c + QPointF(r, 0), c + QPointF(0, r), c + QPointF(-r, 0)]))
        painter.restore()


def link_path(a: QPointF, b: QPointF) -> QPainterPath:
    """A horizontal-tangent cubic from an output at ``a`` to an input at ``b``."""
    path = QPainterPath(a)
    dx = max(40.0, abs(b.x() - a.x()) * 0.5)
    path.cubicTo(a + QPointF(dx, 0), b - QPointF(dx, 0), b)
    return path


class LinkItem(QGraphicsPathItem):
    """A link from an output port to an input port."""

    def __init__(self, src: PortItem, dst: PortItem) -> None:
        super().__init__()
        self.src, self.dst = src, dst
        self.colour = type_colour(src.port_type)
        self.setFlags(QGraphicsItem.GraphicsItemFlag.ItemIsSelectable)
        self.setZValue(0)
        self.setToolTip(f"{src.node.node_id}.{src.name} → {dst.node.node_id}.{dst.name} ({src.port_type.value})")
        src.node.links.append(self)
        dst.node.links.append(self)
        self.update_path()

    @property
    def key(self) -> tuple[str, str]:
        return (self.dst.node.node_id, self.dst.name)

    def detach(self) -> None:
        for node in (self.src.node, self.dst.node):
            if self in node.links:
                node.links.remove(self)

    def update_path(self) -> None:
        self.setPath(link_path(self.src.scene_anchor(), self.dst.scene_anchor()))

    def shape(self) -> QPainterPath:
        stroker = QPainterPathStroker()
        stroker.setWidth(10)
        return stroker.createStroke(self.path())

    def paint(self, painter: QPainter, option, widget=None) -> None:
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        selected = bool(option.state & QStyle.StateFlag.State_Selected)
        colour = theme.ACCENT if selected else self.colour
        if self.dst.node.bypassed or self.src.node.bypassed:
            colour = colour.darker(150)
        painter.setPen(QPen(colour, 3.0 if selected else 2.0))
        painter.setBrush(Qt.BrushStyle.NoBrush)
        painter.drawPath(self.path())

"""The node editor: a ``QGraphicsScene`` view of the document's graph.

It listens to the engine's events (through :class:`~app.document.Document`)
and edits only through undo commands.  Compositor conventions: Tab or
Shift+A add a node (searchable), F frames all, D bypasses, Delete removes,
Ctrl+D duplicates, middle-drag or Alt-drag pans, the wheel zooms, dragging
from a port draws a link (an incompatible or cyclic link is refused with a
tooltip saying why), dragging a connected input picks its link up, clicking
an output port shows it in the viewer.

Size: one QGraphicsView of the graph with its mouse gestures, which share the scene's items.
"""
from __future__ import annotations

from PySide6.QtCore import QPoint, QPointF, QRectF, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QColor, QKeySequence, QPainter, QPen
from PySide6.QtWidgets import QGraphicsPathItem, QGraphicsScene, QGraphicsView, QMenu, QToolTip

from nodes.evaluate import NodeRun, missing_inputs
from nodes.registry import get_schema

from . import theme
from .add_node_popup import AddNodePopup
from .commands import (AddNodesCommand, ConnectCommand, DisconnectCommand, NodeSpec, RemoveNodesCommand,
                       SetBypassCommand, SetUiCommand, duplicate_specs)
from .document import Document
from .node_items import NODE_WIDTH, LinkItem, NodeItem, PortItem, link_path, node_height, type_colour

#: the gap kept around a new node (scene units)
NODE_GAP = 20.0
#: Shortest time between two showings of the nodes' run times, ms (a drag's frames come faster).
RUNS_INTERVAL_MS = 250


class NodeScene(QGraphicsScene):
    """The scene, with a Natron-like grid."""

    def drawBackground(self, painter: QPainter, rect: QRectF) -> None:  # noqa: N802
        painter.fillRect(rect, QColor(38, 38, 38))
        for step, colour in ((20, QColor(44, 44, 44)), (100, QColor(52, 52, 52))):
            painter.setPen(QPen(colour, 0))
            left = int(rect.left()) - int(rect.left()) % step
            top = int(rect.top()) - int(rect.top()) % step
            x = left
            while x < rect.right():
                painter.drawLine(QPointF(x, rect.top()), QPointF(x, rect.bottom()))
                x += step
            y = top
            while y < rect.bottom():
                painter.drawLine(QPointF(rect.left(), y), QPointF(rect.right(), y))
                y += step


class NodeEditor(QGraphicsView):
    """Signals: ``selection_changed(list)`` (node ids), ``view_port(str, str)``
    (an output port was clicked), ``message(str)`` (for the status bar)."""

    selection_changed = Signal(list)
    view_port = Signal(str, str)
    message = Signal(str)

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.doc = doc
        self.scene_ = NodeScene(self)
        self.scene_.setSceneRect(QRectF(-20000, -20000, 40000, 40000))
        self.setScene(self.scene_)
        self.setRenderHints(QPainter.RenderHint.Antialiasing | QPainter.RenderHint.TextAntialiasing)
        self.setViewportUpdateMode(QGraphicsView.ViewportUpdateMode.FullViewportUpdate)
        # Every update repaints the whole view (the run badges, 4 times a second while dragging):
        # the grid, drawn line by line in Python, is kept as a picture and redrawn only when the
        # view scrolls or zooms, and each node's picture until the node itself changes.
        self.setCacheMode(QGraphicsView.CacheModeFlag.CacheBackground)
        self.setDragMode(QGraphicsView.DragMode.RubberBandDrag)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.nodes: dict[str, NodeItem] = {}
        self.links: dict[tuple[str, str], LinkItem] = {}
        self.last_refusal: str | None = None
        self._drag_link: QGraphicsPathItem | None = None
        self._drag_from: PortItem | None = None
        self._drag_detached: tuple[str, str] | None = None   # (dst, dport) picked up
        self._drag_start = QPoint()
        self._hover_port: PortItem | None = None
        self._pan_from: QPoint | None = None
        self._press_positions: dict[str, QPointF] = {}
        self.popup = AddNodePopup(self, self._add_chosen)
        self._add_at = QPointF(0, 0)
        self._framed_once = False
        # nodes' run times shown at most RUNS_INTERVAL_MS apart (a drag's 15-25 frames a second
        # would repaint every node that ran, each time); failures show at once
        self._runs_shown_at = 0.0
        self._runs_pending: tuple | None = None
        self._runs_timer = QTimer(self)
        self._runs_timer.setSingleShot(True)
        self._runs_timer.timeout.connect(self._show_pending_runs)
        self.scene_.selectionChanged.connect(self._selection_changed)
        doc.graph_replaced.connect(self.rebuild)
        doc.graph_event.connect(self._on_event)
        self.actions_: dict[str, QAction] = {}
        for name, text, keys, slot in (
                ("add", "Add Node…", ["Tab", "Shift+A"], self.open_add_menu),
                ("frame", "Frame All", ["F"], self.frame_all),
                ("bypass", "Disable / Bypass", ["D"], self.toggle_bypass),
                ("delete", "Delete", [QKeySequence.StandardKey.Delete, "Backspace"], self.delete_selected),
                ("duplicate", "Duplicate", ["Ctrl+D"], self.duplicate_selected),
                ("select_all", "Select All Nodes", ["Ctrl+A"], self.select_all)):
            act = QAction(text, self)
            act.setShortcuts([QKeySequence(k) if isinstance(k, str) else QKeySequence(k) for k in keys])
            act.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            act.triggered.connect(slot)
            self.addAction(act)
            self.actions_[name] = act
        self.rebuild()

    # ------------------------------------------------------------- sync
    def rebuild(self) -> None:
        """Throw away every item and draw the graph again."""
        self.scene_.clear()
        self.nodes.clear()
        self.links.clear()
        self.sync()
        self.frame_all()
        QTimer.singleShot(0, self.frame_all)

    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        if not self._framed_once:
            self._framed_once = True
            QTimer.singleShot(0, self.frame_all)

    def _auto_layout(self) -> dict[str, QPointF]:
        """Columns by depth (sources left), nodes stacked in each column."""
        g = self.doc.graph
        depth: dict[str, int] = {}
        order = g.topological_order()
        for n in order:
            ins = [src for src, _ in g.inputs_of(n).values()]
            depth[n] = 1 + max((depth[s] for s in ins), default=-1)
        heights: dict[int, float] = {}
        out = {}
        for n in order:
            d = depth[n]
            out[n] = QPointF(d * (NODE_WIDTH + 70), heights.get(d, 0.0))
            rows = max(len(g.nodes[n].schema.inputs), len(g.nodes[n].schema.outputs), 1)
            heights[d] = heights.get(d, 0.0) + rows * 18 + 90
        return out

    def sync(self) -> None:
        """Make the items match the graph (nodes, links, positions, state)."""
        g = self.doc.graph
        for node_id in [n for n in self.nodes if n not in g.nodes]:
            item = self.nodes.pop(node_id)
            self.scene_.removeItem(item)
        positions = g.ui.get("positions", {}) if isinstance(g.ui.get("positions"), dict) else {}
        auto = None
        for node_id, node in g.nodes.items():
            item = self.nodes.get(node_id)
            if item is None:
                item = NodeItem(node_id, node.schema)
                self.scene_.addItem(item)
                self.nodes[node_id] = item
                if node_id not in positions:
                    auto = auto or self._auto_layout()
                    item.setPos(auto.get(node_id, QPointF(0, 0)))
            if node_id in positions:
                try:
                    x, y = positions[node_id]
                    p = QPointF(float(x), float(y))
                    if item.pos() != p:
                        item.setPos(p)
                except (TypeError, ValueError):
                    pass
            item.set_bypassed(node.bypass)
            item.set_overrides(set(node.overrides))
            item.set_missing(missing_inputs(g, node_id))
        wanted = {(dst, dport): src for (dst, dport), src in g.links.items()}
        for key in [k for k, link in self.links.items()
                    if k not in wanted or (link.src.node.node_id, link.src.name) != wanted[k]
                    or link.src.node is not self.nodes.get(link.src.node.node_id)
                    or link.dst.node is not self.nodes.get(k[0])]:
            link = self.links.pop(key)
            link.detach()
            self.scene_.removeItem(link)
        for (dst, dport), (src, sport) in wanted.items():
            if (dst, dport) in self.links:
                continue
            try:
                a = self.nodes[src].outputs[sport]
                b = self.nodes[dst].inputs[dport]
            except KeyError:
                continue
            link = LinkItem(a, b)
            self.scene_.addItem(link)
            self.links[(dst, dport)] = link
        for link in self.links.values():
            link.update_path()

    def _on_event(self, event) -> None:
        if event.kind in ("param_changed", "output_changed", "node_failed"):
            return
        self.sync()

    def item_positions(self) -> dict[str, tuple[float, float]]:
        return {n: (item.pos().x(), item.pos().y()) for n, item in self.nodes.items()}

    # ------------------------------------------------------------- results
    def show_runs(self, runs: dict[str, NodeRun], failed: dict[str, str], evaluated_all: bool) -> None:
        """Show each node's last run (time or cache) and its error: at once when a node failed, a
        failure cleared or the last showing was :data:`RUNS_INTERVAL_MS` ago, else the newest
        runs when that interval ends."""
        import time
        self._runs_pending = (runs, failed, evaluated_all)
        now = time.monotonic()
        errors = bool(failed) or any(r.error for r in runs.values()) or any(i.error for i in self.nodes.values())
        wait_ms = RUNS_INTERVAL_MS - (now - self._runs_shown_at) * 1000.0
        if errors or wait_ms <= 0.0:
            self._show_pending_runs()
        elif not self._runs_timer.isActive():
            self._runs_timer.start(max(1, int(wait_ms)))

    def _show_pending_runs(self) -> None:
        import time
        self._runs_timer.stop()
        pending, self._runs_pending = self._runs_pending, None
        if pending is None:
            return
        self._runs_shown_at = time.monotonic()
        runs, failed, evaluated_all = pending
        for node_id, item in self.nodes.items():
            if node_id in failed:
                item.set_run("", False, failed[node_id])
            elif node_id in runs:
                r = runs[node_id]
                if r.error:
                    item.set_run("", False, r.error, r.notes)
                else:
                    item.set_run("cache" if r.cached else f"{r.time_ms:.1f} ms", r.cached, None, r.notes)
            elif evaluated_all and item.error:
                item.set_run("", False, None)

    # ------------------------------------------------------------- selection
    def selected_ids(self) -> list[str]:
        return sorted(i.node_id for i in self.scene_.selectedItems() if isinstance(i, NodeItem))

    def select(self, node_ids) -> None:
        self.scene_.clearSelection()
        for n in node_ids:
            if n in self.nodes:
                self.nodes[n].setSelected(True)

    def follow(self, node_id: str) -> None:
        """Select only ``node_id`` (an object grabbed in the viewer), so the
        properties panel follows it; nothing happens when it already is."""
        if node_id in self.nodes and self.selected_ids() != [node_id]:
            self.select([node_id])

    def select_all(self) -> None:
        self.select(list(self.nodes))

    def _selection_changed(self) -> None:
        try:
            self.selection_changed.emit(self.selected_ids())
        except RuntimeError:  # scene torn down
            pass

    # ------------------------------------------------------------- actions
    def frame_all(self) -> None:
        if not self.nodes:
            self.resetTransform()
            self.centerOn(0, 0)
            return
        rect = QRectF()
        for item in self.nodes.values():
            rect = rect.united(item.sceneBoundingRect())
        rect.adjust(-60, -60, 60, 60)
        self.resetTransform()
        self.fitInView(rect, Qt.AspectRatioMode.KeepAspectRatio)
        if self.transform().m11() > 1.2:
            self.resetTransform()
            self.scale(1.2, 1.2)
            self.centerOn(rect.center())

    def toggle_bypass(self) -> None:
        ids = self.selected_ids()
        if not ids:
            self.message.emit("Select a node to bypass (D)")
            return
        g = self.doc.graph
        able = [n for n in ids if g.nodes[n].schema.bypass]
        refused = [n for n in ids if n not in able]
        if able:
            turn_on = not all(g.nodes[n].bypass for n in able)
            self.doc.execute(SetBypassCommand(g, {n: turn_on for n in able}))
        if refused:
            self.message.emit(f"{', '.join(refused)}: this node type cannot be bypassed "
                              "(its schema declares nothing to pass through)")

    def delete_selected(self) -> None:
        ids = self.selected_ids()
        links = [link.key for link in self.links.values() if link.isSelected()
                 and link.key[0] not in ids and link.src.node.node_id not in ids]
        if ids and links:
            self.doc.macro("Delete", [RemoveNodesCommand(self.doc.graph, ids),
                                      DisconnectCommand(self.doc.graph, links)])
        elif ids:
            self.doc.execute(RemoveNodesCommand(self.doc.graph, ids))
        elif links:
            self.doc.execute(DisconnectCommand(self.doc.graph, links))

    def duplicate_selected(self) -> None:
        ids = self.selected_ids()
        if not ids:
            self.message.emit("Select nodes to duplicate (Ctrl+D)")
            return
        specs, links, pos, mapping = duplicate_specs(self.doc.graph, ids, self.item_positions())
        if self.doc.execute(AddNodesCommand(self.doc.graph, specs, links, pos, "Duplicate " + ", ".join(ids))):
            self.select(mapping.values())

    def open_add_menu(self) -> None:
        cursor = self.mapFromGlobal(self.cursor().pos())
        if not self.rect().contains(cursor):
            cursor = self.rect().center()
        self._add_at = self.mapToScene(cursor)
        self.popup.popup(self.mapToGlobal(cursor))

    def _add_chosen(self, type_id: str) -> None:
        self.add_node(type_id, self._add_at)

    def add_node(self, type_id: str, at: QPointF | None = None) -> str | None:
        """Add a node of ``type_id`` (one undo step); with one node selected,
        the new node is linked after it where a port type fits (as Nuke does)."""
        g = self.doc.graph
        schema = get_schema(type_id)
        node_id = g.new_id(schema.type_id)
        links = []
        sel = self.selected_ids()
        if at is None:
            at = self.mapToScene(self.viewport().rect().center())
        if len(sel) == 1:
            src = g.nodes[sel[0]]
            for out in src.schema.outputs:
                inp = next((p for p in schema.inputs if p.type == out.type), None)
                if inp is not None:
                    links.append((sel[0], out.name, node_id, inp.name))
                    break
            if links:
                p = self.nodes[sel[0]].pos()
                at = QPointF(p.x() + NODE_WIDTH + 80, p.y())
        at = self.free_spot(at, node_height(schema))
        spec = NodeSpec(node_id, schema.type_id, schema.default_params())
        if self.doc.execute(AddNodesCommand(g, [spec], links, {node_id: [at.x(), at.y()]}, f"Add {node_id}")):
            self.select([node_id])
            return node_id
        return None

    def free_spot(self, at: QPointF, height: float) -> QPointF:
        """The top-left corner nearest ``at``, going down (then to the next
        column on the right), where a node ``height`` high overlaps no other
        node (with :data:`NODE_GAP` around it)."""
        rects = [i.mapRectToScene(QRectF(0, 0, NODE_WIDTH, i.height)) for i in self.nodes.values()]
        x, y = at.x(), at.y()
        for _ in range(4 * len(rects) + 4):
            want = QRectF(x, y, NODE_WIDTH, height).adjusted(-NODE_GAP, -NODE_GAP, NODE_GAP, NODE_GAP)
            hits = [r for r in rects if r.intersects(want)]
            if not hits:
                break
            y = max(r.bottom() for r in hits) + NODE_GAP + 1.0
            if y - at.y() > 2000.0:           # a tall column: try the next one on the right
                x, y = x + NODE_WIDTH + 2 * NODE_GAP, at.y()
        return QPointF(round(x, 1), round(y, 1))

    # ------------------------------------------------------------- events
    def event(self, event) -> bool:
        # Tab would move the focus; in a node editor it opens the add menu
        if event.type() == event.Type.KeyPress and event.key() == Qt.Key.Key_Tab \
                and not event.modifiers() & Qt.KeyboardModifier.ControlModifier:
            self.open_add_menu()
            return True
        return super().event(event)

    def focusNextPrevChild(self, next_: bool) -> bool:  # noqa: N802
        return False

    def wheelEvent(self, event) -> None:  # noqa: N802
        factor = 1.15 ** (event.angleDelta().y() / 120.0)
        zoom = self.transform().m11() * factor
        if 0.15 < zoom < 4.0:
            self.scale(factor, factor)

    def contextMenuEvent(self, event) -> None:  # noqa: N802
        item = self.itemAt(event.pos())
        while item is not None and not isinstance(item, NodeItem):
            item = item.parentItem()
        menu = QMenu(self)
        if isinstance(item, NodeItem):
            if not item.isSelected():
                self.select([item.node_id])
            for port in item.outputs:
                menu.addAction(f"View {item.node_id}.{port}",
                               lambda n=item.node_id, p=port: self.view_port.emit(n, p))
            menu.addSeparator()
            for key in ("bypass", "duplicate", "delete"):
                menu.addAction(self.actions_[key])
        else:
            self._add_at = self.mapToScene(event.pos())
            menu.addAction("Add Node…", lambda: self.popup.popup(event.globalPos()))
            menu.addAction(self.actions_["frame"])
        menu.exec(event.globalPos())

    def _port_at(self, pos: QPoint) -> PortItem | None:
        """The port nearest to ``pos`` within a few pixels (ports are small
        when zoomed out, so the nearest wins, not the topmost)."""
        scene_pos = self.mapToScene(pos)
        best, best_d = None, None
        for item in self.items(QRectF(pos.x() - 7, pos.y() - 7, 14, 14).toRect()):
            if isinstance(item, PortItem):
                d = (item.scenePos() - scene_pos).manhattanLength()
                if best_d is None or d < best_d:
                    best, best_d = item, d
        return best

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if event.button() == Qt.MouseButton.MiddleButton or (
                event.button() == Qt.MouseButton.LeftButton and event.modifiers() & Qt.KeyboardModifier.AltModifier):
            self._pan_from = event.position().toPoint()
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            return
        if event.button() == Qt.MouseButton.LeftButton:
            port = self._port_at(event.position().toPoint())
            if port is not None:
                self._start_link(port, event.position().toPoint())
                return
        self._press_positions = {n: QPointF(i.pos()) for n, i in self.nodes.items()}
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        if self._pan_from is not None:
            delta = event.position().toPoint() - self._pan_from
            self._pan_from = event.position().toPoint()
            self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - delta.x())
            self.verticalScrollBar().setValue(self.verticalScrollBar().value() - delta.y())
            return
        if self._drag_link is not None:
            self._update_link(event.position().toPoint(), event.globalPosition().toPoint())
            return
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if self._pan_from is not None:
            self._pan_from = None
            self.unsetCursor()
            return
        if self._drag_link is not None:
            self._finish_link(event.position().toPoint(), event.globalPosition().toPoint())
            return
        super().mouseReleaseEvent(event)
        self._commit_moves()

    def _commit_moves(self) -> None:
        if not self._press_positions:
            return
        moved = {n: i.pos() for n, i in self.nodes.items()
                 if n in self._press_positions and i.pos() != self._press_positions[n]}
        self._press_positions = {}
        if not moved:
            return
        g = self.doc.graph
        old = g.ui.get("positions") if isinstance(g.ui.get("positions"), dict) else {}
        new = {k: list(v) for k, v in old.items()}
        for n, p in moved.items():
            new[n] = [round(p.x(), 1), round(p.y(), 1)]
        self.doc.execute(SetUiCommand(g, "positions", new, "Move " + ", ".join(sorted(moved))))

    # ------------------------------------------------------------- linking
    def _start_link(self, port: PortItem, pos: QPoint) -> None:
        self._drag_start = pos
        self._drag_detached = None
        g = self.doc.graph
        if not port.is_output and (port.node.node_id, port.name) in g.links:
            # pick up the existing link at its input end (Nuke, Natron)
            src, sport = g.links[(port.node.node_id, port.name)]
            self._drag_detached = (port.node.node_id, port.name)
            link = self.links.get(self._drag_detached)
            if link is not None:
                link.setVisible(False)
            port = self.nodes[src].outputs[sport]
        self._drag_from = port
        self._drag_link = QGraphicsPathItem()
        self._drag_link.setPen(QPen(type_colour(port.port_type), 2.0, Qt.PenStyle.DashLine))
        self._drag_link.setZValue(3)
        self.scene_.addItem(self._drag_link)
        self._update_link(pos, None)

    def _link_ends(self, target: PortItem) -> tuple[str, str, str, str] | None:
        a = self._drag_from
        if a is None or target.is_output == a.is_output:
            return None
        out, inp = (a, target) if a.is_output else (target, a)
        return out.node.node_id, out.name, inp.node.node_id, inp.name

    def link_refusal(self, src: str, sport: str, dst: str, dport: str) -> str | None:
        """Why the engine would refuse this link (``Graph.check_link``)."""
        return self.doc.graph.check_link(src, sport, dst, dport)

    def _update_link(self, pos: QPoint, global_pos: QPoint | None) -> None:
        scene_pos = self.mapToScene(pos)
        a = self._drag_from.scene_anchor()
        path = link_path(a, scene_pos) if self._drag_from.is_output else link_path(scene_pos, a)
        self._drag_link.setPath(path)
        target = self._port_at(pos)
        if self._hover_port is not None and self._hover_port is not target:
            self._hover_port.set_highlight(None)
            self._hover_port = None
        if target is not None and target is not self._drag_from:
            ends = self._link_ends(target)
            why = "connect an output to an input" if ends is None else self.link_refusal(*ends)
            target.set_highlight(theme.ERROR if why else theme.OK)
            self._hover_port = target
            if why and global_pos is not None:
                QToolTip.showText(global_pos, f"Cannot link: {why}", self)
            elif global_pos is not None:
                QToolTip.hideText()

    def _finish_link(self, pos: QPoint, global_pos: QPoint) -> None:
        target = self._port_at(pos)
        if self._hover_port is not None:
            self._hover_port.set_highlight(None)
            self._hover_port = None
        self.scene_.removeItem(self._drag_link)
        self._drag_link = None
        origin, detached = self._drag_from, self._drag_detached
        self._drag_from, self._drag_detached = None, None
        if detached is not None and detached in self.links:
            self.links[detached].setVisible(True)
        moved = (pos - self._drag_start).manhattanLength() > 4
        if not moved and target is not None and target.is_output and detached is None:
            self.view_port.emit(target.node.node_id, target.name)
            return
        if target is None or target is origin:
            if detached is not None and moved:
                self.doc.execute(DisconnectCommand(self.doc.graph, [detached]))
            return
        self._drag_from = origin
        ends = self._link_ends(target)
        self._drag_from = None
        if ends is None:
            self.refuse("connect an output to an input", global_pos)
            return
        if detached is not None and (ends[2], ends[3]) == detached:
            return  # dropped back where it was
        why = self.link_refusal(*ends)
        if why:
            self.refuse(why, global_pos)
            return
        cmd = ConnectCommand(self.doc.graph, *ends)
        if detached is not None:
            self.doc.macro(f"Move link to {ends[2]}.{ends[3]}", [DisconnectCommand(self.doc.graph, [detached]), cmd])
        else:
            self.doc.execute(cmd)

    def refuse(self, why: str, global_pos: QPoint | None = None) -> None:
        """Tell the user why a link was not made (tooltip and status bar)."""
        self.last_refusal = why
        text = f"Cannot link: {why}"
        QToolTip.showText(global_pos if global_pos is not None else self.mapToGlobal(self.rect().center()), text, self)
        self.message.emit(text)

    def try_connect(self, src: str, sport: str, dst: str, dport: str) -> bool:
        """Make a link as a drag would (refused links show why); for scripts and tests."""
        why = self.link_refusal(src, sport, dst, dport)
        if why:
            self.refuse(why)
            return False
        return self.doc.execute(ConnectCommand(self.doc.graph, src, sport, dst, dport))

"""The editor's rough edges (issue 16, item 5), on the real window offscreen:
the properties panel follows the selection (a node clicked in the node
graph, the object grabbed in the viewer) and its column keeps its width when
the window's layout is redone; the gizmo's hit test is the drawn ring; the
viewer lists its gestures; new nodes land on a free spot; a node whose
needed input is unconnected wears a warning badge naming the port."""
from __future__ import annotations

import numpy as np
import pytest

from test_app_support import (boxes, generic_graph, make_window, scene_graph, state_dir, wait,  # noqa: F401
                              window)

from PySide6.QtCore import QEvent, QPointF, QRectF, Qt
from PySide6.QtGui import QEnterEvent
from PySide6.QtWidgets import QApplication

from app import scene
from app.gestures import send_mouse
from app.placement import point_in_ring

pytestmark = [pytest.mark.gui]


@pytest.fixture
def scene_window(make_window):
    w = make_window(demo=False)
    w.doc.replace(scene_graph(), None)
    wait(w)
    assert w.viewer.canvas.photo_size == (1280, 720)
    return w


def _settle():
    for _ in range(3):
        QApplication.processEvents()


def _click_node(editor, node_id):
    item = editor.nodes[node_id]
    # the header, away from the ports
    at = QPointF(editor.mapFromScene(item.scenePos() + QPointF(60, 10)))
    send_mouse(editor.viewport(), "press", at)
    send_mouse(editor.viewport(), "release", at)


# ----------------------------------------------------------------- properties
def test_properties_follow_the_node_clicked_in_the_node_graph(window):
    window.editor_dock.raise_()
    _settle()
    for node_id in ("photo", "blend", "light"):
        _click_node(window.editor, node_id)
        assert window.editor.selected_ids() == [node_id]
        assert window.props.node_id == node_id
        params = {p.name for p in window.doc.graph.nodes[node_id].schema.params}
        assert set(window.props.editors) == params


def test_properties_follow_the_object_grabbed_in_the_viewer(scene_window):
    w = scene_window
    w.editor.select(["photo"])
    assert w.props.node_id == "photo"
    col, row = scene.floor_to_pixel(scene.photo_camera(w.doc.graph), 0.0, 300.0, 1280, 720)
    at = w.viewer.canvas.photo_to_widget(col, row)
    send_mouse(w.viewer.canvas, "press", at, modifiers=Qt.KeyboardModifier.ControlModifier)
    send_mouse(w.viewer.canvas, "move", at + QPointF(20, 0), modifiers=Qt.KeyboardModifier.ControlModifier)
    send_mouse(w.viewer.canvas, "release", at + QPointF(20, 0), modifiers=Qt.KeyboardModifier.ControlModifier)
    assert w.editor.selected_ids() == ["object"]
    assert w.props.node_id == "object"
    # the panel shows the value the gesture set
    yaw = w.doc.graph.nodes["object"].params["yaw"]
    assert yaw != 0.0 and w.props.editors["yaw"][1].value() == pytest.approx(yaw, abs=1e-3)
    # selecting is not an edit: one undo step, the rotation
    assert w.doc.undo_stack.count() == 1
    # a drag on the horizon is not a gesture on the object: the selection stays
    w.editor.select(["photo"])
    h = scene.photo_camera(w.doc.graph).horizon_row(1280, 720)
    a = w.viewer.canvas.photo_to_widget(200, h)
    send_mouse(w.viewer.canvas, "press", a)
    send_mouse(w.viewer.canvas, "release", a)
    assert w.placement.mode is None and w.editor.selected_ids() == ["photo"]


def test_properties_column_keeps_its_width_when_the_layout_is_redone(window, generic_graph):
    window.editor.select(["blend"])
    _settle()
    widths = [window.props_dock.width()]
    for k in range(4):
        window.layout().invalidate()          # what every new status text or result does
        _settle()
        window.restoreState(window.saveState())
        _settle()
        window.load_template(generic_graph, demo=True)
        wait(window)
        _settle()
        widths.append(window.props_dock.width())
    assert len(set(widths)) == 1, widths
    assert window.viewer_dock.width() > window.viewer_dock.minimumSizeHint().width()


# ----------------------------------------------------------------- gizmo
def _ring(w):
    ring = w.placement.gizmo_ring(1280, 720)
    assert ring is not None
    centre = np.asarray(scene.floor_to_pixel(w.placement.camera(), *w.placement.object_position()[:2], 1280, 720))
    return ring, centre


def test_gizmo_hit_test_is_the_drawn_ring(scene_window):
    w = scene_window
    ring, centre = _ring(w)
    for p in ring:
        inside, outside = centre + 0.9 * (p - centre), centre + 1.1 * (p - centre)
        assert w.placement.gizmo_hit(*inside, 1280, 720)
        assert not w.placement.gizmo_hit(*outside, 1280, 720)
    # the viewer draws that very polygon: the ring's vertices are painted in the gizmo's orange
    canvas = w.viewer.canvas
    image = canvas.grab().toImage()
    dpr = image.devicePixelRatio()
    orange = 0
    for c, r in ring:
        q = canvas.photo_to_widget(float(c), float(r))
        colour = image.pixelColor(int(q.x() * dpr), int(q.y() * dpr))
        orange += colour.red() > 150 and 60 < colour.green() < 190 and colour.blue() < 110
    assert orange >= 0.8 * len(ring)


def test_point_in_ring_on_a_square():
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    assert point_in_ring(square, 5, 5) and point_in_ring(square, 0.1, 9.9)
    assert not point_in_ring(square, 10.5, 5) and not point_in_ring(square, -3, -3)
    assert point_in_ring(square, 10.5, 5, tolerance_px=1.0) and not point_in_ring(square, 12, 5, tolerance_px=1.0)


def test_a_press_inside_the_ring_grabs_and_one_outside_moves_the_object_there(scene_window):
    w = scene_window
    canvas = w.viewer.canvas
    ring, centre = _ring(w)
    x0, y0, _, _ = w.placement.object_position()
    bottom = ring[np.argmax(ring[:, 1])]
    inside = centre + 0.5 * (bottom - centre)
    at = canvas.photo_to_widget(*inside)
    send_mouse(canvas, "press", at)
    send_mouse(canvas, "release", at)
    x, y, _, _ = w.placement.object_position()
    assert (x, y) == pytest.approx((x0, y0), abs=0.01)      # grabbed: it did not jump
    # 12 photo pixels below the drawn ring (well within the old 40-pixel grab circle)
    outside = bottom + np.array([0.0, 12.0])
    assert not w.placement.gizmo_hit(*outside, 1280, 720, tolerance_px=4.0)
    at = canvas.photo_to_widget(*outside)
    send_mouse(canvas, "press", at)
    send_mouse(canvas, "release", at)
    x, y, _, _ = w.placement.object_position()
    col, row = scene.floor_to_pixel(w.placement.camera(), x, y, 1280, 720)
    assert (col, row) == pytest.approx(tuple(outside), abs=0.6)   # jumped to the press


# ----------------------------------------------------------------- gestures
def _enter(widget, at):
    QApplication.sendEvent(widget, QEnterEvent(QPointF(at), QPointF(at), QPointF(widget.mapToGlobal(at.toPoint()))))


def test_the_viewer_lists_its_gestures_where_the_pointer_is(scene_window):
    w = scene_window
    canvas = w.viewer.canvas
    plain = canvas.grab().toImage()
    _enter(canvas, QPointF(canvas.width() / 2, canvas.height() / 2))
    assert canvas.pointer_inside
    message = w.statusBar().currentMessage()
    for words in ("drag = move the object", "Ctrl-drag = rotate", "Shift-drag = scale",
                  "drag the horizon = camera pitch"):
        assert words in message
        assert words in canvas.toolTip()
    # the overlay: drawn in its box while the pointer is over the picture
    hinted = canvas.grab().toImage()
    box = canvas.gesture_box()
    dpr = hinted.devicePixelRatio()
    differ = sum(plain.pixelColor(int(x * dpr), int(y * dpr)) != hinted.pixelColor(int(x * dpr), int(y * dpr))
                 for x in np.linspace(box.left() + 2, box.right() - 2, 20)
                 for y in np.linspace(box.top() + 2, box.bottom() - 2, 6))
    assert differ > 60
    QApplication.sendEvent(canvas, QEvent(QEvent.Type.Leave))
    assert not canvas.pointer_inside and w.statusBar().currentMessage() == ""


def test_without_an_object_the_hint_lists_only_what_works(window):
    canvas = window.viewer.canvas
    _enter(canvas, QPointF(canvas.width() / 2, canvas.height() / 2))
    message = window.statusBar().currentMessage()
    assert "rotate" not in message and "zoom" in message
    # another message is not cleared by leaving
    window.statusBar().showMessage("Saved x")
    QApplication.sendEvent(canvas, QEvent(QEvent.Type.Leave))
    assert window.statusBar().currentMessage() == "Saved x"


# ----------------------------------------------------------------- adding nodes
def _rects(editor):
    return {n: i.sceneBoundingRect().adjusted(4, 4, -4, -4) for n, i in editor.nodes.items()}


def _assert_no_overlap(editor):
    rects = _rects(editor)
    names = sorted(rects)
    for k, a in enumerate(names):
        for b in names[k + 1:]:
            assert not rects[a].intersects(rects[b]), (a, b)


def test_new_nodes_land_on_a_free_spot(window):
    from PySide6.QtTest import QTest
    ed = window.editor
    window.editor_dock.raise_()
    _settle()
    # on top of an existing node, at the viewport centre, several times, and after a selected node
    photo = ed.nodes["photo"].pos()
    added = [ed.add_node("constant", QPointF(photo)) for _ in range(3)]
    ed.scene_.clearSelection()
    added += [ed.add_node("constant") for _ in range(3)]
    for _ in range(2):         # linked after the photo: next to it, where the blend already is
        ed.select(["photo"])
        added.append(ed.add_node("blend"))
        assert window.doc.graph.links[(added[-1], "background")] == ("photo", "image")
    # and through the Tab menu, as a user does
    for _ in range(2):
        ed.scene_.clearSelection()
        ed.setFocus()
        QTest.keyClick(ed, Qt.Key.Key_Tab)
        QTest.keyClicks(ed.popup.search, "constant")
        QTest.keyClick(ed.popup.search, Qt.Key.Key_Return)
        added.append(ed.selected_ids()[0])
    assert len(set(added)) == len(added) == 10 and all(added)
    _assert_no_overlap(ed)
    # the first one went just below the node it would have covered
    first = ed.nodes[added[0]].pos()
    assert first.x() == photo.x() and first.y() > photo.y()
    # each add is one undo step, and its position is saved with the graph
    assert window.doc.undo_stack.count() == 10
    pos = window.doc.graph.ui["positions"]
    assert all(pos[n] == [ed.nodes[n].pos().x(), ed.nodes[n].pos().y()] for n in added)
    for _ in added:
        window.doc.undo_stack.undo()
    assert not set(added) & set(window.doc.graph.nodes)


# ----------------------------------------------------------------- a broken OBJ
def test_a_broken_obj_shows_one_clear_line_naming_the_file(scene_window, boxes, tmp_path):
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 99\n")
    assert not scene_window.import_object(bad)
    shown = boxes.texts("critical")
    assert len(shown) == 1
    assert "broken.obj" in shown[0] and "face refers to vertex 99, but the file has 3 vertices" in shown[0]
    assert "IndexError" not in shown[0] and "Traceback" not in shown[0]


# ----------------------------------------------------------------- a needed input unconnected
def _yellow_in(editor, node_id):
    """Pixels of the ⚠ badge's yellow where the node's badge is (or would be), as drawn."""
    from app.node_items import HEADER_H, NODE_WIDTH, WARNING
    item = editor.nodes[node_id]
    rect = item.warning_rect() or QRectF(NODE_WIDTH - 22, 4, 18, HEADER_H - 8)
    image = editor.viewport().grab().toImage()
    dpr = image.devicePixelRatio()
    box = editor.mapFromScene(item.mapRectToScene(rect)).boundingRect()
    count = 0
    for x in range(box.left(), box.right() + 1):
        for y in range(box.top(), box.bottom() + 1):
            c = image.pixelColor(int(x * dpr), int(y * dpr))
            count += abs(c.red() - WARNING.red()) < 30 and abs(c.green() - WARNING.green()) < 30 \
                and abs(c.blue() - WARNING.blue()) < 40
    return count


def test_disconnecting_the_blend_colour_shows_a_warning_badge_naming_the_port(scene_window):
    w = scene_window
    ed = w.editor
    w.editor_dock.raise_()
    ed.frame_all()
    _settle()
    assert all(not item.missing for item in ed.nodes.values())
    assert _yellow_in(ed, "blend") == 0
    # pick the colour link up at its input and drop it on the empty canvas, as a user does
    port = ed.nodes["blend"].inputs["colour"]
    at = QPointF(ed.mapFromScene(port.scenePos()))
    empty = QPointF(ed.mapFromScene(ed.nodes["blend"].sceneBoundingRect().bottomLeft() + QPointF(-40, 120)))
    send_mouse(ed.viewport(), "press", at)
    send_mouse(ed.viewport(), "move", (at + empty) / 2)
    send_mouse(ed.viewport(), "move", empty)
    send_mouse(ed.viewport(), "release", empty)
    assert ("blend", "colour") not in w.doc.graph.links
    item = ed.nodes["blend"]
    assert list(item.missing) == ["colour"]
    assert "input 'colour'" in item.toolTip() and "black" in item.toolTip()
    assert "not connected while 'alpha' is" in item.inputs["colour"].toolTip()
    _settle()
    assert _yellow_in(ed, "blend") > 15
    assert all(not i.missing for n, i in ed.nodes.items() if n != "blend")
    # the engine says so on the node's run: in the properties panel and the node's tooltip
    wait(w)
    ed.select(["blend"])
    note = "input 'colour' is not connected while 'alpha' is"
    assert any(note in n for n in w.last_result.runs["blend"].notes)
    assert note in w.props.run_label.text() and note in item.toolTip()
    # undo reconnects it: the badge goes
    w.doc.undo_stack.undo()
    assert ("blend", "colour") in w.doc.graph.links and not ed.nodes["blend"].missing
    _settle()
    assert _yellow_in(ed, "blend") == 0


def test_the_demo_graph_has_no_warning_badge(window):
    assert all(not item.missing for item in window.editor.nodes.values())

"""The timeline in the real window (app/timeline.py), on the synthetic scene of
test_app_support (a red disc where the camera projects the object's floor
position, no OpenGL): keys set from the bar and by auto-key (a Properties edit,
a placement in the viewer), the interpolated value shown in Properties and
evaluated in the viewer against the analytic linear curve and the camera's own
projection, undo and redo giving the keys back exactly, and the graph file."""
from __future__ import annotations

import numpy as np
import pytest

from test_app_support import boxes, generic_graph, make_window, scene_graph, state_dir, wait  # noqa: F401

from app import scene
from nodes.animation import Key, value_at
from nodes.graph_file import dumps_graph, load_graph

pytestmark = [pytest.mark.gui]

W, H = 1280, 720


@pytest.fixture
def tw(make_window):
    w = make_window(demo=False)
    w.doc.replace(scene_graph(), None)
    w.editor.select(["object"])
    wait(w)
    return w


def _disc_centre(w):
    """The centroid (col, row) of the pixels the red disc covers in the evaluated composite."""
    img = np.asarray(w.last_result.value)
    red = (img[..., 0] > 0.9) & (img[..., 1] < 0.2) & (img[..., 2] < 0.2)
    rows, cols = np.nonzero(red)
    assert rows.size > 100
    return cols.mean() + 0.5, rows.mean() + 0.5


def _keys(w):
    return {p: list(k) for p, k in w.doc.graph.animation.get("object", {}).items()}


def _x_spin(w):
    return w.props.editors["x"][1]


def test_keys_at_1_and_48_give_the_linear_midpoint_in_properties_and_the_viewer(tw):
    w, t = tw, tw.timeline
    g = w.doc.graph
    assert (t.frame, g.frame, t.slider.minimum(), t.slider.maximum()) == (1, 1, 1, 48)
    assert t.node_id == "object"
    _x_spin(w).setValue(-1500.0)                    # not animated yet: a plain edit
    assert g.animation == {} and g.nodes["object"].params["x"] == -1500.0
    assert t.set_key()                              # x, y, yaw, scale keyed at frame 1
    assert sorted(_keys(w)) == ["scale", "x", "y", "yaw"]
    assert _keys(w)["x"] == [Key(1, -1500.0, "smooth")]
    assert w.props.labels["x"].text() == "◆ x"
    t.go_to(48)
    assert w.props.labels["x"].text() == "◇ x"
    _x_spin(w).setValue(1500.0)                     # animated: auto-key at frame 48
    assert _keys(w)["x"] == [Key(1, -1500.0, "smooth"), Key(48, 1500.0, "smooth")]
    assert _keys(w)["y"] == [Key(1, 300.0, "smooth")]           # only the edited parameter is keyed
    assert w.props.labels["x"].text() == "◆ x"
    t.go_to(1)
    assert g.nodes["object"].params["x"] == -1500.0 and _x_spin(w).value() == -1500.0
    assert t.set_interpolation("linear")
    assert [k.interp for k in _keys(w)["x"]] == ["linear", "smooth"]
    assert t.slider.key_frames == [1, 48]
    t.go_to(24)
    wait(w)
    expected = -1500.0 + 3000.0 * (24 - 1) / (48 - 1)     # the straight line through the two keys
    assert g.nodes["object"].params["x"] == pytest.approx(expected)
    assert value_at(g.keys("object", "x"), 24) == pytest.approx(expected)
    assert _x_spin(w).value() == pytest.approx(expected, abs=1e-4)
    # the viewer's frame: the disc where the camera projects the frame-24 position
    col, row = _disc_centre(w)
    want = scene.floor_to_pixel(scene.photo_camera(g), expected, 300.0, W, H)
    other = scene.floor_to_pixel(scene.photo_camera(g), expected - 3000.0 / 47, 300.0, W, H)    # frame 23
    assert abs(col - want[0]) < 0.5 and abs(row - want[1]) < 0.5
    assert abs(other[0] - want[0]) > 2.0
    # undo: the interpolation, the auto-key, the set key, the edit, each exactly
    stack = w.doc.undo_stack
    assert stack.count() == 4
    stack.undo()
    assert [k.interp for k in _keys(w)["x"]] == ["smooth", "smooth"]
    stack.undo()
    assert _keys(w)["x"] == [Key(1, -1500.0, "smooth")]
    assert g.nodes["object"].params["x"] == -1500.0           # one key: its value at every frame
    stack.undo()
    assert g.animation == {} and t.slider.key_frames == []
    stack.undo()
    assert dumps_graph(g) == w.doc.loaded_text
    for _ in range(4):
        stack.redo()
    assert [k.interp for k in _keys(w)["x"]] == ["linear", "smooth"]
    assert g.nodes["object"].params["x"] == pytest.approx(expected)


def test_save_and_open_keep_the_keys(tw, tmp_path):
    w, t = tw, tw.timeline
    g = w.doc.graph
    t.set_key()
    t.go_to(40)
    _x_spin(w).setValue(250.0)
    keys = _keys(w)
    path = w.doc.save(tmp_path / "animated.json")
    again = load_graph(path)
    assert again.animation["object"] == keys
    w.doc.open(path)
    g = w.doc.graph
    assert g.animation["object"] == keys
    assert (t.frame, g.frame, t.slider.maximum()) == (1, 1, 48)
    assert g.nodes["object"].params["x"] == 0.0                 # the value at frame 1
    t.go_to(40)
    assert g.nodes["object"].params["x"] == 250.0


def test_placing_in_the_viewer_delete_key_and_key_navigation(tw):
    w, t = tw, tw.timeline
    g = w.doc.graph
    t.set_key()
    t.go_to(48)
    t.set_key()
    t.go_to(30)
    before = _keys(w)
    steps = w.doc.undo_stack.count()
    # a placement in the viewer at frame 30 keys x and y there, in one undo step
    assert w.placement.place_at(700.0, 600.0, W, H)
    assert w.doc.undo_stack.count() == steps + 1
    x, y = g.nodes["object"].params["x"], g.nodes["object"].params["y"]
    assert Key(30, x, "smooth") in _keys(w)["x"] and Key(30, y, "smooth") in _keys(w)["y"]
    assert _keys(w)["yaw"] == before["yaw"]
    assert t.slider.key_frames == [1, 30, 48]
    w.doc.undo_stack.undo()
    assert _keys(w) == before
    w.doc.undo_stack.redo()
    t.go_to(1)
    t.next_key()
    assert t.frame == 30
    w.timeline_actions["next_key"].trigger()
    assert t.frame == 48
    w.timeline_actions["previous_frame"].trigger()
    assert t.frame == 47
    t.previous_key()
    assert t.frame == 30
    with_30 = _keys(w)
    assert t.delete_key()                       # x and y had a key at 30
    assert all(30 not in [k.frame for k in keys] for keys in _keys(w).values())
    assert not t.delete_key()                   # nothing left here
    w.doc.undo_stack.undo()
    assert _keys(w) == with_30


def test_a_drag_in_the_viewer_keys_the_frame_in_one_undo_step(tw):
    from PySide6.QtCore import QPointF
    from app.gestures import drag
    w, t = tw, tw.timeline
    g = w.doc.graph
    t.set_key()
    t.go_to(48)
    _x_spin(w).setValue(400.0)
    t.go_to(20)
    before, steps = _keys(w), w.doc.undo_stack.count()
    x0, y0 = g.nodes["object"].params["x"], g.nodes["object"].params["y"]
    here = scene.floor_to_pixel(scene.photo_camera(g), x0, y0, W, H)
    a = w.viewer.canvas.photo_to_widget(*here)
    drag(w.viewer.canvas, [a, a + QPointF(20, 0), a + QPointF(40, 5)])
    assert w.doc.undo_stack.count() == steps + 1
    x, y = g.nodes["object"].params["x"], g.nodes["object"].params["y"]
    assert x != x0
    assert Key(20, x, "smooth") in _keys(w)["x"] and Key(20, y, "smooth") in _keys(w)["y"]
    assert [k.frame for k in _keys(w)["x"]] == [1, 20, 48]
    w.doc.undo_stack.undo()
    assert _keys(w) == before
    assert g.nodes["object"].params["x"] == pytest.approx(x0)


def test_the_animation_keys_work_from_the_viewer_and_not_inside_a_field(tw):
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest
    w, t = tw, tw.timeline
    w.activateWindow()
    w.viewer.canvas.setFocus()
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_Right)
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_Right)
    assert t.frame == 3
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_I)                   # set key
    assert all([k.frame for k in keys] == [3] for keys in _keys(w).values()) and "x" in _keys(w)
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier)
    assert t.frame == 1
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_Right, Qt.KeyboardModifier.AltModifier)    # next key
    assert t.frame == 3
    QTest.keyClick(w.viewer.canvas, Qt.Key.Key_I, Qt.KeyboardModifier.AltModifier)       # delete key
    assert _keys(w) == {}
    edit = _x_spin(w).lineEdit()
    edit.setFocus()
    QTest.keyClick(edit, Qt.Key.Key_Left)         # the field's cursor, not the frame
    assert t.frame == 3


def test_deleting_an_animated_node_and_undoing_gives_its_keys_back(tw):
    from app.commands import RemoveNodesCommand
    w, t = tw, tw.timeline
    t.set_key()
    t.go_to(10)
    _x_spin(w).setValue(700.0)
    keys = _keys(w)
    text = dumps_graph(w.doc.graph)
    assert w.doc.execute(RemoveNodesCommand(w.doc.graph, ["object"]))
    assert "object" not in w.doc.graph.animation
    w.doc.undo_stack.undo()
    assert _keys(w) == keys and dumps_graph(w.doc.graph) == text
    w.editor.select(["object"])
    w.editor.duplicate_selected()                 # a copy in the node graph keeps the animation
    copy = next(n for n in w.doc.graph.nodes if n.startswith("object_"))
    assert w.doc.graph.animation[copy] == keys


def test_range_edits_are_saved_in_the_ui_and_undone(tw):
    w, t = tw, tw.timeline
    t.last.setValue(96)
    assert w.doc.graph.ui["timeline"] == {"first": 1, "last": 96}
    assert t.slider.maximum() == 96
    t.go_to(90)
    assert w.doc.graph.frame == 90
    w.doc.undo_stack.undo()
    assert "timeline" not in w.doc.graph.ui
    assert (t.slider.maximum(), t.frame) == (90, 90)       # the bar keeps the current frame
    w.doc.undo_stack.redo()
    assert w.doc.graph.ui["timeline"]["last"] == 96


def test_duplicate_object_copies_the_keys_moved_beside_the_original(tmp_path):
    # Object > Duplicate sets the copy 2r + gap to the right: its x keys move by the same
    # shift, the other keys are copied as they are; one undo removes the copy and its keys
    from app.document import Document
    from app.object_actions import chain_commands
    from nodes.graph import Graph
    g = Graph(str(tmp_path))
    g.add_node("object", "teapot", {"x": 0.0, "y": 500.0})
    g.set_keys("teapot", "x", [Key(1, 0.0, "linear"), Key(48, 940.0)])
    g.set_keys("teapot", "yaw", [Key(1, 0.0), Key(48, 90.0)])
    g.go_to_frame(24)
    x24 = g.nodes["teapot"].params["x"]
    doc = Document(g)
    edit = scene.duplicate_object(g, "teapot", {"x": x24 + 300.0})
    assert doc.macro(edit.text, chain_commands(g, edit))
    copy_id = edit.add[0][0]
    assert g.keys(copy_id, "x") == [Key(1, 300.0, "linear"), Key(48, 1240.0)]
    assert g.keys(copy_id, "yaw") == g.keys("teapot", "yaw")
    assert g.nodes[copy_id].params["x"] == pytest.approx(x24 + 300.0)
    g.go_to_frame(48)
    assert g.nodes[copy_id].params["x"] - g.nodes["teapot"].params["x"] == pytest.approx(300.0)
    doc.undo_stack.undo()
    assert copy_id not in g.nodes and copy_id not in g.animation

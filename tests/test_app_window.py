"""The main window on the demo: what it shows, re-evaluation of only the
downstream nodes, undo/redo back to the loaded graph, save and reopen,
refused links, and bad files reported in a message box with the work kept."""
from __future__ import annotations

import json

import numpy as np
import pytest

from test_app_support import boxes, make_window, state_dir, wait, window, generic_graph  # noqa: F401  (fixtures)

from PySide6.QtCore import QPointF

from nodes.graph_file import dumps_graph, load_graph
from renderer.image_io import read_image
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gui]

PHOTO = RESOURCES_DIR / "demo" / "photo.png"


def test_demo_shows_the_composite_and_timings(window):
    # the default graph without an object composites the photo itself (Eq. 1 with S = A = R = 0)
    shown = window.viewer.canvas.array
    photo = read_image(PHOTO).rgb
    assert shown is not None and shown.shape == photo.shape
    assert np.allclose(shown, photo, atol=1e-6)
    assert window.viewer.canvas.rgb8 is not None and window.viewer.canvas.rgb8.std() > 10
    # per-stage milliseconds and fps in the status bar, per-node status on the nodes
    assert "photo" in window.stage_label.text() and "ms" in window.stage_label.text()
    assert "fps" in window.fps_label.text()
    assert window.editor.nodes["photo"].status.endswith("ms")
    # the layer inspector has a thumbnail of every output of every cacheable node
    keys = set(window.layers.items)
    assert {("photo", "image"), ("photo", "alpha"), ("blend", "composite"), ("light", "sh")} <= keys
    assert window.layers._thumbs[("photo", "image")] is not None


def test_the_properties_panel_shows_every_value_of_a_several_parameter_edit_and_its_undo(window):
    """A drag sets several parameters in one command; the panel refreshes each edited editor
    (not every editor once per parameter) and shows the graph's values, also after undo."""
    from app.commands import SetParamsCommand
    g = window.doc.graph
    window.editor.select(["blend"])
    editors = window.props.editors

    def shown():
        return {name: editors[name][1].value() for name in ("shadow_gain", "reflection_gain")}

    before = {name: g.nodes["blend"].params[name] for name in ("shadow_gain", "reflection_gain")}
    assert shown() == pytest.approx(before)
    window.doc.execute(SetParamsCommand(g, "blend", {"shadow_gain": 1.75, "reflection_gain": 0.25}))
    assert shown() == pytest.approx({"shadow_gain": 1.75, "reflection_gain": 0.25})
    window.doc.undo_stack.undo()
    assert shown() == pytest.approx(before)
    wait(window)


def test_parameter_change_reruns_only_downstream(window):
    g = window.doc.graph
    window.editor.select(["blend"])
    spin = window.props.editors["shadow_gain"][1]
    spin.setValue(2.0)  # through the properties panel, as a user would
    wait(window)
    assert g.nodes["blend"].params["shadow_gain"] == 2.0
    executed = set(window.last_result.report.executed())
    assert executed == {"blend"} | (g.downstream("blend") - {"export"})
    assert not {"photo", "light"} & executed
    # a change upstream re-runs exactly that node and what depends on it
    window.editor.select(["photo"])
    window.props.editors["max_megapixels"][1].setValue(32.0)
    wait(window)
    executed = set(window.last_result.report.executed())
    assert executed == {"photo", "blend", "viewer"}
    # setting it back hits the cache: nothing runs
    window.doc.undo_stack.undo()
    wait(window)
    assert window.last_result.report.executed() == []


def test_undo_redo_sequence_returns_to_the_loaded_graph(window):
    doc, ed = window.doc, window.editor
    loaded = doc.loaded_text
    assert dumps_graph(doc.graph) == loaded
    const = ed.add_node("constant", QPointF(100, 300))
    assert const == "constant"
    assert ed.try_connect("constant", "image", "blend", "colour")
    assert ed.try_connect("constant", "mask", "blend", "alpha")
    window.editor.select([const])
    window.props.editors["value"][1].setText("0.25")
    window.props.editors["value"][1].editingFinished.emit()
    ed.select(["blend"])
    ed.toggle_bypass()
    ed.duplicate_selected()
    # move a node with the mouse: one undo step at release
    from app.gestures import drag
    window.editor_dock.raise_()
    item = ed.nodes["light"]
    start = QPointF(ed.mapFromScene(item.scenePos() + QPointF(60, 10)))
    drag(ed.viewport(), [start, start + QPointF(20, 15), start + QPointF(40, 30)])
    moved_to = [round(item.pos().x(), 1), round(item.pos().y(), 1)]
    assert moved_to != [0.0, 160.0]
    ed.select(["photo"])
    ed.delete_selected()
    window.set_override_constant("light", "sh", [1, 0, 0, 0, 0, 0, 0, 0, 0])
    edited = dumps_graph(doc.graph)
    steps = doc.undo_stack.count()
    assert steps == 9
    g = doc.graph
    assert "photo" not in g.nodes and "blend_2" in g.nodes and g.nodes["blend"].bypass
    assert g.ui["positions"]["light"] == moved_to and "light" in g.nodes and g.nodes["light"].overrides
    while doc.undo_stack.canUndo():
        doc.undo_stack.undo()
    assert dumps_graph(doc.graph) == loaded
    assert not doc.is_modified()
    while doc.undo_stack.canRedo():
        doc.undo_stack.redo()
    assert dumps_graph(doc.graph) == edited
    # the editor follows: no photo item, the duplicate is drawn
    assert "photo" not in ed.nodes and "blend_2" in ed.nodes
    wait(window)


def test_save_and_reopen_give_the_same_graph(make_window, tmp_path):
    w = make_window()
    w.set_override_constant("blend", "composite", [0.5])
    w.editor.select(["light"])
    w.editor.toggle_bypass()  # sh_light cannot be bypassed: refused, graph unchanged
    assert not w.doc.graph.nodes["light"].bypass
    path = tmp_path / "work" / "scene.json"
    path.parent.mkdir()
    assert w.save_as(path)
    assert not w.doc.is_modified() and w.windowTitle().startswith("scene.json")
    # an independent reader: the file is JSON with the override, and loads as the same graph
    data = json.loads(path.read_text())
    assert data["nodes"]["blend"]["overrides"]["composite"] == {"kind": "constant", "value": [0.5]}
    w2 = make_window(demo=False)
    assert w2.open_graph(path)
    assert dumps_graph(w2.doc.graph) == dumps_graph(w.doc.graph) == dumps_graph(load_graph(path))
    wait(w2)
    assert np.allclose(w2.viewer.canvas.array, 0.5)
    from app.settings import recent_files
    assert str(path.resolve()) in recent_files()


def _port_view_pos(editor, node_id, port, output):
    item = editor.nodes[node_id]
    p = (item.outputs if output else item.inputs)[port]
    return QPointF(editor.mapFromScene(p.scenePos()))


def test_bad_links_are_refused_with_the_reason(window):
    from app.gestures import drag
    ed = window.editor
    window.editor_dock.raise_()
    before = dumps_graph(window.doc.graph)
    # drag light.sh (SH lighting) onto blend.background (an image): a type mismatch
    a = _port_view_pos(ed, "light", "sh", True)
    b = _port_view_pos(ed, "blend", "background", False)
    drag(ed.viewport(), [a, (a + b) / 2, b])
    assert "type mismatch" in ed.last_refusal
    assert dumps_graph(window.doc.graph) == before
    # viewer.image → blend.background would make a cycle
    a = _port_view_pos(ed, "viewer", "image", True)
    b = _port_view_pos(ed, "blend", "background", False)
    drag(ed.viewport(), [a, (a + b) / 2, b])
    assert "cycle" in ed.last_refusal
    assert dumps_graph(window.doc.graph) == before
    # a good link made the same way is accepted: light.sh → export.sh already exists;
    # photo.alpha → blend.shadow is new
    a = _port_view_pos(ed, "photo", "alpha", True)
    b = _port_view_pos(ed, "blend", "shadow", False)
    drag(ed.viewport(), [a, (a + b) / 2, b])
    assert window.doc.graph.links[("blend", "shadow")] == ("photo", "alpha")
    assert window.doc.undo_stack.count() == 1


def test_corrupt_files_show_a_message_and_keep_the_work(window, boxes, tmp_path):
    before = dumps_graph(window.doc.graph)
    bad_graph = tmp_path / "broken.json"
    bad_graph.write_text('{"schema": 1, "nodes": {"a": {"type": "blend", "params": {"shadow_gain": 99}}}}')
    assert not window.open_graph(bad_graph)
    bad_photo = tmp_path / "broken.png"
    bad_photo.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    assert not window.open_photo(bad_photo)
    bad_mesh = tmp_path / "broken.ply"
    bad_mesh.write_bytes(b"ply\nformat nonsense\n")
    window.open_files([str(bad_mesh), str(tmp_path / "notes.txt")])
    texts = boxes.texts("critical")
    assert any("broken.json" in t and "shadow_gain" in t for t in texts), texts
    assert any("broken.png" in t for t in texts), texts
    assert any("broken.ply" in t for t in texts), texts
    assert any("notes.txt" in t for t in texts), texts
    # typing a bad file into the properties panel: the same message, the old value kept
    window.editor.select(["photo"])
    edit = window.props.editors["path"][1].edit
    edit.setText(str(bad_photo))
    edit.editingFinished.emit()
    assert sum("broken.png" in t for t in boxes.texts("critical")) == 2
    assert edit.text() == "$RESOURCES/demo/photo.png"
    assert dumps_graph(window.doc.graph) == before
    assert window.doc.undo_stack.count() == 0
    # and a photo that can be read replaces the old one as one undo step
    assert window.open_photo(PHOTO)
    assert window.doc.undo_stack.count() == 1


def test_unexpected_errors_reach_a_dialog_not_the_user(qtbot, boxes, monkeypatch):
    import sys
    import threading
    from app import errors_ui
    monkeypatch.setattr(sys, "excepthook", sys.excepthook)
    monkeypatch.setattr(threading, "excepthook", threading.excepthook)
    errors_ui.install_excepthook()
    try:
        raise ValueError("boom")
    except ValueError:
        sys.excepthook(*sys.exc_info())
    qtbot.waitUntil(lambda: any("boom" in t for t in boxes.texts("critical")), timeout=3000)


def test_pin_freezes_what_the_lighting_node_gives_in_one_undo_step(window):
    g = window.doc.graph
    window.doc.graph.set_param("light", "intensity", 2.0)
    window.doc.graph.set_param("light", "yaw_deg", 90.0)
    from nodes.evaluate import Evaluator
    given = Evaluator(g).evaluate([("light", "sh")])[("light", "sh")]
    window.editor.select(["light"])
    from PySide6.QtWidgets import QPushButton
    pin = next(b for b in window.props.findChildren(QPushButton) if b.text().startswith("Pin lighting"))
    steps = window.doc.undo_stack.count()
    pin.click()
    wait(window)
    frozen = g.nodes["light"].params
    assert window.doc.undo_stack.count() == steps + 1
    assert frozen["mode"] == "coefficients" and frozen["intensity"] == 1.0 and frozen["yaw_deg"] == 0.0
    np.testing.assert_allclose(frozen["coefficients"], given, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Evaluator(g).evaluate([("light", "sh")])[("light", "sh")], given, atol=1e-9)
    window.doc.undo_stack.undo()
    assert g.nodes["light"].params["intensity"] == 2.0


def test_properties_show_the_lighting_as_a_sphere_and_a_panorama(window):
    window.editor.select(["light"])
    wait(window)
    window._selection_changed(["light"])
    label = window.props.preview
    assert label is not None and not label.pixmap().isNull()
    assert label.pixmap().width() == 3 * label.pixmap().height()          # sphere + 2:1 panorama
    window.editor.select(["blend"])
    assert window.props.preview is None                                   # no lighting output there


def test_the_layer_list_takes_a_burst_of_full_results_at_most_four_times_a_second(qtbot):
    """A burst of full results (a parameter stepped, a timeline scrubbed): the first is in the list
    at once, the rest once, REBUILD_INTERVAL_S later, with the last result's values.  A panel of
    its own on the default graph, so that no evaluation of a window's lands in the burst."""
    import time

    from app.display import describe
    from app.document import Document
    from app.evaluation import EvalResult
    from app.layers_panel import REBUILD_INTERVAL_S, LayersPanel
    from nodes.graph_file import load_graph
    panel = LayersPanel(Document(load_graph(RESOURCES_DIR / "graphs" / "default.json")))
    qtbot.addWidget(panel)
    key = ("photo", "image")
    values = [np.full((8, 8, 3), k, np.float32) for k in (1.0, 2.0, 3.0, 4.0, 5.0)]
    assert len({describe(v) for v in values}) == len(values)
    start = time.monotonic()
    for v in values:
        panel.show_result(EvalResult(owner=None, generation=0, primary=("blend", "composite"),
                                     values={key: v}, full=True))
    first = panel._rebuilt_at
    assert first >= start and describe(values[0]) in panel.items[key].toolTip()    # at once
    assert describe(values[-1]) not in panel.items[key].toolTip()                  # the rest held back
    qtbot.waitUntil(lambda: describe(values[-1]) in panel.items[key].toolTip(), timeout=3000)
    assert panel._rebuilt_at - first >= 0.8 * REBUILD_INTERVAL_S

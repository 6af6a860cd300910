"""The app while an object's PRT is precomputed (issue 16 item 4): the real
window shows a progress bar with Cancel in its status bar; Cancel stops the
evaluation with one line in the status bar and no dialog, leaves no PRT
cache file, and the next evaluation computes it; importing a file resets the
object node's units to auto."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from test_app_support import boxes, make_window, state_dir, wait, window, generic_graph  # noqa: F401  (fixtures)

from PySide6.QtCore import Qt

from nodes.graph import Graph
from nodes.graph_file import save_graph

pytestmark = [pytest.mark.gui, pytest.mark.slow]


def _object_graph(tmp_path, mesh_path) -> str:
    g = Graph(str(tmp_path))
    g.add_node("object", "object", {"path": str(mesh_path), "units": "mm"})
    path = tmp_path / "object.json"
    save_graph(g, path)
    return str(path)


def test_prt_progress_shows_and_cancel_stops_it(make_window, qtbot, boxes, tmp_path, monkeypatch):
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    mesh = tmp_path / "box.obj"
    trimesh.creation.box(extents=(210.0, 130.0, 70.0)).export(mesh)
    window = make_window(demo=False)
    assert not window.node_progress.isVisible()
    assert window.open_graph(_object_graph(tmp_path, mesh), ask=False)
    window.view_port("object", "object")
    strip = window.node_progress
    qtbot.waitUntil(strip.isVisible, timeout=60000)
    assert strip.label.text() == "object: PRT precomputation of box.obj"
    assert strip.cancel_button.isEnabled()
    qtbot.mouseClick(strip.cancel_button, Qt.MouseButton.LeftButton)
    wait(window, 120)
    qtbot.waitUntil(lambda: not strip.isVisible(), timeout=10000)
    res = window.last_result
    assert "cancelled" in res.failed.get("object", "")
    assert "PRT precomputation of box.obj cancelled" in window.statusBar().currentMessage()
    assert "\n" not in window.statusBar().currentMessage()
    assert boxes.calls == []                                   # no dialog
    assert not list((tmp_path / "cache").rglob("*.npz"))
    # the next evaluation (any edit) computes it in full, the bar shown again while it runs
    shown = []
    strip.bar.valueChanged.connect(shown.append)
    window.doc.graph.set_param("object", "x", 100.0)
    wait(window, 300)
    qtbot.waitUntil(lambda: window.last_result is not None and "object" not in window.last_result.failed,
                    timeout=300000)
    assert shown and max(shown) == 1000 and not strip.isVisible()
    assert len(list((tmp_path / "cache").rglob("*.npz"))) == 1


def test_import_resets_units_to_auto(window, tmp_path, monkeypatch):
    # the default-graph-like demo has no object node: use the bundled raw graph
    from resources import RESOURCES_DIR
    assert window.open_graph(RESOURCES_DIR / "graphs" / "raw.json", ask=False)
    wait(window, 300)
    window.doc.graph.set_param("object", "units", "mm")
    window.doc.graph.set_param("object", "scale", 2.5)                # as the demo's teapot
    mesh = tmp_path / "chair.obj"
    trimesh.creation.box(extents=(0.5, 0.5, 0.9)).export(mesh)      # metres, as Blender writes
    assert window.import_object(mesh)
    params = window.doc.graph.nodes["object"].params
    assert params["units"] == "auto" and params["path"] == str(mesh.resolve())
    assert params["scale"] == 1.0 and params["size_mm"] == 0.0      # at its own size
    window.doc.undo_stack.undo()
    assert window.doc.graph.nodes["object"].params["scale"] == 2.5  # one undo step
    window.doc.undo_stack.redo()
    wait(window, 300)
    obj = window.last_result.values.get(("object", "object"))
    assert obj is not None and np.allclose(np.ptp(obj.mesh.vertices, axis=0), (500.0, 500.0, 900.0), rtol=1e-6)
    notes = window.last_result.runs["object"].notes
    assert any("units inferred as m" in n for n in notes)

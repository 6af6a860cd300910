"""Overriding a layer (constant, file, painted mask), marked on the node and
in the inspector, saved in the graph; clearing restores the computed layer."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from test_app_support import boxes, make_window, state_dir, wait, window, generic_graph  # noqa: F401

from PySide6.QtCore import QPointF
from PySide6.QtWidgets import QApplication

from app.gestures import drag
from app.mask_painter import MaskPainter, stamp
from renderer.image_io import read_image, write_image
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gui]

PHOTO = read_image(RESOURCES_DIR / "demo" / "photo.png").rgb


def test_constant_override_and_clear(window, boxes):
    assert window.set_override_constant("blend", "composite", [0.25, 0.5, 1.0])
    wait(window)
    shown = window.viewer.canvas.array
    assert np.allclose(shown.reshape(-1, 3), [0.25, 0.5, 1.0])
    # marked on the node and in the inspector
    assert window.editor.nodes["blend"].overridden_ports() == ["composite"]
    assert window.layers.items[("blend", "composite")].text().endswith("◆")
    assert window.doc.graph.nodes["blend"].overrides["composite"].value == [0.25, 0.5, 1.0]
    assert window.clear_override("blend", "composite")
    wait(window)
    assert np.allclose(window.viewer.canvas.array, PHOTO, atol=1e-6)
    assert window.editor.nodes["blend"].overridden_ports() == []
    # a constant that does not fit the port is refused with the reason, nothing changes
    assert not window.set_override_constant("light", "sh", [1.0, 2.0])
    assert "sh: 9" in boxes.texts("critical")[-1]
    assert window.doc.undo_stack.count() == 2


@pytest.mark.slow
def test_file_override(window, tmp_path, boxes):
    grey = np.full((720, 1280, 3), 0.18, np.float32)
    path = tmp_path / "grey.exr"
    write_image(path, grey)
    assert window.set_override_file("photo", "image", str(path))
    wait(window)
    assert np.allclose(window.viewer.canvas.array, 0.18, atol=1e-6)
    # a file that cannot be read is reported, the override stays as it was
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr")
    assert not window.set_override_file("photo", "image", str(bad))
    assert any("bad.exr" in t for t in boxes.texts("critical"))
    assert window.doc.graph.nodes["photo"].overrides["image"].path == str(path.resolve())
    window.doc.undo_stack.undo()
    wait(window)
    assert np.allclose(window.viewer.canvas.array, PHOTO, atol=1e-6)


def test_painted_mask_is_saved_beside_the_graph(window, tmp_path):
    graph_path = tmp_path / "job" / "comp.json"
    graph_path.parent.mkdir()
    assert window.save_as(graph_path)
    wait(window)
    mask = np.zeros((720, 1280), np.float32)
    stamp(mask, 300.0, 400.0, 50.0, 1.0, hardness=1.0)
    stamp(mask, 900.0, 500.0, 80.0, 0.5, hardness=0.3)
    # link photo.alpha into the blend's shadow, then paint the alpha: the composite darkens where painted
    assert window.editor.try_connect("photo", "alpha", "blend", "shadow")
    assert window.paint_mask("photo", "alpha", mask)
    png = graph_path.parent / "comp.photo.alpha.mask.png"
    assert png.exists()
    ov = window.doc.graph.nodes["photo"].overrides["alpha"]
    assert ov.kind == "file" and ov.path == png.name
    # a second reader: OpenCV reads the 16-bit PNG; decoded from sRGB it is the mask
    raw = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape[:2] == (720, 1280)
    from renderer.colour import srgb_to_linear
    assert np.abs(srgb_to_linear(raw.astype(np.float64) / 65535.0) - mask).max() < 2e-4
    wait(window)
    comp = window.viewer.canvas.array
    assert np.allclose(comp[400, 300], 0.0, atol=1e-3)                 # S = 1: black
    assert np.allclose(comp[500, 900], PHOTO[500, 900] * (1 - mask[500, 900]), atol=1e-3)
    assert np.allclose(comp[100, 100], PHOTO[100, 100], atol=1e-6)     # S = 0
    assert window.editor.nodes["photo"].overridden_ports() == ["alpha"]
    # saved with the graph, relative to it
    assert window.save()
    data = json.loads(graph_path.read_text())
    assert data["nodes"]["photo"]["overrides"]["alpha"] == {"kind": "file", "path": png.name}
    # saving into another folder takes the mask along
    other = tmp_path / "elsewhere" / "comp2.json"
    other.parent.mkdir()
    assert window.save_as(other)
    assert (other.parent / png.name).read_bytes() == png.read_bytes()
    # clearing restores the computed layer (the photo has no alpha: 1 everywhere → S = 1 → black)
    assert window.clear_override("photo", "alpha")
    wait(window)
    assert np.allclose(window.viewer.canvas.array, 0.0, atol=1e-6)


def test_mask_painter_brush_eraser_clear(qtbot):
    initial = np.zeros((90, 160), np.float32)
    initial[:5, :5] = 0.7
    dlg = MaskPainter("paint", initial, None)
    qtbot.addWidget(dlg)
    dlg.show()
    canvas = dlg.canvas
    canvas.radius = 10.0
    canvas.hardness = 1.0

    def w(col, row):
        s, o = canvas._frame()
        return QPointF(o.x() + col * s, o.y() + row * s)

    drag(canvas, [w(20, 45), w(80, 45), w(140, 45)], between=QApplication.processEvents)
    m = dlg.mask
    assert m[45, 20] == 1.0 and m[45, 80] == 1.0 and m[45, 140] == 1.0
    assert m[10, 80] == 0.0 and m[80, 80] == 0.0
    dlg.eraser_button.setChecked(True)
    drag(canvas, [w(80, 45), w(81, 45)])
    assert m[45, 80] == 0.0 and m[45, 20] == 1.0
    canvas.clear()
    assert not m.any()
    dlg.reset()
    assert m[2, 2] == np.float32(0.7) and m[45, 20] == 0.0

"""Viewing ports (inspector clicks, port clicks, channels, exposure, false
colour), the add-node menu, drops on the viewer and the exports."""
from __future__ import annotations

import numpy as np
import pytest

from test_app_support import (boxes, generic_graph, make_window, scene_graph, state_dir, wait,  # noqa: F401
                              window)

from PySide6.QtCore import QMimeData, QPoint, QPointF, Qt, QUrl
from PySide6.QtGui import QDragEnterEvent, QDropEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from app import scene
from app.gestures import send_mouse
from renderer.colour import linear_to_srgb
from renderer.image_io import read_image
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gui]

PHOTO = read_image(RESOURCES_DIR / "demo" / "photo.png").rgb


def _srgb8(x):
    return np.clip(np.rint(linear_to_srgb(np.clip(x, 0, 1)) * 255), 0, 255)


def test_inspector_click_shows_a_port_with_channels_and_exposure(window):
    item = window.layers.items[("photo", "image")]
    window.layers.list.setCurrentItem(item)
    window.layers._clicked(item)
    wait(window)
    v = window.viewer
    assert v.target == ("photo", "image")
    assert np.array_equal(v.canvas.array, PHOTO)
    v.channel.setCurrentText("G")
    rgb = v.canvas.rgb8
    assert np.abs(rgb[..., 0].astype(int) - _srgb8(PHOTO[..., 1])).max() <= 1
    assert np.array_equal(rgb[..., 0], rgb[..., 2])
    v.exposure.setValue(1.0)   # one stop: twice the linear value
    assert np.abs(v.canvas.rgb8[..., 0].astype(int) - _srgb8(2 * PHOTO[..., 1])).max() <= 1
    v.exposure.setValue(0.0)
    v.channel.setCurrentText("RGB")
    # back to the composite
    v.home.click()
    wait(window)
    assert v.target == ("viewer", "image")


def test_false_colour_shows_the_sign(window):
    window.set_override_constant("blend", "composite", [-0.5, -0.5, -0.5])
    wait(window)
    v = window.viewer
    assert v.canvas.rgb8.max() == 0            # sRGB: negative shows black
    v.false_colour.setChecked(True)
    px = v.canvas.rgb8[0, 0].astype(int)
    assert px[2] > 200 and px[0] < 120         # negative: blue
    window.set_override_constant("blend", "composite", [0.5])
    wait(window)
    px = v.canvas.rgb8[0, 0].astype(int)
    assert px[0] > 200 and px[2] < 120         # positive: orange


def test_clicking_an_output_port_views_it(window):
    ed = window.editor
    window.editor_dock.raise_()
    port = ed.nodes["photo"].outputs["alpha"]
    pos = QPointF(ed.mapFromScene(port.scenePos()))
    send_mouse(ed.viewport(), "press", pos)
    send_mouse(ed.viewport(), "release", pos)
    wait(window)
    assert window.viewer.target == ("photo", "alpha")
    assert window.viewer.canvas.array.shape == (720, 1280, 1)
    assert window.viewer.channel.currentText() == "c0"


def test_add_node_menu_searches_and_adds(window, qtbot):
    ed = window.editor
    window.editor_dock.raise_()
    ed.setFocus()
    ed.select(["photo"])
    QTest.keyClick(ed, Qt.Key.Key_Tab)
    assert ed.popup.isVisible()
    QTest.keyClicks(ed.popup.search, "extract")
    assert ed.popup.list.count() == 1
    QTest.keyClick(ed.popup.search, Qt.Key.Key_Return)
    assert "extract_layer" in window.doc.graph.nodes
    assert not ed.popup.isVisible()
    # a search that matches nothing adds nothing
    ed.open_add_menu()
    QTest.keyClicks(ed.popup.search, "warp drive")
    assert ed.popup.list.count() == 0
    QTest.keyClick(ed.popup.search, Qt.Key.Key_Return)
    QTest.keyClick(ed.popup.search, Qt.Key.Key_Escape)
    assert window.doc.undo_stack.count() == 1


def _drop(widget, paths, pos):
    """A drag entering ``widget`` and dropping ``paths`` at ``pos`` (Qt
    delivers a drop only after the drag entered)."""
    import warnings
    data = QMimeData()
    data.setUrls([QUrl.fromLocalFile(str(p)) for p in paths])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        enter = QDragEnterEvent(QPoint(int(pos.x()), int(pos.y())), Qt.DropAction.CopyAction, data,
                                Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier)
    assert QApplication.sendEvent(widget, enter)
    event = QDropEvent(QPointF(pos), Qt.DropAction.CopyAction, data, Qt.MouseButton.NoButton,
                       Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(widget, event)


@pytest.mark.slow
def test_dropping_an_object_on_the_photo_places_it_there(make_window):
    w = make_window(demo=False)
    w.doc.replace(scene_graph(), None)
    wait(w)
    target = (700.0, 600.0)
    mug = RESOURCES_DIR / "objects" / "mug.ply"
    _drop(w.viewer.canvas, [mug], w.viewer.canvas.photo_to_widget(*target))
    p = w.doc.graph.nodes["object"].params
    assert p["path"] == str(mug.resolve())
    col, row = scene.floor_to_pixel(scene.photo_camera(w.doc.graph), p["x"], p["y"], 1280, 720)
    assert abs(col - target[0]) < 0.6 and abs(row - target[1]) < 0.6
    assert w.doc.undo_stack.count() == 1


@pytest.mark.slow
def test_export_composite_and_layer_stack(window, qtbot, tmp_path):
    png = tmp_path / "comp.png"
    window.export_composite(png)
    qtbot.waitUntil(lambda: getattr(window, "exported", None) == str(png), timeout=20000)
    back = read_image(png).rgb
    assert np.abs(back - PHOTO).max() < 1 / 255 + 1e-6
    exr = tmp_path / "layers.exr"
    window.export_stack(exr)
    qtbot.waitUntil(lambda: getattr(window, "exported", None) == str(exr.resolve()), timeout=20000)
    from renderer.layer_stack import read_layer_stack
    stack = read_layer_stack(exr)
    assert {"composite", "B"} <= set(stack.spec_layers())      # stored as 'background' when descriptive
    assert np.allclose(stack.spec_layer("B"), PHOTO, rtol=2.0 ** -11, atol=1e-6)   # half: precision auto


def test_a_failing_node_shows_its_error_on_the_node_and_in_the_viewer(window):
    from app.commands import DisconnectCommand
    assert window.doc.execute(DisconnectCommand(window.doc.graph, [("blend", "background")]))
    wait(window)
    item = window.editor.nodes["blend"]
    assert item.error and "not connected" in item.error
    assert "background" in window.viewer.canvas.error
    assert window.viewer.canvas.array is None or window.viewer.canvas.error
    window.doc.undo_stack.undo()
    wait(window)
    assert window.editor.nodes["blend"].error is None and window.viewer.canvas.error is None
    assert np.allclose(window.viewer.canvas.array, PHOTO, atol=1e-6)


def test_zoom_about_the_cursor_pan_and_fit(window):
    c = window.viewer.canvas
    c.fit()
    fitted = c.zoom
    at = c.photo_to_widget(400, 300)
    c.zoom_about(2.0, at)
    assert c.zoom == pytest.approx(2 * fitted)
    col, row = c.widget_to_photo(at)          # the point under the cursor stays put
    assert abs(col - 400) < 1e-6 and abs(row - 300) < 1e-6
    start = QPointF(c.offset)
    send_mouse(c, "press", at, button=Qt.MouseButton.MiddleButton)
    send_mouse(c, "move", at + QPointF(30, 10), button=Qt.MouseButton.MiddleButton)
    send_mouse(c, "release", at + QPointF(30, 10), button=Qt.MouseButton.MiddleButton)
    assert c.offset - start == QPointF(30, 10)
    assert window.doc.undo_stack.count() == 0   # panning is not an edit
    c.one_to_one()
    assert c.zoom == 1.0
    c.fit()
    assert c.zoom == pytest.approx(fitted)


def test_the_viewer_offers_opencolorio_displays_and_views(window):
    pytest.importorskip("PyOpenColorIO")
    v = window.viewer
    displays = [v.display.itemText(i) for i in range(v.display.count())]
    assert v.display.currentText() == "sRGB - Display" and "Rec.1886 Rec.709 - Display" in displays
    assert v.view.currentText() == "Un-tone-mapped"
    plain = v.canvas.rgb8.copy()
    v.view.setCurrentText("ACES 2.0 - SDR 100 nits (Rec.709)")
    toned = v.canvas.rgb8.copy()
    assert np.abs(toned.astype(int) - plain.astype(int)).mean() > 2       # tone mapped
    v.display.setCurrentText("Rec.1886 Rec.709 - Display")
    assert v.view.currentText() == "ACES 2.0 - SDR 100 nits (Rec.709)"    # the view is kept
    v.display.setCurrentText("sRGB - Display")
    v.view.setCurrentText("Un-tone-mapped")
    assert np.array_equal(v.canvas.rgb8, plain)                          # back, bit for bit
    v.gamma.setValue(2.0)
    assert v.canvas.rgb8.mean() > plain.mean() + 5
    v.gamma.setValue(1.0)


def test_the_ab_wipe_shows_another_port_right_of_the_line(window):
    """Issue 17: an A/B wipe between any two outputs: left of the line the viewed port, right
    of it the wipe's port, with the same display settings; 'no wipe' gives the picture back."""
    v = window.viewer
    wait(window)
    items = [v.wipe.itemText(i) for i in range(v.wipe.count())]
    assert "photo.image" in items and "photo.alpha" in items and items[0] == "no wipe"
    plain = v.canvas.rgb8.copy()
    assert plain.min() < 200                                                   # not a white picture
    v.wipe.setCurrentText("photo.alpha")                                       # all ones: white
    wait(window)
    v.wipe_at.setValue(250)
    wiped = v.canvas.rgb8
    x = int(round(0.25 * plain.shape[1]))
    assert np.array_equal(wiped[:, : x - 1], plain[:, : x - 1])               # A: the composite
    assert np.all(wiped[:, x:] == 255)                                         # B: the photo's alpha, and the line
    v.wipe.setCurrentText("no wipe")
    assert np.array_equal(v.canvas.rgb8, plain)

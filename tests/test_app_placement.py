"""Placing the object with the mouse in the viewer and dragging the horizon.

The synthetic scene (test_app_support) draws a red disc where the camera
projects the object's floor position, so the check "the composite changed
where the object is" is made against the camera's own projection of the
parameters the app wrote.  The same checks run on the real renderer graph
when one with an object node exists."""
from __future__ import annotations

import numpy as np
import pytest

from test_app_support import (DISC_RADIUS_PX, boxes, generic_graph, make_window, scene_graph,  # noqa: F401
                              state_dir, wait, window)

from PySide6.QtCore import QPointF, Qt
from PySide6.QtWidgets import QApplication

from app import scene
from app.gestures import drag, send_mouse
from nodes.graph_file import dumps_graph, load_graph
from renderer.image_io import read_image
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gui]

PHOTO = read_image(RESOURCES_DIR / "demo" / "photo.png").rgb


@pytest.fixture
def scene_window(make_window):
    w = make_window(demo=False)
    w.doc.replace(scene_graph(), None)
    wait(w)
    assert w.viewer.canvas.photo_size == (1280, 720)
    return w


def _widget(w, col, row):
    return w.viewer.canvas.photo_to_widget(col, row)


def _pixel_of_object(w):
    x, y, _, _ = w.placement.object_position()
    return scene.floor_to_pixel(scene.photo_camera(w.doc.graph), x, y, 1280, 720)


@pytest.mark.slow
def test_click_places_and_drag_slides_the_object(scene_window):
    w = scene_window
    canvas = w.viewer.canvas
    loaded = w.doc.loaded_text
    start, end = (500.0, 560.0), (820.0, 600.0)
    path = [lambda t=t: _widget(w, start[0] + (end[0] - start[0]) * t, start[1] + (end[1] - start[1]) * t)
            for t in np.linspace(0, 1, 12)]
    drag(canvas, path, between=QApplication.processEvents)
    wait(w)
    # one undo step for the whole drag
    assert w.doc.undo_stack.count() == 1
    # the object's floor position projects back to where the mouse let go
    col, row = _pixel_of_object(w)
    assert abs(col - end[0]) < 0.6 and abs(row - end[1]) < 0.6
    # the composite is red there and still the photo far from it
    shown = canvas.array
    r, c = int(end[1]), int(end[0])
    assert shown[r, c, 0] > 0.9 and shown[r, c, 1] < 0.2
    assert not np.allclose(shown[r, c], PHOTO[r, c], atol=0.05)
    far = (int(start[1]), int(start[0]))
    assert np.allclose(shown[far], PHOTO[far], atol=1e-6)
    assert np.allclose(shown[100, 100], PHOTO[100, 100], atol=1e-6)
    w.doc.undo_stack.undo()
    assert dumps_graph(w.doc.graph) == loaded


@pytest.mark.slow
def test_modifier_drags_rotate_and_scale(scene_window):
    w = scene_window
    canvas = w.viewer.canvas
    x0, y0, yaw0, s0 = w.placement.object_position()
    here = QPointF(*_pixel_of_object(w))
    a = _widget(w, here.x(), here.y())
    drag(canvas, [a, a + QPointF(30, 0), a + QPointF(60, 0)], modifiers=Qt.KeyboardModifier.ControlModifier)
    x, y, yaw, s = w.placement.object_position()
    assert (x, y, s) == (x0, y0, s0) and yaw != yaw0
    drag(canvas, [a, a + QPointF(0, -20), a + QPointF(0, -40)], modifiers=Qt.KeyboardModifier.ShiftModifier)
    x, y, yaw2, s = w.placement.object_position()
    assert (x, y, yaw2) == (x0, y0, yaw) and s > s0
    assert w.doc.undo_stack.count() == 2
    wait(w)
    # a bigger disc: red further from the centre than before
    col, row = _pixel_of_object(w)
    probe = (int(row), int(col + DISC_RADIUS_PX * 1.1))
    assert w.viewer.canvas.array[probe][0] > 0.9


@pytest.mark.slow
def test_dragging_the_horizon_sets_the_pitch(scene_window):
    w = scene_window
    cam = scene.photo_camera(w.doc.graph)
    row0 = cam.horizon_row(1280, 720)
    assert 0 < row0 < 720
    target = row0 + 60.0
    drag(w.viewer.canvas, [lambda: _widget(w, 300, row0), lambda: _widget(w, 300, row0 + 30),
                           lambda: _widget(w, 300, target)], between=QApplication.processEvents)
    new = scene.photo_camera(w.doc.graph)
    assert new.pitch_deg != cam.pitch_deg
    assert abs(new.horizon_row(1280, 720) - target) < 0.5
    assert w.doc.undo_stack.count() == 1
    # the object did not move
    assert w.doc.graph.nodes["object"].params["x"] == 0.0


@pytest.mark.slow
def test_fast_drags_are_coalesced_and_the_newest_position_wins(scene_window):
    w = scene_window
    canvas = w.viewer.canvas
    before = w.service.worker.evaluations
    points = [_widget(w, 400 + 8 * k, 600) for k in range(40)]
    send_mouse(canvas, "press", points[0])
    for p in points[1:]:
        send_mouse(canvas, "move", p)   # no event processing between moves: a user faster than the worker
    send_mouse(canvas, "release", points[-1])
    wait(w)
    ran = w.service.worker.evaluations - before
    assert ran < 10, ran
    col, row = _pixel_of_object(w)
    end = (400 + 8 * 39, 600)
    assert abs(col - end[0]) < 0.6 and abs(row - end[1]) < 0.6
    assert w.viewer.canvas.array[end[1], end[0], 0] > 0.9


def _drag_recording(w, points):
    """Drag through ``points`` (widget coordinates), returning the results shown meanwhile
    (proxy scale, shape, canvas image size, caption) and those shown after the release."""
    canvas = w.viewer.canvas
    shown, after = [], []

    def record(res):
        (after if released else shown).append((res.proxy, np.asarray(res.value).shape, canvas.image_size(),
                                                canvas.caption, res.partial))

    released = False
    w.service.result_ready.connect(record)
    send_mouse(canvas, "press", points[0])
    for p in points[1:]:
        send_mouse(canvas, "move", p)
        for _ in range(20):
            QApplication.processEvents()
        wait(w)
    released = True
    send_mouse(canvas, "release", points[-1])
    wait(w)
    w.service.result_ready.disconnect(record)
    return shown, after


def test_the_drag_proxy_is_half_resolution_or_enough_for_a_1024_pixel_long_side():
    from app.window_common import drag_proxy
    assert [drag_proxy(s) for s in ((640, 360), (1280, 720), (1920, 1080), (2048, 1536), (2049, 1000),
                                    (3840, 2160), (1080, 3840), (7680, 4320))] == [2, 2, 2, 2, 3, 4, 4, 8]
    assert drag_proxy(None) == 2


@pytest.mark.slow
def test_drag_frames_are_half_resolution_proxies_and_the_release_is_full(scene_window):
    from app.settings import setting_bool
    from nodes.evaluate import Evaluator, proxy_picture
    w = scene_window
    assert w.proxy_while_dragging and w.proxy_action.isChecked()     # the default
    points = [_widget(w, 420 + 30 * k, 600) for k in range(6)]
    drag_frames, after = _drag_recording(w, points)
    assert drag_frames and all(p == 2 and s == (360, 640, 3) for p, s, *_ in drag_frames), drag_frames
    # a proxy frame covers the full-resolution rectangle: zoom, pan and overlays stay put
    assert all(size == (1280, 720) and "proxy 1/2" in cap for _, _, size, cap, _ in drag_frames)
    # on release the full-resolution frame is shown first, ahead of the rest of its full pass
    assert [a[4] for a in after] == [True, False], after
    assert all(p == 1 and s == (720, 1280, 3) and "proxy" not in cap for p, s, _, cap, _ in after)
    # the proxy frame of a position is the full frame there, area-averaged (but at the disc's edge)
    full = np.asarray(w.last_result.value)
    half = Evaluator(w.doc.graph.copy(), proxy=2).value("blend", "composite")
    diff = np.abs(half - proxy_picture(full, 2))
    assert np.median(diff) < 1e-4 and diff.mean() < 0.01
    # off: drag frames at full resolution, and the choice is remembered
    w.set_proxy_while_dragging(False)
    assert not setting_bool("proxy_while_dragging", True) and not w.proxy_action.isChecked()
    shown, after = _drag_recording(w, [_widget(w, 500 + 30 * k, 610) for k in range(4)])
    assert shown and all(p == 1 and s == (720, 1280, 3) for p, s, *_ in shown + after)


def test_placement_is_inactive_without_an_object_node(window):
    before = dumps_graph(window.doc.graph)
    drag(window.viewer.canvas, [_widget(window, 600, 600), _widget(window, 700, 620)])
    assert dumps_graph(window.doc.graph) == before
    assert window.doc.undo_stack.count() == 0


@pytest.mark.slow
def test_a_corrupt_object_file_is_reported(scene_window, boxes, tmp_path):
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")
    before = dumps_graph(scene_window.doc.graph)
    assert not scene_window.import_object(bad)
    assert any("broken.obj" in t for t in boxes.texts("critical"))
    assert dumps_graph(scene_window.doc.graph) == before


def _renderer_graph():
    # raw.json first: its composite is exactly the photo away from the object's
    # layers, so "changed only near the object" can be checked to 1e-6 (the
    # reflection network of default.json adds a faint R everywhere)
    for name in ("raw.json", "default.json"):
        p = RESOURCES_DIR / "graphs" / name
        if p.exists():
            g = load_graph(p)
            if scene.object_node(g) is not None and scene.camera_node(g) is not None:
                return p
    return None


#: Run in a subprocess: the renderer's EGL context belongs to the thread that
#: creates it, and in the app that is the evaluation worker thread.  In the
#: pytest process it must stay free for the renderer's own tests, which render
#: on the main thread.
_REAL_DRAG = r"""
import json, os, sys
import numpy as np
from PySide6.QtWidgets import QApplication
from app.main import _application
from app import scene
from app.gestures import drag
from app.window import MainWindow
from renderer.realtime import LayerRenderer
used = []          # which LayerRenderer served each render (a spy, the real render runs)
_render = LayerRenderer.render_scene       # the PRT Render node draws every graph as a scene
def _spy(self, *a, **k):
    used.append(id(self))
    return _render(self, *a, **k)
LayerRenderer.render_scene = _spy
app = _application()
w = MainWindow(autosave=False)
w.resize(1400, 900)
w.show()
assert w.load_template(sys.argv[1], demo=True)
assert w.service.wait_idle(300)
out = {"error": w.last_result.error}
if out["error"] is None:
    before = w.viewer.canvas.array.copy()
    end = (900.0, 560.0)
    at = lambda c, r: (lambda: w.viewer.canvas.photo_to_widget(c, r))
    drag(w.viewer.canvas, [at(640, 560), at(770, 560), at(*end)], between=QApplication.processEvents)
    assert w.service.wait_idle(300)
    x, y, _, _ = w.placement.object_position()
    col, row = scene.floor_to_pixel(scene.photo_camera(w.doc.graph), x, y, 1280, 720)
    after = w.viewer.canvas.array
    r0, r1, c0, c1 = int(end[1]) - 30, int(end[1]) + 5, int(end[0]) - 25, int(end[0]) + 25
    far = np.abs(after[:100, :200] - before[:100, :200]).max()
    out.update(col=col, row=row, near=float(np.abs(after[r0:r1, c0:c1] - before[r0:r1, c0:c1]).max()),
               far=float(far), steps=w.doc.undo_stack.count(), error=w.last_result.error,
               renders=len(used), renderers=len(set(used)))
w.doc.undo_stack.setClean()
print("RESULT " + json.dumps(out))
"""


@pytest.mark.gl
@pytest.mark.slow
def test_real_renderer_object_follows_the_mouse(tmp_path):
    from test_app_support import run_window_script
    path = _renderer_graph()
    if path is None:
        pytest.skip("no bundled graph has an 'object' and a 'camera' node yet (the PRT renderer nodes of "
                    "issue #3 are not in resources/graphs); this test runs as soon as one does")
    out = run_window_script(_REAL_DRAG, path, tmp_path=tmp_path, timeout=300)
    assert out["error"] is None, out["error"]
    # the object's floor point projects to where the mouse let go; the composite changed there only
    assert abs(out["col"] - 900.0) < 1 and abs(out["row"] - 560.0) < 1
    assert out["near"] > 0.02
    assert out["far"] < 1e-6
    assert out["steps"] == 1
    # every frame of the drag reused the worker thread's one renderer (its GL
    # buffers, shaders and view): a new one per frame cost 30 ms and leaked GL objects
    assert out["renders"] >= 2 and out["renderers"] == 1


def test_a_drag_s_waiting_move_goes_to_the_worker_as_soon_as_its_frame_is_answered(scene_window):
    """A move that the 30-a-second throttle holds back (app.viewer.MOVE_INTERVAL_MS) is applied when
    the worker answers with nothing newer to do (EvalService.before_next), not when the throttle's
    timer fires: the worker starts the next frame at once.  Here the timer never fires (stopped), yet
    the object ends where the mouse went and the composite shows it there."""
    w = scene_window
    canvas = w.viewer.canvas
    start = QPointF(*_pixel_of_object(w))
    first, second = (start.x() + 60.0, start.y() + 10.0), (start.x() + 140.0, start.y() + 25.0)
    send_mouse(canvas, "press", _widget(w, start.x(), start.y()))
    send_mouse(canvas, "move", _widget(w, *first))          # applied at once; the throttle starts
    send_mouse(canvas, "move", _widget(w, *second))         # held back by the throttle
    canvas._move_timer.stop()                               # ... whose timer now never fires
    wait(w)
    col, row = _pixel_of_object(w)
    assert abs(col - second[0]) < 0.6 and abs(row - second[1]) < 0.6
    shown = canvas.array
    k = shown.shape[0] / 720.0                                 # a drag frame may be a proxy one
    assert shown[int(second[1] * k), int(second[0] * k), 0] > 0.9      # the disc is drawn there
    send_mouse(canvas, "release", _widget(w, *second))
    wait(w)
    assert w.doc.undo_stack.count() == 1

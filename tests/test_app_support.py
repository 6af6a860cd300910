"""Shared fixtures of the app tests (imported by the test_app_* modules).

``boxes`` replaces the blocking QMessageBox calls by recorders; ``window``
is a main window on the demo (default graph), offscreen; the synthetic
``apptest_camera`` / ``apptest_object`` node types give the placement tests
an object that draws a red disc where the camera projects its floor
position, so they run before the PRT renderer exists.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtWidgets import QMessageBox  # noqa: E402

from nodes.registry import register  # noqa: E402
from nodes.schema import NodeSchema, Param, Port  # noqa: E402
from nodes.types import PortType  # noqa: E402

DISC_RADIUS_PX = 40.0


class Boxes:
    """Records message boxes instead of showing them."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str, str]] = []
        self.answer = QMessageBox.StandardButton.Discard

    def texts(self, kind: str | None = None) -> list[str]:
        return [f"{title}: {text}" for k, title, text in self.calls if kind is None or k == kind]


@pytest.fixture
def boxes(monkeypatch):
    rec = Boxes()

    def make(kind):
        def fn(parent, title, text, *args, **kwargs):
            rec.calls.append((kind, title, text))
            return rec.answer if kind == "question" else QMessageBox.StandardButton.Ok
        return staticmethod(fn)

    for kind in ("critical", "warning", "information", "question"):
        monkeypatch.setattr(QMessageBox, kind, make(kind))
    monkeypatch.setattr(QMessageBox, "about", make("about"))
    return rec


@pytest.fixture
def state_dir(tmp_path, monkeypatch):
    d = tmp_path / "state"
    monkeypatch.setenv("NEUCOMP_STATE_DIR", str(d))
    return d


def wait(window, timeout: float = 60.0) -> None:
    assert window.service.wait_idle(timeout), "the evaluation did not finish"


#: the generic demo graph (the default graph before the renderer existed):
#: its composite is the photo, so the tests know what the viewer must show
GENERIC_GRAPH = {
    "schema": 1, "app_version": "0.1.0",
    "nodes": {
        "photo": {"type": "load_image", "version": 1, "inputs": {},
                  "params": {"path": "$RESOURCES/demo/photo.png", "max_megapixels": 64.0, "downscale": False}},
        "light": {"type": "sh_light", "version": 1, "inputs": {},
                  "params": {"mode": "coefficients", "coefficients": [3.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0],
                             "panorama": "", "yaw_deg": 0.0, "intensity": 1.0, "window": True}},
        "blend": {"type": "blend", "version": 1, "params": {"shadow_gain": 1.0, "reflection_gain": 1.0},
                  "inputs": {"background": ["photo", "image"]}},
        "viewer": {"type": "viewer", "version": 1, "params": {}, "inputs": {"image": ["blend", "composite"]}},
        "export": {"type": "export_stack", "version": 1, "params": {"path": "out/layers.exr", "half": False},
                   "inputs": {"composite": ["blend", "composite"], "background": ["photo", "image"],
                              "sh": ["light", "sh"]}}},
    "ui": {"positions": {"photo": [0, 0], "light": [0, 160], "blend": [260, 0], "viewer": [520, 0],
                         "export": [520, 160]}}}


@pytest.fixture(scope="session")
def generic_graph(tmp_path_factory):
    import json
    path = tmp_path_factory.mktemp("graphs") / "generic.json"
    path.write_text(json.dumps(GENERIC_GRAPH))
    return path


@pytest.fixture
def make_window(qtbot, state_dir, boxes, generic_graph):
    from app.theme import apply_theme
    from app.window import MainWindow
    from PySide6.QtWidgets import QApplication
    apply_theme(QApplication.instance())
    made = []

    def make(demo: bool = True):
        from app.evaluation import shared_worker
        # the worker's cache is process-wide: start each test's window cold, so
        # what a test sees does not depend on which tests ran before it
        shared_worker().cache.clear()
        w = MainWindow()
        qtbot.addWidget(w)
        w.resize(1400, 900)
        w.show()
        if demo:
            w.load_template(generic_graph, demo=True)
            wait(w)
        made.append(w)
        return w

    yield make
    for w in made:
        w.doc.undo_stack.setClean()
        w.doc._forced_dirty = False
        w.close()


@pytest.fixture
def window(make_window):
    return make_window()


# ----------------------------------------------------------------- synthetic scene nodes
def _camera(ctx, inputs, params):
    from renderer.camera import PhotoCamera
    return {"camera": PhotoCamera(**{k: params[k] for k in ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg")})}


def _disc(ctx, inputs, params):
    """A red disc of DISC_RADIUS_PX * scale pixels centred on the projection
    of the floor point (x, y, 0), drawn with the camera's own projection."""
    cam, bg = inputs["camera"], inputs["background"]
    h, w = bg.shape[:2]
    (col, row), depth = cam.world_to_pixel(np.array([params["x"], params["y"], 0.0]), w, h)
    yy, xx = np.mgrid[0:h, 0:w]
    r = DISC_RADIUS_PX * params["scale"]
    inside = ((xx + 0.5 - col) ** 2 + (yy + 0.5 - row) ** 2 <= r * r) if depth > 0 else np.zeros((h, w), bool)
    alpha = inside.astype(np.float32)[..., None]
    colour = np.broadcast_to(np.asarray(params["albedo"], np.float32), (h, w, 3)) * alpha
    return {"alpha": np.ascontiguousarray(alpha), "colour": np.ascontiguousarray(colour, dtype=np.float32)}


def register_scene_nodes() -> None:
    from nodes.registry import _SCHEMAS
    if "apptest_object" in _SCHEMAS:
        return
    register(NodeSchema(
        "apptest_camera", "Test camera", "Test", "PhotoCamera from parameters", _camera,
        outputs=(Port("camera", PortType.CAMERA, "camera"),),
        params=(Param("fov_y_deg", "float", 55.0, "fov", 1.0, 170.0), Param("height_mm", "float", 1600.0, "h", 1.0, 1e5),
                Param("pitch_deg", "float", 20.0, "pitch", -89.0, 89.0), Param("roll_deg", "float", 0.0, "roll", -180.0, 180.0))))
    register(NodeSchema(
        "apptest_object", "Test object", "Test", "a red disc at the projected floor position", _disc,
        inputs=(Port("camera", PortType.CAMERA, "camera"), Port("background", PortType.IMAGE, "size")),
        outputs=(Port("alpha", PortType.MASK, "disc"), Port("colour", PortType.IMAGE, "red")),
        params=(Param("path", "path", "", "unused"), Param("x", "float", 0.0, "mm", -1e5, 1e5),
                Param("y", "float", 0.0, "mm", -1e5, 1e5), Param("yaw", "float", 0.0, "deg", -360.0, 360.0),
                Param("scale", "float", 1.0, "factor", 0.01, 100.0),
                Param("albedo", "floats", [1.0, 0.1, 0.1], "rgb", 0.0, 1.0, length=3))))


def scene_graph():
    """photo → blend ← test object (alpha, colour) ← test camera; → viewer."""
    from nodes.graph import Graph
    register_scene_nodes()
    g = Graph()
    g.add_node("load_image", "photo", {"path": "$RESOURCES/demo/photo.png"})
    g.add_node("apptest_camera", "camera")
    g.add_node("apptest_object", "object", {"y": 300.0})
    g.add_node("blend", "blend")
    g.add_node("viewer", "viewer")
    g.connect("camera", "camera", "object", "camera")
    g.connect("photo", "image", "object", "background")
    g.connect("photo", "image", "blend", "background")
    g.connect("object", "alpha", "blend", "alpha")
    g.connect("object", "colour", "blend", "colour")
    g.connect("blend", "composite", "viewer", "image")
    return g


#: the start of a :func:`run_window_script` script: the real main window on the graph file
#: ``sys.argv[1]``, evaluated (``w``, ``canvas``; ``idle()`` waits for the evaluations asked)
WINDOW_SCRIPT_START = r"""
import json, math, sys
import numpy as np
from PySide6.QtWidgets import QApplication
from app.main import _application
from app import scene
from app.gestures import drag
from app.window import MainWindow
app = _application()
w = MainWindow(autosave=False)
w.resize(1400, 900)
w.show()
assert w.open_graph(sys.argv[1], ask=False)
assert w.service.wait_idle(600)
canvas = w.viewer.canvas

def idle():
    QApplication.processEvents()
    assert w.service.wait_idle(600)
    QApplication.processEvents()
"""


def run_window_script(script: str, *args: str, tmp_path, timeout: float = 900.0) -> dict:
    """Run ``script`` with ``args`` in a fresh process (the real window and renderer: the
    renderer's EGL context belongs to the process's evaluation worker thread), offscreen, with
    its own state folder; returns the JSON of its last ``RESULT `` line (the test fails with
    the script's output when there is none or it failed)."""
    import json
    import os
    import subprocess
    import sys

    from resources import RESOURCES_DIR
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", NEUCOMP_STATE_DIR=str(tmp_path / "state"))
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    proc = subprocess.run([sys.executable, "-c", script, *map(str, args)], cwd=RESOURCES_DIR.parent, env=env,
                          capture_output=True, text=True, timeout=timeout)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stdout[-2000:] + proc.stderr[-3000:]
    return json.loads(lines[-1][7:])

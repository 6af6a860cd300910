"""The camera node's auto / manual mode (issue #16 item 1): the default graph's
camera comes from the photo, version-1 graphs stay manual, the EXR header
records the camera used, and an app edit of an auto camera makes it manual in
one undo step."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from nodes.evaluate import Evaluator
from nodes.graph import Graph
from nodes.graph_file import load_graph
from renderer.camera import PhotoCamera
from renderer.camera_estimate import estimate_camera
from renderer.camera_scenes import render_scene
from renderer.image_io import read_image, write_image
from resources import RESOURCES_DIR

GRAPHS = Path(RESOURCES_DIR) / "graphs"
DEMO = Path(RESOURCES_DIR) / "demo"


def _camera(graph, port="camera"):
    return Evaluator(graph).evaluate([("camera", port)])[("camera", port)]


def _auto_graph(photo: Path) -> Graph:
    g = Graph()
    g.add_node("load_image", "photo", {"path": str(photo)})
    g.add_node("camera", "camera", {"fov_y_deg": 47.0, "height_mm": 1234.0, "pitch_deg": 30.0, "roll_deg": 0.0,
                                    "mode": "auto"})
    g.connect("photo", "info", "camera", "photo")
    return g


def test_version_1_graphs_load_manual_and_keep_their_camera():
    for name in ("full.json", "raw.json"):
        data = json.loads((GRAPHS / name).read_text())
        assert data["nodes"]["camera"]["version"] == 1
        g = load_graph(GRAPHS / name)
        assert g.node("camera").params["mode"] == "manual"
        p = data["nodes"]["camera"]["params"]
        assert _camera(g) == PhotoCamera(p["fov_y_deg"], p["height_mm"], p["pitch_deg"], p["roll_deg"])


def test_default_graph_camera_is_auto_fed_by_the_photo():
    g = load_graph(GRAPHS / "default.json")
    assert g.node("camera").params["mode"] == "auto"
    assert g.inputs_of("camera") == {"photo": ("photo", "info")}
    assert g.inputs_of("export")["camera_info"] == ("camera", "info")


@pytest.mark.slow
def test_auto_uses_the_estimate_of_the_photo_and_the_nodes_height(tmp_path):
    truth = PhotoCamera(50.0, 1500.0, 22.0, 5.0)
    photo = tmp_path / "room.png"
    write_image(photo, render_scene("indoor", truth, 320, 240, seed=4))
    g = _auto_graph(photo)
    cam = _camera(g)
    est = estimate_camera(read_image(photo).rgb)          # the estimate, computed independently
    assert est.source == "lines"
    assert cam.fov_y_deg == pytest.approx(est.fov_y_deg) and cam.pitch_deg == pytest.approx(est.pitch_deg)
    assert cam.roll_deg == pytest.approx(-est.roll_deg)   # the node keeps PhotoCamera's sign
    assert cam.height_mm == 1234.0
    assert abs(cam.pitch_deg - 22.0) < 1.0 and abs(cam.roll_deg - 5.0) < 1.0
    info = _camera(g, "info")
    assert info["mode"] == "auto" and info["sources"]["pitch_deg"] == "lines"
    assert info["sources"]["height_mm"] == "manual" and info["estimate"]["source"] == "lines"
    # manual: the parameters again, whatever the photo says
    g.set_param("camera", "mode", "manual")
    assert _camera(g) == PhotoCamera(47.0, 1234.0, 30.0, 0.0)


def test_auto_without_lines_falls_back_to_the_nodes_values_with_a_note(tmp_path):
    photo = tmp_path / "grey.png"
    write_image(photo, np.full((120, 160, 3), 0.3, np.float32))
    g = _auto_graph(photo)
    ev = Evaluator(g)
    out = ev.evaluate([("camera", "camera"), ("camera", "info")])
    assert out[("camera", "camera")] == PhotoCamera(47.0, 1234.0, 30.0, 0.0)
    assert set(out[("camera", "info")]["sources"].values()) == {"manual"}
    notes = " ".join(ev.last_report.runs["camera"].notes)
    assert "pitch_deg 30" in notes and "too few consistent line segments" in notes
    g.disconnect("camera", "photo")
    ev = Evaluator(g)
    assert ev.evaluate([("camera", "camera")])[("camera", "camera")] == PhotoCamera(47.0, 1234.0, 30.0, 0.0)
    assert "no photo is connected" in " ".join(ev.last_report.runs["camera"].notes)


@pytest.mark.slow
def test_exr_header_records_the_camera_and_its_sources(tmp_path):
    from renderer.layer_stack import read_layer_stack
    truth = PhotoCamera(60.0, 1500.0, 15.0, -4.0)
    photo = tmp_path / "street.png"
    write_image(photo, render_scene("outdoor", truth, 320, 240, seed=5))
    g = _auto_graph(photo)
    g.add_node("export_stack", "export", {"path": str(tmp_path / "out.exr")})
    g.connect("photo", "image", "export", "background")
    g.connect("camera", "info", "export", "camera_info")
    Evaluator(g).evaluate(["export"])
    meta = read_layer_stack(tmp_path / "out.exr").metadata
    cam = meta["camera"]
    used = _camera(g)
    for k in ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg"):
        assert cam[k] == pytest.approx(getattr(used, k))
    assert cam["mode"] == "auto" and cam["sources"]["height_mm"] == "manual"
    assert cam["sources"]["roll_deg"] in ("lines", "manual") and "estimate" in cam
    assert math.isclose(cam["pitch_deg"], 15.0, abs_tol=1.0)


def test_values_in_use_are_the_auto_cameras(tmp_path):
    from nodes.library.camera_nodes import values_in_use
    photo = tmp_path / "room.png"
    write_image(photo, render_scene("indoor", PhotoCamera(50.0, 1500.0, 22.0, 5.0), 320, 240, seed=4))
    g = _auto_graph(photo)
    used = _camera(g)
    assert values_in_use("camera", g.node("camera").params) == pytest.approx(used.to_dict())
    g.set_param("camera", "mode", "manual")
    assert values_in_use("camera", g.node("camera").params) == PhotoCamera(47.0, 1234.0, 30.0, 0.0).to_dict()

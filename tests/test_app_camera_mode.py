"""An app edit of an auto camera's value makes it manual, in one undo step (issue #16 item 1)."""
from __future__ import annotations

import pytest

from test_app_support import boxes, generic_graph, make_window, state_dir, wait  # noqa: F401

from nodes.evaluate import Evaluator
from nodes.graph import Graph
from renderer.camera import PhotoCamera
from renderer.camera_scenes import render_scene
from renderer.image_io import write_image

pytestmark = [pytest.mark.gui]


def _auto_graph(photo) -> Graph:
    g = Graph()
    g.add_node("load_image", "photo", {"path": str(photo)})
    g.add_node("camera", "camera", {"fov_y_deg": 47.0, "height_mm": 1234.0, "pitch_deg": 30.0, "roll_deg": 0.0,
                                    "mode": "auto"})
    g.connect("photo", "info", "camera", "photo")
    return g


def _camera(graph):
    return Evaluator(graph).evaluate([("camera", "camera")])[("camera", "camera")]


def test_an_app_edit_of_an_auto_camera_makes_it_manual_in_one_undo_step(make_window, tmp_path):
    from app.commands import SetParamsCommand
    from nodes.library.camera_nodes import LAST_AUTO
    truth = PhotoCamera(50.0, 1500.0, 22.0, 5.0)
    photo = tmp_path / "room.png"
    write_image(photo, render_scene("indoor", truth, 320, 240, seed=4))
    w = make_window(demo=False)
    g = _auto_graph(photo)
    w.doc.replace(g, None)
    graph = w.doc.graph
    auto = _camera(graph)                     # what the auto camera uses (and LAST_AUTO records)
    assert LAST_AUTO["camera"]["fov_y_deg"] == pytest.approx(auto.fov_y_deg)
    assert w.doc.execute(SetParamsCommand(graph, "camera", {"pitch_deg": 25.0}))
    params = graph.node("camera").params
    assert params["mode"] == "manual" and params["pitch_deg"] == 25.0
    # the values not edited stay those the auto camera used, not the stale manual ones
    assert params["fov_y_deg"] == pytest.approx(auto.fov_y_deg) and params["roll_deg"] == pytest.approx(auto.roll_deg)
    assert w.doc.undo_stack.count() == 1
    w.doc.undo_stack.undo()
    params = graph.node("camera").params
    assert params["mode"] == "auto" and params["pitch_deg"] == 30.0 and params["fov_y_deg"] == 47.0
    # a manual camera's edit leaves its mode alone
    graph.set_param("camera", "mode", "manual")
    assert w.doc.execute(SetParamsCommand(graph, "camera", {"roll_deg": 1.0}))
    assert graph.node("camera").params["mode"] == "manual"

"""The viewer's light handle (app/placement.py, app/viewer.py) in the real
window on the default graph: the sun sits towards the estimated light;
dragging it a quarter turn round the object gives the estimate that azimuth
(SH Lighting's ``light_azimuth``) in one undo step, and the evaluated light
comes from there; the shadow falls on the side away from the sun before and
after; a line drawn along a "real shadow" puts the light opposite it."""
from __future__ import annotations

import pytest

from resources import RESOURCES_DIR
from test_app_support import WINDOW_SCRIPT_START, run_window_script

DEFAULT = RESOURCES_DIR / "graphs" / "default.json"

_REAL = WINDOW_SCRIPT_START + r"""
from app.placement import GIZMO_RADIUS_MM, LIGHT_HANDLE_RADII
from nodes.graph_file import dumps_graph
out = {"error": w.last_result.error, "light": scene.light_node(w.doc.graph)}

def value(target, graph):
    got = {}
    w.service.run_task([target], graph, lambda v, e: got.update(v=v, e=e))
    while "v" not in got:
        QApplication.processEvents()
        w.service.wait_idle(1)
    assert got["e"] is None, got["e"]
    return np.asarray(got["v"][target])

geo = canvas.geometry_size()
cam = w.placement.camera()
x, y, _, s = w.placement.object_position()
out["object_start"] = [x, y]
centre = cam.world_to_pixel(np.array([x, y, 0.0]), *geo)[0]

def centroid(graph):
    dark = value(("shadow", "shadow"), graph)[..., 0]       # S darkens: I = B(1 - S)...
    rows, cols = np.nonzero(dark > 0.02)
    wgt = dark[rows, cols]
    return np.array([np.sum(cols * wgt), np.sum(rows * wgt)]) / wgt.sum()

def shadow_side():
    # the shadow's shift when the light turns half round (the soft demo light's shadow is
    # mostly the contact shadow all round the object), against the sun's side (a cosine)
    g = w.doc.copy_graph()
    opposite = w.doc.copy_graph()
    opposite.set_param("light", "yaw_deg", g.nodes["light"].params["yaw_deg"] + 180.0)
    shift = centroid(g) - centroid(opposite)
    sun = np.array(w.placement.light_handle(*geo)) - centre
    return float(shift @ sun / (np.linalg.norm(shift) * np.linalg.norm(sun)))

loaded = w.doc.loaded_text
out["handle"] = w.placement.light_handle(*geo, canvas._light_min_px())
out["hint"] = "drag the sun handle = turn the light (the shadows turn round the object)" in canvas.gesture_lines()
az0 = w.placement.light_azimuth()
sh0 = w._light_evaluated[0].copy()
out["side_before"] = shadow_side()
steps = w.doc.undo_stack.count()
hx, hy = w.placement.light_handle(*geo, canvas._light_min_px())      # where the viewer draws it
fx, fy = scene.floor_point(cam, hx, hy, *geo)
r = math.hypot(fx - x, fy - y)
out["radius"] = [r, LIGHT_HANDLE_RADII * GIZMO_RADIUS_MM * s]
def at(t):
    a = math.radians(az0 + 90.0 * t)
    px = cam.world_to_pixel(np.array([x + r * math.cos(a), y + r * math.sin(a), 0.0]), *geo)[0]
    return lambda: canvas.photo_to_widget(float(px[0]), float(px[1]))
drag(canvas, [at(t) for t in np.linspace(0.0, 1.0, 8)], between=QApplication.processEvents)
idle()
lp = w.doc.graph.nodes["light"].params
out["yaw"], out["given"] = lp["yaw_deg"], [lp["light_azimuth"], lp["light_azimuth_deg"]]
out["steps"] = w.doc.undo_stack.count() - steps
out["turn"] = (w.placement.light_azimuth() - az0 + 180.0) % 360.0 - 180.0
sh1, yaw1 = w._light_evaluated
# the estimate made again with the light's azimuth given: its dominant direction is there
out["evaluated_turn"] = (math.degrees(math.atan2(sh1[1], sh1[3])) - az0 + 180.0) % 360.0 - 180.0
out["c0_kept"] = float(sh1[0] / sh0[0])
out["side_after"] = shadow_side()
out["selected"] = w.editor.selected_ids()
w.doc.undo_stack.undo()
out["undo"] = dumps_graph(w.doc.graph) == loaded
idle()

# Ctrl+Shift-drag along a "real shadow" on the floor, 1 m long, pointing 30 degrees from +X,
# beside the object: the light turns to come from 210 degrees, one undo step
from PySide6.QtCore import Qt
steps = w.doc.undo_stack.index()          # the handle's step was undone: a new one replaces it
sx, sy = x + 300.0, y - 200.0
def floor_at(t):
    a = math.radians(30.0)
    px = cam.world_to_pixel(np.array([sx + 1000.0 * t * math.cos(a), sy + 1000.0 * t * math.sin(a), 0.0]), *geo)[0]
    return lambda: canvas.photo_to_widget(float(px[0]), float(px[1]))
seen = []
def between():
    QApplication.processEvents()
    seen.append(w.placement.shadow_line is not None and w.placement.mode == "shadow")
drag(canvas, [floor_at(t) for t in np.linspace(0.0, 1.0, 6)],
     modifiers=Qt.KeyboardModifier.ControlModifier | Qt.KeyboardModifier.ShiftModifier, between=between)
idle()
sh2 = w._light_evaluated[0]
out["shadow"] = {"azimuth": w.placement.light_azimuth(), "steps": w.doc.undo_stack.index() - steps,
                 "evaluated": math.degrees(math.atan2(sh2[1], sh2[3])),
                 "drawn": all(seen), "after": w.placement.shadow_line, "object": w.placement.object_position(),
                 "selected": w.editor.selected_ids()}
w.doc.undo_stack.undo()
out["shadow_undo"] = dumps_graph(w.doc.graph) == loaded
print("RESULT " + json.dumps(out))
"""


@pytest.mark.gl
@pytest.mark.slow
@pytest.mark.gui
def test_the_light_handle_turns_the_light_and_its_shadow(tmp_path):
    out = run_window_script(_REAL, DEFAULT, tmp_path=tmp_path)
    assert out["error"] is None and out["light"] == "light", out
    assert out["handle"] is not None and out["hint"], out
    assert out["radius"][0] >= out["radius"][1] - 1.0, out      # at least its radius from the object
    # a quarter turn round the object: the estimate's light azimuth given, +90 (to the mouse's floor
    # point), yaw_deg left alone, one undo step
    assert out["given"][0] == "given" and out["yaw"] == 0.0 and out["steps"] == 1, out
    assert abs(out["turn"] - 90.0) < 2.0, out
    # estimated again with that azimuth: the light is there (to the grid's 11.25° cells), as bright
    assert abs(out["evaluated_turn"] - 90.0) < 12.0 and 0.5 < out["c0_kept"] < 2.0, out
    # the shadow lies on the side away from the sun, before and after the turn
    assert out["side_before"] < -0.8 and out["side_after"] < -0.8, out
    assert out["selected"] == ["light"] and out["undo"], out
    # drawn along a real shadow: the light comes from the other way (210 degrees), the object stays put
    shadow = out["shadow"]
    assert abs((shadow["azimuth"] - 210.0 + 180.0) % 360.0 - 180.0) < 1.0, shadow
    assert abs((shadow["evaluated"] - 210.0 + 180.0) % 360.0 - 180.0) < 12.0, shadow
    assert shadow["steps"] == 1 and shadow["drawn"] and shadow["after"] is None, shadow
    assert shadow["object"][:2] == [out["object_start"][0], out["object_start"][1]], shadow
    assert shadow["selected"] == ["light"] and out["shadow_undo"], out


def test_the_handle_follows_the_light_node_and_its_yaw():
    import math

    import numpy as np

    from app import scene
    from app.document import Document
    from app.placement import PlacementController
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    g = load_graph(DEFAULT)
    assert scene.light_node(g) == "light"
    sh = np.asarray(Evaluator(g).evaluate([("light", "sh")])[("light", "sh")], dtype=np.float64)
    evaluated = {"v": None}
    pc = PlacementController(Document(g), lighting=lambda: evaluated["v"])
    assert pc.light_azimuth() is None                  # not evaluated yet: no handle
    evaluated["v"] = (sh, 0.0)
    az = pc.light_azimuth()
    assert az == pytest.approx(math.degrees(math.atan2(sh[1], sh[3])))
    g.set_param("light", "yaw_deg", 30.0)              # set since the evaluation: the handle turns at once
    assert pc.light_azimuth() == pytest.approx(az + 30.0)
    at = pc.light_handle(1280, 720)
    assert at is not None and pc.light_hit(at[0] + 3.0, at[1], 1280, 720, 5.0)
    assert not pc.light_hit(at[0] + 8.0, at[1], 1280, 720, 5.0)
    x, y, _, _ = pc.object_position()
    centre = pc.camera().world_to_pixel(np.array([x, y, 0.0]), 1280, 720)[0]
    near = math.hypot(at[0] - centre[0], at[1] - centre[1])
    assert pc.light_handle(1280, 720, min_px=0.5 * near) == pytest.approx(at)     # far enough already
    far = pc.light_handle(1280, 720, min_px=2.0 * near)                          # pushed out along its line
    assert math.hypot(far[0] - centre[0], far[1] - centre[1]) == pytest.approx(2.0 * near, rel=0.03)
    cross = (at[0] - centre[0]) * (far[1] - centre[1]) - (at[1] - centre[1]) * (far[0] - centre[0])
    assert abs(cross) < 1e-3 * near * near
    ambient = sh.copy()
    ambient[[1, 3]] = 0.0                              # light from straight above: no azimuth to turn
    evaluated["v"] = (ambient, 30.0)
    assert pc.light_azimuth() is None and pc.light_handle(1280, 720) is None
    g.disconnect("render", "sh")                       # the render's light comes from elsewhere: no handle
    assert scene.light_node(g) is None

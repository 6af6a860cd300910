"""Several objects in the app (issue 16): the chain edits of app/scene.py, and
the real window on resources/graphs/several_objects.json: clicking each
object selects its node, Duplicate / Delete change the render's mask layers,
undo and redo give the graph bytes back, and dragging one object into
another stops at contact or sets it on top."""
from __future__ import annotations

import math

import pytest

from app import scene
from nodes.graph_file import dumps_graph, load_graph
from resources import RESOURCES_DIR
from test_app_support import run_window_script

SEVERAL = RESOURCES_DIR / "graphs" / "several_objects.json"
DEFAULT = RESOURCES_DIR / "graphs" / "default.json"


def _apply(graph, edit: scene.ChainEdit) -> None:
    """The chain edit with the engine's calls (what the app's commands call)."""
    for n in edit.remove:
        graph.remove_node(n)
    for dst, port in edit.unlink:
        graph.disconnect(dst, port)
    for n, t, p in edit.add:
        graph.add_node(t, n, p)
    for link in edit.links:
        graph.connect(*link)


def test_object_nodes_in_scene_order():
    g = load_graph(SEVERAL)
    assert scene.render_node(g) == "render"
    assert scene.object_nodes(g) == ["teapot", "sphere", "mug"]
    assert scene.selected_object(g, None) == "mug"
    assert scene.selected_object(g, "teapot") == "teapot"
    assert scene.selected_object(g, "camera") == "mug"
    d = load_graph(DEFAULT)
    assert scene.object_nodes(d) == ["object"]


def test_add_to_a_chain_and_to_object_placement_wiring():
    g = load_graph(SEVERAL)
    edit = scene.add_object(g, {"path": "$RESOURCES/objects/mug.ply", "x": 300.0}, "mug")
    assert edit.select == "mug_2"
    _apply(g, edit)
    assert scene.object_nodes(g) == ["teapot", "sphere", "mug", "mug_2"]
    assert g.nodes["mug_2"].params["x"] == 300.0
    # object + placement wiring becomes a scene chain in the same edit
    d = load_graph(DEFAULT)
    edit = scene.add_object(d, {"path": "$RESOURCES/objects/sphere.ply"}, "sphere.ply")
    assert ("render", "object") in edit.unlink and ("render", "placement") in edit.unlink
    _apply(d, edit)
    assert ("render", "object") not in d.links and ("render", "placement") not in d.links
    assert scene.object_nodes(d) == ["object", "sphere_ply"]
    assert d.links[("render", "scene")] == ("sphere_ply", "scene")


def test_delete_relinks_the_neighbours_and_duplicate_copies():
    for gone, rest, select in (("sphere", ["teapot", "mug"], "teapot"), ("teapot", ["sphere", "mug"], "sphere"),
                               ("mug", ["teapot", "sphere"], "sphere")):
        g = load_graph(SEVERAL)
        edit = scene.delete_object(g, gone)
        assert edit.select == select
        _apply(g, edit)
        assert scene.object_nodes(g) == rest, gone
    g = load_graph(SEVERAL)
    edit = scene.duplicate_object(g, "teapot", {"x": 10.0})
    _apply(g, edit)
    assert scene.object_nodes(g)[-1] == "teapot_2"
    copy = dict(g.nodes["teapot_2"].params)
    assert copy.pop("x") == 10.0
    assert copy == {k: v for k, v in g.nodes["teapot"].params.items() if k != "x"}


def test_new_node_ids():
    g = load_graph(SEVERAL)
    assert scene.new_node_id(g, "teapot") == "teapot_2"
    assert scene.new_node_id(g, "my mug (1)") == "my_mug_1"
    assert scene.new_node_id(g, "3d") == "object_3d"
    assert scene.new_node_id(g, "...") == "object"


#: Run in a subprocess, like tests/test_app_placement.py's real renderer test:
#: the renderer's EGL context belongs to the evaluation worker thread.
_REAL = r"""
import json, sys
import cv2
import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication
from app.main import _application
from app import scene
from app.gestures import drag, send_mouse
from app.window import MainWindow
from nodes.graph_file import dumps_graph
from renderer import picking
from resources import RESOURCES_DIR
app = _application()
w = MainWindow(autosave=False)
w.resize(1400, 900)
w.show()
w.activateWindow()
assert w.open_graph(sys.argv[1], ask=False)
assert w.service.wait_idle(600)
out = {"error": w.last_result.error}
canvas = w.viewer.canvas

def idle():
    QApplication.processEvents()
    assert w.service.wait_idle(600)
    QApplication.processEvents()

def masks():
    got = {}
    w.service.run_task([("render", "masks")], w.doc.copy_graph(), lambda v, e: got.update(v=v, e=e))
    while "v" not in got:
        QApplication.processEvents()
        w.service.wait_idle(1)
    assert got["e"] is None, got["e"]
    return next(iter(got["v"].values()))

def inside(mask):
    # the pixel deepest inside the object's matte (farthest from its edge)
    m = (mask[..., 0] > 0.5).astype(np.uint8)
    d = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    r, c = np.unravel_index(int(np.argmax(d)), d.shape)
    return float(c) + 0.5, float(r) + 0.5

def widget(c, r):
    return canvas.photo_to_widget(c, r)

def click(c, r):
    send_mouse(canvas, "press", widget(c, r))
    send_mouse(canvas, "release", widget(c, r))
    QApplication.processEvents()

first = masks()
out["layers"] = sorted(k for k in first if k.startswith("mask_"))
loaded = w.doc.loaded_text
sel = {}
for name in ("teapot", "sphere", "mug"):
    click(*inside(first[f"mask_{name}"]))
    sel[name] = [w.placement.object_id(), w.editor.selected_ids(), w.props.node_id]
out["selected"] = sel
out["click_steps"] = w.doc.undo_stack.count()
out["click_bytes"] = dumps_graph(w.doc.graph) == loaded
# duplicate the mug (selected last), then delete the copy: the viewer's Ctrl+D and Delete
# (the node graph's Ctrl+D and Delete, for nodes, do not fire with the focus in the viewer)
canvas.setFocus()
QApplication.processEvents()
n_nodes = len(w.doc.graph.nodes)
QTest.keyClick(canvas, Qt.Key.Key_D, Qt.KeyboardModifier.ControlModifier)
idle()
out["dup_selected"] = w.placement.object_id()
out["dup_layers"] = sorted(k for k in masks() if k.startswith("mask_"))
out["dup_objects"] = scene.object_nodes(w.doc.graph)
after_dup = dumps_graph(w.doc.graph)
out["dup_free"] = picking.interpenetrates(w.placement.objects(), out["dup_selected"])
QTest.keyClick(canvas, Qt.Key.Key_Delete)
idle()
out["del_nodes"] = len(w.doc.graph.nodes) - n_nodes
out["del_layers"] = sorted(k for k in masks() if k.startswith("mask_"))
after_del = dumps_graph(w.doc.graph)
out["steps"] = w.doc.undo_stack.count()
w.doc.undo_stack.undo()
out["undo1"] = dumps_graph(w.doc.graph) == after_dup
w.doc.undo_stack.undo()
out["undo2"] = dumps_graph(w.doc.graph) == loaded
w.doc.undo_stack.redo(); w.doc.undo_stack.redo()
out["redo"] = dumps_graph(w.doc.graph) == after_del
w.doc.undo_stack.undo(); w.doc.undo_stack.undo()
idle()

# drop the mug on the sphere: grab the mug, let go over the sphere
m = masks()
start, onto = inside(m["mask_mug"]), inside(m["mask_sphere"])
path = [lambda t=t: widget(start[0] + (onto[0] - start[0]) * t, start[1] + (onto[1] - start[1]) * t)
        for t in np.linspace(0.0, 1.0, 10)]
drag(canvas, path, between=QApplication.processEvents)
idle()
objs = w.placement.objects()
p = w.doc.graph.nodes["mug"].params
out["climb"] = {"z": p["z"], "rest": picking.rest_height(objs, "mug", p["x"], p["y"]),
                "free": picking.interpenetrates(objs, "mug"), "steps": w.doc.undo_stack.count(),
                "on": picking.on_footprint(objs, "mug", p["x"], p["y"]),
                "move": None if w.placement.last_move is None else w.placement.last_move.climbed}
w.doc.undo_stack.undo()
out["climb_undo"] = dumps_graph(w.doc.graph) == loaded
idle()

# slide the sphere along the floor: out of the mug it overlaps as loaded
# (400 mm to the right), then back towards it; the cursor moves through floor
# points it sees, to one where the sphere would pass into the mug
objs = w.placement.objects()
W, H = canvas.geometry_size()
cam = w.placement.camera()
start = inside(masks()["mask_sphere"])
send_mouse(canvas, "press", widget(*start))
QApplication.processEvents()
off = w.placement._offset
sp, tp = (w.doc.graph.nodes[n].params for n in ("sphere", "mug"))
a, b = np.array([sp["x"], sp["y"]]), np.array([tp["x"], tp["y"]])
end_px, target, cursor = None, None, []
away = a + np.array([400.0, 0.0])
out["overlap_at_start"] = picking.interpenetrates(objs, "sphere")
targets = [a + f * (away - a) for f in np.linspace(0.0, 1.0, 9)]
targets += [away + f * (b - away) for f in np.linspace(0.0, 1.0, 201)]
for t in targets:
    px = scene.floor_to_pixel(cam, t[0] - off[0], t[1] - off[1], W, H)
    if px is None:
        continue
    hit = picking.pick(cam, W, H, px, objs, exclude=["sphere"])
    if hit is None or hit.kind != "floor" or picking.on_footprint(objs, "sphere", *t) is not None:
        continue
    cursor.append(px)
    if len(cursor) > 9 and picking.interpenetrates(objs, "sphere", t[0], t[1], 0.0):
        end_px, target = px, t
        break
out["slide_target"] = None if target is None else [float(v) for v in target]
if end_px is not None:
    for px in cursor[:9] + cursor[9::max(1, (len(cursor) - 9) // 12)] + [end_px]:
        send_mouse(canvas, "move", widget(*px))
        QApplication.processEvents()
send_mouse(canvas, "release", widget(*(end_px if end_px is not None else start)))
idle()
objs = w.placement.objects()
p = w.doc.graph.nodes["sphere"].params
mv = w.placement.last_move
out["slide"] = {"x": p["x"], "y": p["y"], "z": p["z"], "free": picking.interpenetrates(objs, "sphere"),
                "contact": None if mv is None else mv.contact, "steps": w.doc.undo_stack.count(),
                "away": [float(v) for v in away]}
w.doc.undo_stack.undo()
idle()

# a mesh file dropped on the viewer adds an object where it was dropped
loaded = w.doc.loaded_text
teapot = str(RESOURCES_DIR / "objects" / "teapot.ply")
w.open_files([teapot], (900.0, 640.0))
idle()
nodes = scene.object_nodes(w.doc.graph)
new = w.doc.graph.nodes[nodes[-1]].params
cam = w.placement.camera()
out["dropped"] = {"objects": nodes, "layers": sorted(k for k in masks() if k.startswith("mask_")),
                  "pixel": list(scene.floor_to_pixel(cam, new["x"], new["y"], *canvas.geometry_size())),
                  "steps": w.doc.undo_stack.count(), "selected": w.placement.object_id()}
w.doc.undo_stack.undo()
out["dropped"]["undo"] = dumps_graph(w.doc.graph) == loaded
idle()
# dropped on the sphere: its base at the sphere's top there
onto = inside(masks()["mask_sphere"])
w.open_files([teapot], onto)
idle()
new = w.doc.graph.nodes[scene.object_nodes(w.doc.graph)[-1]].params
objs = w.placement.objects()
out["dropped_on"] = {"z": new["z"], "top": picking.top_at(objs, new["x"], new["y"], exclude=["teapot_2"]),
                     "names": [o.name for o in objs]}
w.doc.undo_stack.undo()
out["dropped_on"]["undo"] = dumps_graph(w.doc.graph) == loaded

# File > Import Object puts the file into the selected object of several
w.editor.select(["sphere"])
QApplication.processEvents()
mug = str(RESOURCES_DIR / "objects" / "mug.ply")
out["import"] = {"ok": w.import_object(mug), "paths": {n: w.doc.graph.nodes[n].params["path"]
                                                       for n in scene.object_nodes(w.doc.graph)}}
w.doc.undo_stack.undo()
out["import"]["undo"] = dumps_graph(w.doc.graph) == loaded
idle()

# the default graph: one object on object + placement; adding one makes a scene chain in one step
assert w.open_graph(sys.argv[2], ask=False)
idle()
loaded = w.doc.loaded_text
out["default"] = {"layers": sorted(k for k in masks() if k.startswith("mask_")),
                  "objects": scene.object_nodes(w.doc.graph)}
w.object_actions.add(str(RESOURCES_DIR / "objects" / "sphere.ply"))
idle()
g = w.doc.graph
out["default"].update(after=scene.object_nodes(g), steps=w.doc.undo_stack.count(),
                      wiring=[("render", "object") in g.links, ("render", "placement") in g.links,
                              list(g.links.get(("render", "scene"), ()))],
                      after_layers=sorted(k for k in masks() if k.startswith("mask_")), error=w.last_result.error)
w.doc.undo_stack.undo()
out["default"]["undo"] = dumps_graph(w.doc.graph) == loaded
idle()

# Object > Add Real Box: a Real Box node beside the object, chained into the render's scene, one step
before = w.doc.undo_stack.index()
ok = w.object_actions.add_real_box()
idle()
g = w.doc.graph
boxes = scene.real_boxes(g)
obj = dict(g.nodes["object"].params)          # a copy: the later checks compare against it
canvas.grab()          # the viewer outlines it (painting must not fail)
out["real_box"] = {"ok": ok, "steps": w.doc.undo_stack.index() - before, "boxes": [b.name for b in boxes],
                   "right_of_object": bool(boxes) and boxes[0].x_mm > obj["x"] + 100.0,
                   "scene": list(g.links.get(("render", "scene"), ())), "objects": scene.object_nodes(g),
                   "error": w.last_result.error, "editor": w.editor.selected_ids()}
# dragged by its outline (away from the object and its gizmo), it slides on the floor, one undo step
from app.commands import SetParamsCommand
w.doc.execute(SetParamsCommand(g, "box", {"x": obj["x"] + 700.0}, "Box away"))
idle()
cam, geo = w.placement.camera(), canvas.geometry_size()
b0 = scene.real_boxes(g)[0]
c0 = scene.floor_to_pixel(cam, b0.x_mm, b0.y_mm, *geo)
at = w.placement.real_box_at(c0[0], c0[1], *geo)
steps = w.doc.undo_stack.index()
drag(canvas, [widget(*c0), widget(c0[0] + 40, c0[1]), widget(c0[0] + 80, c0[1])], between=QApplication.processEvents)
idle()
b1 = scene.real_boxes(g)[0]
end = scene.floor_point(cam, c0[0] + 80, c0[1], *geo)
out["real_box"]["drag"] = {"at": at, "dx": b1.x_mm - b0.x_mm, "to": [b1.x_mm - end[0], b1.y_mm - end[1]],
                           "object_still": g.nodes["object"].params["x"] == obj["x"],
                           "steps": w.doc.undo_stack.index() - steps, "editor": w.editor.selected_ids()}
# Ctrl-drag on its outline turns it, Shift-drag (upwards) scales it; the object stays
c1 = scene.floor_to_pixel(cam, b1.x_mm, b1.y_mm, *geo)
drag(canvas, [widget(*c1), widget(c1[0] + 60, c1[1])], modifiers=Qt.KeyboardModifier.ControlModifier,
     between=QApplication.processEvents)
idle()
b2 = scene.real_boxes(g)[0]
drag(canvas, [widget(*c1), widget(c1[0], c1[1] - 60)], modifiers=Qt.KeyboardModifier.ShiftModifier,
     between=QApplication.processEvents)
idle()
b3 = scene.real_boxes(g)[0]
out["real_box"]["turn"] = {"yaw": b2.yaw_deg - b1.yaw_deg, "scale": b3.width_mm / b2.width_mm,
                           "same_ratio": abs(b3.height_mm / b3.width_mm - b2.height_mm / b2.width_mm) < 1e-3,
                           "object": [g.nodes["object"].params[k] for k in ("x", "yaw", "scale")],
                           "object_before": [obj[k] for k in ("x", "yaw", "scale")]}
while w.doc.undo_stack.index() > before:
    w.doc.undo_stack.undo()
out["real_box"]["undo"] = dumps_graph(w.doc.graph) == loaded
w.doc.undo_stack.setClean()
print("RESULT " + json.dumps(out))
"""


@pytest.mark.gl
@pytest.mark.slow
@pytest.mark.gui
def test_several_objects_in_the_window(tmp_path):
    out = run_window_script(_REAL, SEVERAL, DEFAULT, tmp_path=tmp_path)
    assert out["error"] is None, out["error"]
    assert out["layers"] == ["mask_mug", "mask_sphere", "mask_teapot"]
    # a click on each object (inside its own matte) selects its node: viewer, node editor, properties
    for name, (selected, editor, props) in out["selected"].items():
        assert selected == name and editor == [name] and props == name, (name, out["selected"])
    assert out["click_steps"] == 0 and out["click_bytes"]
    # duplicate: a fourth object, selected, beside the mug and not in it; delete: three again
    assert out["dup_selected"] == "mug_2"
    assert out["dup_objects"] == ["teapot", "sphere", "mug", "mug_2"]
    assert out["dup_layers"] == ["mask_mug", "mask_mug_2", "mask_sphere", "mask_teapot"]
    assert out["dup_free"] == []
    assert out["del_layers"] == ["mask_mug", "mask_sphere", "mask_teapot"] and out["del_nodes"] == 0
    assert out["steps"] == 2 and out["undo1"] and out["undo2"] and out["redo"]
    # dropped on the sphere, the mug sits on it: raised, resting, not inside it; one undo step
    climb = out["climb"]
    assert climb["z"] > 0 and climb["move"] is True, climb
    assert abs(climb["z"] - climb["rest"]) < 0.01 and climb["free"] == [] and climb["steps"] == 1
    assert out["climb_undo"]
    # slid into the mug, the sphere stops short of the target, touching, on the floor
    assert out["slide_target"] is not None, "no floor target where the sphere would pass into the mug"
    assert out["overlap_at_start"] == []             # several_objects.json keeps its objects apart
    slide = out["slide"]
    assert slide["contact"] is True and slide["free"] == [] and slide["z"] == 0.0, slide
    tx, ty = out["slide_target"]
    ax, ay = slide["away"]
    # it stopped before the target (where it would be in the mug), on the way from where it was pulled out to
    assert math.hypot(slide["x"] - ax, slide["y"] - ay) < math.hypot(tx - ax, ty - ay)
    assert math.hypot(slide["x"] - ax, slide["y"] - ay) > 100.0
    assert slide["steps"] == 1
    # a dropped mesh: a fourth object where it was dropped, selected; undo gives the bytes back
    dropped = out["dropped"]
    assert dropped["objects"] == ["teapot", "sphere", "mug", "teapot_2"] and dropped["selected"] == "teapot_2"
    assert dropped["layers"] == ["mask_mug", "mask_sphere", "mask_teapot", "mask_teapot_2"]
    assert abs(dropped["pixel"][0] - 900.0) < 0.5 and abs(dropped["pixel"][1] - 640.0) < 0.5
    assert dropped["steps"] == 1 and dropped["undo"]
    # the default graph renders its one object; Add Object makes it a chain of two in one undo step
    default = out["default"]
    assert default["objects"] == ["object"] and default["layers"] == ["mask_object"]
    assert default["after"] == ["object", "sphere"] and default["steps"] == 1
    assert default["wiring"] == [False, False, ["sphere", "scene"]]
    assert default["after_layers"] == ["mask_object", "mask_sphere"] and default["error"] is None
    assert default["undo"]
    # Add Real Box: beside the object, at the end of the chain, rendered without error, one undo step
    box = out["real_box"]
    assert box["ok"] and box["steps"] == 1 and box["boxes"] == ["box"] and box["right_of_object"], box
    assert box["scene"] == ["box", "scene"] and box["objects"] == ["object"] and box["error"] is None, box
    assert box["editor"] == ["box"] and box["undo"], box
    moved = box["drag"]
    assert moved["at"] == "box" and moved["dx"] > 50.0 and moved["object_still"] and moved["steps"] == 1, moved
    assert moved["editor"] == ["box"], moved
    # the box's base centre ends where the cursor's floor point is (it was grabbed there)
    assert abs(moved["to"][0]) < 1.0 and abs(moved["to"][1]) < 1.0, moved
    turn = box["turn"]
    assert turn["yaw"] > 5.0 and turn["scale"] > 1.1 and turn["same_ratio"], turn
    assert turn["object"] == turn["object_before"], turn
    # Import Object: the selected object's file
    imported = out["import"]
    assert imported["ok"] and imported["undo"]
    assert imported["paths"]["sphere"].endswith("mug.ply")
    assert imported["paths"]["teapot"] == "$RESOURCES/objects/teapot.ply"
    assert imported["paths"]["mug"] == "$RESOURCES/objects/mug.ply"
    # a mesh dropped on the sphere stands on its top
    on = out["dropped_on"]
    assert on["undo"] and "teapot_2" in on["names"]
    # (the top 1 mm inside the face dropped on: on the sphere's slope, a little above the top at its origin)
    assert on["top"][0] == "sphere" and on["z"] > 100.0 and -0.01 < on["z"] - on["top"][1] < 5.0, on

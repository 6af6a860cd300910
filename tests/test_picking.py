"""renderer/picking.py against analytic geometry: 100 mm boxes and spheres of
radius 50 mm (trimesh), prepared with renderer.realtime.prepare_object."""
from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from renderer import picking
from renderer.camera import PhotoCamera
from renderer.multi_object import PlacedObject
from renderer.objects import Mesh
from renderer.placement import Placement
from renderer.realtime import prepare_object

PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}


def _prepare(tm, cache):
    v = np.asarray(tm.vertices, np.float64)
    v = v - [0.0, 0.0, v[:, 2].min()]
    return prepare_object(Mesh(v, tm.faces, np.full((len(v), 3), 0.8)), cache_dir=cache, **PRT_FAST)


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    cache = tmp_path_factory.mktemp("prt")
    return {"box": _prepare(trimesh.creation.box((100.0, 100.0, 100.0)), cache),
            "sphere": _prepare(trimesh.creation.icosphere(4, 50.0), cache)}


def _at(name, obj, x, y, z=0.0, yaw=0.0, scale=1.0):
    return PlacedObject(name, obj, Placement(x, y, yaw, scale, z))


CAM = PhotoCamera(fov_y_deg=50.0, height_mm=1000.0, pitch_deg=35.0, roll_deg=0.0)
W, H = 640, 480


def _pixel_of(point):
    px, depth = CAM.world_to_pixel(np.asarray(point, np.float64), W, H)
    assert float(depth) > 0
    return px


def test_pick_object_floor_and_nearest(shapes):
    box = shapes["box"]
    a = _at("a", box, 0.0, 1500.0)
    b = _at("b", box, 400.0, 1500.0, scale=2.0)
    # the centre of a's top face
    hit = picking.pick(CAM, W, H, _pixel_of([0.0, 1500.0, 100.0]), [a, b])
    assert hit.kind == "object" and hit.name == "a"
    assert np.allclose(hit.point_world, [0.0, 1500.0, 100.0], atol=0.5)
    assert np.allclose(hit.normal, [0.0, 0.0, 1.0], atol=1e-5)
    # b is scaled twice: its top at 200 mm
    hit = picking.pick(CAM, W, H, _pixel_of([400.0, 1500.0, 200.0]), [a, b])
    assert hit.name == "b" and abs(hit.point_world[2] - 200.0) < 0.5
    # the floor beside them
    hit = picking.pick(CAM, W, H, _pixel_of([-400.0, 1200.0, 0.0]), [a, b])
    assert hit.kind == "floor" and hit.name is None
    assert np.allclose(hit.point_world, [-400.0, 1200.0, 0.0], atol=1e-6)
    # behind a (its front face hides the floor point behind it): a, and excluded a: the floor
    behind = [0.0, 1560.0, 0.0]
    hit = picking.pick(CAM, W, H, _pixel_of(behind), [a, b])
    assert hit.name == "a" and hit.normal[1] < -0.99      # the face towards the camera (-Y)
    hit = picking.pick(CAM, W, H, _pixel_of(behind), [a, b], exclude=["a"])
    assert hit.kind == "floor" and np.allclose(hit.point_world, behind, atol=1e-6)
    # a box in front hides the one behind: the nearest wins
    front = _at("front", box, 0.0, 1200.0, scale=3.0)
    hit = picking.pick(CAM, W, H, _pixel_of([0.0, 1500.0, 100.0]), [a, front])
    assert hit.name == "front"
    # a raised box (set on another): its top at z + 100, picked in its own frame
    raised = _at("r", box, -300.0, 1500.0, z=100.0, yaw=30.0)
    hit = picking.pick(CAM, W, H, _pixel_of([-300.0, 1500.0, 200.0]), [a, raised])
    assert hit.name == "r" and abs(hit.point_world[2] - 200.0) < 0.5 and hit.normal[2] > 0.999
    # above the horizon, nothing
    level = PhotoCamera(fov_y_deg=50.0, height_mm=1000.0, pitch_deg=0.0, roll_deg=0.0)
    assert picking.pick(level, W, H, (320.0, 0.0), [a, b]) is None


def test_rest_height_boxes_and_spheres(shapes):
    box, sph = shapes["box"], shapes["sphere"]
    a = _at("a", box, 0.0, 0.0)
    m = _at("m", box, 500.0, 0.0)
    assert picking.rest_height([a, m], "m", 500.0, 0.0) == 0.0
    assert abs(picking.rest_height([a, m], "m", 30.0, -20.0) - 100.0) < 0.01
    # overlapping the edge by 5 mm is still on top; 5 mm clear of it is the floor
    assert abs(picking.rest_height([a, m], "m", 95.0, 0.0) - 100.0) < 0.01
    assert picking.rest_height([a, m], "m", 105.0, 0.0) == 0.0
    # on a stack: a box on a box is set on the upper one
    upper = _at("u", box, 0.0, 0.0, z=100.0)
    assert abs(picking.rest_height([a, upper, m], "m", 0.0, 0.0) - 200.0) < 0.01
    # a sphere on a sphere, offset by dx: the centres 100 mm apart, z = sqrt(100² - dx²)
    s = _at("s", sph, 0.0, 0.0)
    t = _at("t", sph, 300.0, 0.0)
    for dx in (0.0, 40.0, 80.0):
        expect = math.sqrt(100.0 ** 2 - dx ** 2)
        assert abs(picking.rest_height([s, t], "t", dx, 0.0) - expect) < 0.03 * 100.0, dx
    assert picking.rest_height([s, t], "t", 101.0, 0.0) == 0.0
    # a sphere on a box rests on its lowest point: z = 100
    assert abs(picking.rest_height([a, t], "t", 10.0, 10.0) - 100.0) < 0.01


def test_slide_stops_at_contact(shapes):
    box, sph = shapes["box"], shapes["sphere"]
    a = _at("a", box, 0.0, 0.0)
    b = _at("b", box, 300.0, 0.0)
    move = picking.slide_to_contact([a, b], "b", (300.0, 0.0), (60.0, 0.0))
    assert move.contact and not move.climbed
    assert abs(move.x - 100.0) < 1.0 and move.y == 0.0 and move.z == 0.0
    assert picking.interpenetrates([a, b], "b", move.x, move.y, move.z) == []
    assert picking.interpenetrates([a, b], "b", move.x - 2.0, move.y, 0.0) == ["a"]
    # a path that passes beside the box is not stopped
    move = picking.slide_to_contact([a, b], "b", (300.0, 150.0), (-300.0, 150.0))
    assert not move.contact and (move.x, move.y) == (-300.0, 150.0)
    # turned 45°: its corner touches at 50 + 50·√2
    b45 = _at("b", box, 300.0, 0.0, yaw=45.0)
    move = picking.slide_to_contact([a, b45], "b", (300.0, 0.0), (60.0, 0.0))
    assert move.contact and abs(move.x - (50.0 + 50.0 * math.sqrt(2.0))) < 1.5
    # two spheres, off-centre: they touch where the centres are 100 mm apart
    s = _at("s", sph, 0.0, 0.0)
    t = _at("t", sph, 300.0, 60.0)
    move = picking.slide_to_contact([s, t], "t", (300.0, 60.0), (-300.0, 60.0))
    assert move.contact and abs(move.x - math.sqrt(100.0 ** 2 - 60.0 ** 2)) < 2.0


def test_slide_climbs_and_steps_down(shapes):
    box = shapes["box"]
    a = _at("a", box, 0.0, 0.0)
    b = _at("b", box, 300.0, 0.0)
    # the target is on a: it is set on top
    move = picking.slide_to_contact([a, b], "b", (300.0, 0.0), (20.0, 10.0))
    assert move.climbed and (move.x, move.y) == (20.0, 10.0) and abs(move.z - 100.0) < 0.01
    # from on top, sliding off the far edge brings it down to the floor
    on_top = _at("b", box, 20.0, 10.0, z=move.z)
    move = picking.slide_to_contact([a, on_top], "b", (20.0, 10.0), (-300.0, 10.0))
    assert not move.contact and move.z == 0.0 and move.x == -300.0
    # objects that interpenetrate at the start do not stop the move that pulls them apart
    inside = _at("b", box, 40.0, 0.0)
    assert picking.interpenetrates([a, inside], "b") == ["a"]
    move = picking.slide_to_contact([a, inside], "b", (40.0, 0.0), (400.0, 0.0))
    assert not move.contact and move.x == 400.0


def test_the_object_under_another_slides_out_from_under_it(shapes):
    # b rests on a; moving a, the two only touch (b's interval starts where a's ends)
    box = shapes["box"]
    a = _at("a", box, 0.0, 0.0)
    b = _at("b", box, 0.0, 0.0, z=100.0)
    assert picking.interpenetrates([a, b], "a") == []
    move = picking.slide_to_contact([a, b], "a", (0.0, 0.0), (300.0, 0.0))
    assert not move.contact and move.x == 300.0 and move.z == 0.0


def test_top_at(shapes):
    box, sph = shapes["box"], shapes["sphere"]
    objs = [_at("a", box, 0.0, 0.0), _at("b", box, 0.0, 0.0, z=100.0), _at("s", sph, 300.0, 0.0)]
    assert picking.top_at(objs, 10.0, 10.0) == ("b", pytest.approx(200.0, abs=0.01))
    assert picking.top_at(objs, 10.0, 10.0, exclude=["b"]) == ("a", pytest.approx(100.0, abs=0.01))
    assert picking.top_at(objs, 300.0, 0.0)[1] == pytest.approx(100.0, abs=0.1)
    assert picking.top_at(objs, 300.0, 30.0)[1] == pytest.approx(50.0 + math.sqrt(50.0 ** 2 - 30.0 ** 2), abs=1.0)
    assert picking.top_at(objs, 150.0, 0.0) == (None, 0.0)


def test_unknown_moving_name(shapes):
    with pytest.raises(KeyError):
        picking.rest_height([_at("a", shapes["box"], 0.0, 0.0)], "nope", 0.0, 0.0)

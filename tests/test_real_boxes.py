"""Real boxes (renderer/real_boxes.py, the Real Box node): the faces' unoccluded light against
its closed form, the ray-cast shadow numerators against brute-force integration, the holdout,
the floor they hide, the node and the app's scene chain, and one insertion against Mitsuba."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from renderer.errors import InputError
from renderer.real_boxes import RealBox, box_denominators, box_numerators, box_pixels, face_denominator
from renderer.sh import FLOOR_DENOMINATOR, sh_basis

ROOT = Path(__file__).resolve().parents[1]
#: Light from the right and above, a little behind the object: its shadow falls to the left.
KEY = np.array([0.8, 0.25, 0.5]) / np.linalg.norm([0.8, 0.25, 0.5])


def _lighting() -> np.ndarray:
    """A smooth key light plus sky: windowed so its radiance is positive."""
    window = np.array([1.0, 2 / 3, 2 / 3, 2 / 3, 0.25, 0.25, 0.25, 0.25, 0.25])
    return 3.0 * sh_basis(KEY) * window + np.array([1.0, 0, 0.3, 0, 0, 0, 0, 0, 0])


def test_the_top_face_sees_what_the_floor_sees():
    np.testing.assert_allclose(face_denominator((0, 0, 1)), FLOOR_DENOMINATOR, atol=2e-5)


def test_a_side_face_sees_a_quarter_sphere():
    """n = +X above the floor: ∫_{x>0, z>0} Y (x/π) dω in closed form: Y00's band gives
    Y00 · (π/2)/π, the x band Y1(x) · (π/3)/π, the z band Y1(z) · (2/3)/π; y's integral is 0."""
    d = face_denominator((1, 0, 0))
    y00 = sh_basis(np.array([0.0, 0.0, 1.0]))[0]
    k1 = sh_basis(np.array([1.0, 0.0, 0.0]))[3]          # the coefficient of x in Y_1,1
    assert abs(d[0] - y00 / 2) < 1e-4
    assert abs(d[3] - k1 / 3) < 1e-4
    assert abs(d[2] - k1 * (2 / 3) / math.pi) < 1e-4
    assert abs(d[1]) < 1e-4


def test_a_bad_box_is_named():
    with pytest.raises(InputError, match="'crate'.*height_mm"):
        RealBox("crate", 0, 0, 0, 100, 100, 0).validate()
    with pytest.raises(InputError, match="'crate'.*x_mm"):
        RealBox("crate", float("nan"), 0, 0, 100, 100, 100).validate()


@pytest.fixture(scope="module")
def sphere():
    from nodes.library.object_nodes import prepared_object
    from resources import RESOURCES_DIR
    return prepared_object(str(RESOURCES_DIR / "objects" / "sphere.ply"), 300.0, 20000, None, "mm")


def _scene(sphere, *boxes):
    from renderer.multi_object import PlacedObject
    from renderer.placement import Placement
    return (PlacedObject("object", sphere, Placement(0.0, 0.0, 0.0, 1.0, 0.0)), *boxes)


#: A box standing where the sphere's shadow falls (to its left), turned to face it.
BESIDE = RealBox("box", -420.0, 120.0, 15.0, 250.0, 250.0, 300.0)


#: A box 10 mm behind the teapot, its front face towards it and the camera: part of that face is
#: inside the teapot's bounding sphere (the teapot is 200 mm long), where the whole hemisphere is
#: sampled.
AGAINST = RealBox("box", 0.0, 197.0, 0.0, 300.0, 250.0, 300.0)


@pytest.fixture(scope="module")
def teapot():
    from nodes.library.object_nodes import prepared_object
    from resources import RESOURCES_DIR
    return prepared_object(str(RESOURCES_DIR / "objects" / "teapot.ply"), 200.0, 20000, None, "mm")


@pytest.mark.parametrize("which", ["beside", "against"])
def test_box_shadow_numerators_against_brute_force(sphere, teapot, which):
    """The cone-sampled numerators of the box pixels against a brute-force integral over a dense
    sphere of directions cast at the object: their sum within 3 %, each of the larger ones 30 %
    (25 stratified rays a pixel: measured up to 24 %; the network grid's upsampling averages them)."""
    from renderer.camera import PhotoCamera
    from renderer.multi_object import _hits
    from renderer.realtime_view import make_view
    view = make_view(PhotoCamera(fov_y_deg=55.0, height_mm=900.0, pitch_deg=25.0), 320, 240, 96)
    box, obj = (BESIDE, sphere) if which == "beside" else (AGAINST, teapot)
    pixels = box_pixels([box], view)
    assert pixels is not None and len(pixels.index) > 50
    placed = _scene(obj)[0]
    if which == "against":       # the case it is there for: box points inside the bounding sphere
        from renderer.multi_object import bounding_sphere
        centre, radius = bounding_sphere(placed.object, placed.placement)
        assert np.any(np.linalg.norm(pixels.points - centre, axis=1) < radius)
    got = box_numerators(pixels, [placed])
    k = 20000
    i = np.arange(k) + 0.5
    z = 1 - 2 * i / k
    r = np.sqrt(1 - z * z)
    phi = math.pi * (1 + 5 ** 0.5) * i
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)
    c = _lighting()
    want = np.zeros_like(got)
    for p in range(len(got)):
        n = pixels.normals[p]
        cos = dirs @ n
        keep = (cos > 0) & (dirs[:, 2] > 0)
        origins = np.repeat(pixels.points[p][None] + 1e-3 * n, keep.sum(), 0)
        hit = _hits(placed.object, placed.placement, origins, dirs[keep])
        w = cos[keep][hit] * (4 * math.pi / k) / math.pi
        want[p] = (sh_basis(dirs[keep][hit]) * w[:, None]).sum(0)
    lit_got, lit_want = got @ c, want @ c
    assert lit_want.sum() > 0.5          # the box does take a shadow here (measured ~3)
    assert abs(lit_got.sum() / lit_want.sum() - 1) < 0.03
    big = lit_want > 0.5 * lit_want.max()
    if which == "beside":    # the whole hemisphere's 25 rays against the cone's: noisier per pixel
        np.testing.assert_allclose(lit_got[big], lit_want[big], rtol=0.30)
    else:
        assert np.median(np.abs(lit_got[big] / lit_want[big] - 1)) < 0.3
    # the denominators: the faces the camera sees are the box's top and sides
    d = box_denominators(pixels)
    assert np.all(d[:, 0] > 0.14) and np.all(d[:, 0] <= FLOOR_DENOMINATOR[0] + 1e-6)


@pytest.mark.gl
def test_a_box_takes_the_shadow_and_hides_the_floor_behind_it(sphere):
    from renderer.camera import PhotoCamera
    from renderer.realtime import LayerRenderer
    cam = PhotoCamera(fov_y_deg=55.0, height_mm=900.0, pitch_deg=25.0)
    r = LayerRenderer()
    try:
        c = _lighting()
        alone = r.render_scene(_scene(sphere), cam, c, 320, 240, short_side=96)
        boxed = r.render_scene(_scene(sphere, BESIDE), cam, c, 320, 240, short_side=96)
        pixels = box_pixels([BESIDE], r.view(cam, 320, 240, 96))
        cover = pixels.coverage
        on_box = cover == 1.0
        # the box's pixels take a shadow the floor layers had nowhere there
        assert boxed.raw_shadow[on_box].max() > 0.1
        assert np.all(np.isfinite(boxed.raw_shadow)) and boxed.raw_shadow.max() <= 1.0
        # off the box, the layers are the scene's without it (the sphere is not hidden)
        off = cover == 0.0
        np.testing.assert_allclose(boxed.raw_shadow[off], alone.raw_shadow[off], atol=2e-3)
        np.testing.assert_allclose(boxed.alpha, alone.alpha, atol=1e-6)
        # the layers stay consistent: the shadow inputs sum to the raw shadow, sdiffn / sdiffd is it
        np.testing.assert_allclose(boxed.shadow_inputs.sum(-1, keepdims=True), boxed.raw_shadow, atol=1e-5)
        ratio = boxed.sdiffn / boxed.sdiffd
        np.testing.assert_allclose(np.minimum(ratio, 1.0), boxed.raw_shadow, atol=1e-5)

        # A box in front of the sphere, facing the camera, the light behind the camera:
        # it hides the sphere's lower half, and takes none of its shadow (the sphere is behind it).
        front = RealBox("front", 0.0, -420.0, 0.0, 500.0, 120.0, 320.0)
        back_light = 3.0 * sh_basis(np.array([0.0, -0.6, 0.8])) * np.array([1, 2 / 3, 2 / 3, 2 / 3, .25, .25, .25, .25,
                                                                                .25]) + np.array([1.0, 0, .3, 0, 0,
                                                                                                   0, 0, 0, 0])
        alone = r.render_scene(_scene(sphere), cam, back_light, 320, 240, short_side=96)
        hidden = r.render_scene(_scene(sphere, front), cam, back_light, 320, 240, short_side=96)
        assert 0.2 * alone.alpha.sum() < hidden.alpha.sum() < 0.8 * alone.alpha.sum()
        assert np.all(hidden.alpha <= alone.alpha + 1e-6)
        cover = box_pixels([front], r.view(cam, 320, 240, 96)).coverage
        assert np.all(hidden.raw_shadow[cover == 1.0] == 0.0)
        np.testing.assert_array_equal(hidden.rspec[cover == 1.0], 0.0)     # no floor reflection on the box
    finally:
        r.delete()


def test_the_real_box_node_and_the_scene_chain():
    """The node adds its box to the scene; a scene of boxes alone is refused; the app's chain of
    object nodes walks past a box, and a new object goes after it, keeping it in the render's scene."""
    from app import scene as app_scene
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    g = load_graph(RESOURCES_DIR / "graphs" / "several_objects.json")
    objects = app_scene.object_nodes(g)
    last = objects[-1]
    g.add_node("real_box", "crate", {"x": -600.0, "height_mm": 200.0})
    g.disconnect("render", "scene")
    g.connect(last, "scene", "crate", "scene")
    g.connect("crate", "scene", "render", "scene")
    assert app_scene.object_nodes(g) == objects
    out = Evaluator(g).evaluate([("crate", "scene")])[("crate", "scene")]
    assert isinstance(out[-1], RealBox) and out[-1].name == "crate" and out[-1].height_mm == 200.0
    assert [o.name for o in out[:-1]] == objects
    edit = app_scene.add_object(g, {"path": "$RESOURCES/objects/sphere.ply"}, "object")
    new = edit.add[0][0]
    assert ("crate", "scene", new, "scene") in edit.links and (new, "scene", "render", "scene") in edit.links

    from nodes.errors import GraphError
    with pytest.raises(GraphError, match="'crate' parameter 'width_mm'"):
        g.set_param("crate", "width_mm", 0.5)
    only = load_graph(RESOURCES_DIR / "graphs" / "default.json")
    only.add_node("real_box", "crate")
    only.disconnect("render", "object")
    only.disconnect("render", "placement")
    only.connect("crate", "scene", "render", "scene")
    with pytest.raises(Exception, match="no object"):
        Evaluator(only).evaluate([("render", "alpha")])


def _tool(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.gl
def test_a_marked_box_takes_the_path_traced_shadow(tmp_path):
    """Mitsuba 3: the sphere beside a real box under the SH sky. Told the box (``raw_floor``), the
    box's darkening is the path tracer's within ±30 % (measured 1.09 at 192 × 144); not told
    (``raw``), a third of it (measured 0.32): the comparison can fail."""
    pytest.importorskip("mitsuba")
    ins = _tool("mitsuba_insertion")
    spec = ins.SceneSpec("sphere", "diffuse", "sh", *ins.OBJECTS["sphere"], box=True)
    r = ins.run_scene(spec, ins.sh_environment(), size=(128, 96), spp=32, max_depth=6, out_dir=None,
                      variants=("raw", "raw_floor"), holdout=False)
    told, untold = r["raw_floor"]["box"]["darkening_ratio"], r["raw"]["box"]["darkening_ratio"]
    assert abs(told - 1) < 0.30, told
    assert untold < 0.6, untold


def test_a_box_over_an_object_is_noted_and_one_around_the_camera_refused(sphere):
    from renderer.camera import PhotoCamera
    from renderer.real_boxes import contains, scene_problems
    cam = PhotoCamera(fov_y_deg=55.0, height_mm=900.0, pitch_deg=25.0)
    placed = _scene(sphere)
    assert scene_problems([BESIDE], placed[:1], cam.position()) == []
    over = RealBox("crate", 100.0, 0.0, 0.0, 200.0, 200.0, 100.0)        # half over the sphere
    notes = scene_problems([over], placed[:1], cam.position())
    assert len(notes) == 1 and "'crate' overlaps object 'object'" in notes[0]
    around = RealBox("room", 0.0, -1000.0, 0.0, 4000.0, 4000.0, 3000.0)
    assert contains(around, cam.position()[None])[0]
    with pytest.raises(InputError, match="'room' holds the camera"):
        scene_problems([around], placed[:1], cam.position())


@pytest.mark.gl
def test_the_render_node_reports_a_box_over_its_object():
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    g = load_graph(RESOURCES_DIR / "graphs" / "default.json")
    p = g.nodes["object"].params
    g.add_node("real_box", "crate", {"x": p["x"], "y": p["y"], "width_mm": 150.0, "depth_mm": 150.0,
                                     "height_mm": 50.0})
    g.disconnect("render", "object")
    g.disconnect("render", "placement")
    g.connect("object", "scene", "crate", "scene")
    g.connect("crate", "scene", "render", "scene")
    ev = Evaluator(g)
    ev.evaluate([("render", "alpha")])
    notes = ev.last_report.runs["render"].notes
    assert any("'crate' overlaps object 'object'" in n for n in notes), notes

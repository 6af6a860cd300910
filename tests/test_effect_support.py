"""The effects' support (SPEC §2): the shadow and reflection networks act only
where the raw PRT layers say the object affects the floor, so far from the
object the default graph's composite is the photo exactly; ``confine`` off
(and version-1 graphs) give the unconfined networks bit for bit; a known
reference floor gives that floor's PRT layer (issue 15 item 5)."""
from __future__ import annotations

import json

import numpy as np
import pytest

import renderer  # noqa: F401  (EGL before pyrender)
from renderer.effect_support import MARGIN_PX, reflection_support, shadow_support, support_weight
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gl]

W, H = 240, 180


def test_support_weight_ramp_and_margin():
    a = np.zeros((20, 20, 1), np.float32)
    a[10, 10] = 0.005
    a[10, 11] = 0.02
    w = support_weight(a, 0.01, margin_px=0)
    assert w[10, 10, 0] == pytest.approx(0.5) and w[10, 11, 0] == 1.0 and w.sum() == pytest.approx(1.5)
    w = support_weight(a, 0.01, margin_px=2)
    assert w[8, 13, 0] == 1.0 and w[7, 10, 0] == 0.0 and w[10, 14, 0] == 0.0
    assert support_weight(np.zeros((4, 4, 3), np.float32), 0.01, relative=True).max() == 0.0


def _photo(tmp_path):
    from renderer.image_io import write_image
    rng = np.random.default_rng(3)
    y = np.linspace(0.2, 0.6, H, dtype=np.float32)[:, None, None]
    img = (np.broadcast_to(y, (H, W, 3)) * np.array([1.0, 0.95, 0.85], np.float32)
           + 0.05 * rng.random((H, W, 3), np.float32)).astype(np.float32)
    path = tmp_path / "photo.exr"
    write_image(path, img)
    return path, img


def _graph(photo_path, text=None):
    from nodes.graph_file import load_graph, loads_graph
    from renderer.camera import PhotoCamera
    g = load_graph(RESOURCES_DIR / "graphs" / "default.json") if text is None else loads_graph(text)
    g.set_param("photo", "path", str(photo_path))
    g.set_param("camera", "mode", "manual")
    for k, v in PhotoCamera().to_dict().items():
        g.set_param("camera", k, v)
    g.set_param("object", "path", "$RESOURCES/objects/sphere.ply")
    for k, v in {"x": 0.0, "y": 0.0, "yaw": 0.0, "scale": 3.0}.items():
        g.set_param("object", k, v)
    g.set_param("light", "mode", "coefficients")
    g.set_param("light", "coefficients", [2.255, -1.668, 1.375, 1.988, -2.471, -1.665, -0.876, 2.013, 0.454])
    return g


PORTS = [("blend", "composite"), ("shadow", "shadow"), ("reflection", "reflection"), ("render", "alpha"),
         ("render", "shadow_inputs"), ("render", "refl_glossy"), ("render", "refl_spec"), ("render", "colour"),
         ("roughness", "mask"), ("roughness", "features")]


def _run(g):
    from nodes.evaluate import Evaluator
    out = Evaluator(g).evaluate(PORTS)
    return {f"{n}.{p}": np.asarray(out[(n, p)]) for n, p in PORTS}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    path, img = _photo(tmp_path_factory.mktemp("support"))
    confined = _run(_graph(path))
    g = _graph(path)
    g.set_param("shadow", "confine", False)
    g.set_param("reflection", "confine", False)
    g.set_param("reflection", "blocked", "sh")
    free = _run(g)
    # a version-1 graph (no confine, no floor): migrates to the unconfined networks
    doc = json.loads((RESOURCES_DIR / "graphs" / "default.json").read_text())
    for node in ("shadow", "reflection"):
        doc["nodes"][node]["version"] = 1
        doc["nodes"][node]["params"] = {}
    v1 = _run(_graph(path, json.dumps(doc)))
    return img, confined, free, v1


def test_far_from_the_object_the_composite_is_the_photo(runs):
    from nets.inference import resize
    img, out, _, _ = runs
    support = np.maximum(shadow_support(out["render.shadow_inputs"]),
                         reflection_support(out["render.refl_glossy"], out["render.refl_spec"]))
    # one more network pixel for the bilinear upsampling
    import cv2
    grown = cv2.dilate(support[..., 0], np.ones((3, 3), np.uint8))
    outside = resize(grown[..., None], W, H)[..., 0] == 0
    outside &= out["render.alpha"][..., 0] == 0
    assert outside.mean() > 0.1, "the support covers the whole frame: the test shows nothing"
    assert np.array_equal(out["blend.composite"][outside], img[outside])
    assert np.all(out["shadow.shadow"][outside] == 0) and np.all(out["reflection.reflection"][outside] == 0)


def test_confine_off_and_version_1_graphs_give_the_unconfined_networks_bit_for_bit(runs):
    from nets.inference import load_model, refine_reflection, refine_shadow, resize
    from renderer.fast_blend import blend_frame
    img, confined, free, v1 = runs
    s = refine_shadow(load_model(RESOURCES_DIR / "models" / "shadow.onnx", "shadow"), img,
                      free["render.shadow_inputs"])
    rp = refine_reflection(load_model(RESOURCES_DIR / "models" / "reflection.onnx", "reflection"),
                           free["roughness.features"], free["render.refl_glossy"], free["render.refl_spec"])
    r = resize(resize(free["roughness.mask"], rp.shape[1], rp.shape[0]) * rp, W, H)
    s = resize(s, W, H)
    old = blend_frame(img, s, free["render.alpha"], free["render.colour"], np.ascontiguousarray(r, np.float32))
    for run in (free, v1):
        assert np.array_equal(run["shadow.shadow"], s)
        assert np.array_equal(run["blend.composite"], old)
    assert not np.array_equal(confined["blend.composite"], old)


def test_a_known_reference_floor_gives_its_prt_layer(tmp_path):
    from nets.inference import resize
    from nodes.evaluate import Evaluator
    path, img = _photo(tmp_path)
    for blocked in ("sh", "clipped", "photo"):
        for floor in ("diffuse", "glossy", "mirror"):
            g = _graph(path)
            g.set_param("reflection", "floor", floor)
            g.set_param("reflection", "blocked", blocked)
            out = Evaluator(g).evaluate([("reflection", "reflection"), ("render", "rendered")])
            got, L = np.asarray(out[("reflection", "reflection")]), out[("render", "rendered")]
            if floor == "diffuse":
                want = np.zeros_like(L.rglossy)
            elif blocked == "sh":
                want = L.refl_glossy_input if floor == "glossy" else L.refl_spec_input
            elif floor == "glossy":
                want = L.rglossy - np.maximum(L.sglossyB, 0)
            elif blocked == "clipped":
                want = L.rspec - np.maximum(L.sspecB, 0)
            else:       # the photo under the mirror image is the background it hides
                h, w = L.rspec.shape[:2]
                want = L.rspec - L.mirror_coverage * resize(img, w, h)
            np.testing.assert_allclose(got, resize(np.ascontiguousarray(want, np.float32), W, H), atol=1e-6,
                                       err_msg=f"{floor} {blocked}")
            if floor != "diffuse":
                assert np.abs(got).max() > 1e-3, (floor, blocked)


def test_raw_reflection_floor(tmp_path):
    from nets.inference import resize
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    path, img = _photo(tmp_path)
    outs = {}
    for floor in ("mirror", "glossy", "diffuse"):
        g = load_graph(RESOURCES_DIR / "graphs" / "raw.json")
        g.set_param("photo", "path", str(path))
        g.set_param("object", "path", "$RESOURCES/objects/sphere.ply")
        for k, v in {"x": 0.0, "y": 0.0, "yaw": 0.0, "scale": 3.0}.items():
            g.set_param("object", k, v)
        g.set_param("reflection", "floor", floor)
        ports = [("reflection", "reflection"), ("render", "rspec"), ("render", "rglossy"), ("blend", "composite")]
        out = Evaluator(g).evaluate(ports)
        outs[floor] = {f"{n}.{p}": np.asarray(out[(n, p)]) for n, p in ports}
    m, gl, d = outs["mirror"], outs["glossy"], outs["diffuse"]
    assert np.array_equal(m["reflection.reflection"], resize(m["render.rspec"], W, H))    # as before: Table 2
    assert np.array_equal(gl["reflection.reflection"], resize(gl["render.rglossy"], W, H))
    assert np.all(d["reflection.reflection"] == 0) and np.abs(m["render.rspec"]).max() > 0


def test_reflective_reference_floors_have_no_diffuse_shadow(tmp_path):
    from nodes.evaluate import Evaluator
    path, img = _photo(tmp_path)
    for floor, none in (("estimate", False), ("diffuse", False), ("glossy", True), ("mirror", True)):
        g = _graph(path)
        g.set_param("shadow", "floor", floor)
        s = np.asarray(Evaluator(g).evaluate([("shadow", "shadow")])[("shadow", "shadow")])
        assert s.shape == (H, W, 1) and (np.all(s == 0) if none else s.max() > 0.05), floor


def test_the_default_graph_tells_the_blend_where_its_layers_are_and_blends_as_eq_1(runs):
    """The confined layers carry their support boxes (renderer.layer_support), and the blend
    that copies the photo outside them gives Eq. 1 of unmarked copies bit for bit."""
    from renderer.compositing import blend
    from renderer.layer_support import EMPTY, known_support
    img, confined, _, _ = runs
    keys = ("shadow.shadow", "render.alpha", "render.colour", "reflection.reflection")
    boxes = {k: known_support(confined[k]) for k in keys}
    assert all(b is not None and b != EMPTY for b in boxes.values()), boxes
    s, a, c, r = (confined[k].copy() for k in keys)
    assert np.array_equal(confined["blend.composite"], blend(img, s, a, c, r))


def test_the_networks_on_the_support_box_give_the_whole_grids_output_there(runs, tmp_path):
    """``extent`` 'support' (the default) runs the confined networks on the box around the support
    (nets.region_run); 'frame' and version-2 graphs on the whole grid: the same floats to 1e-4 of
    the layers' peak, and version 2 the frame run bit for bit."""
    img, boxed, _, _ = runs
    path, _ = _photo(tmp_path)
    g = _graph(path)
    for node in ("shadow", "reflection"):
        assert g.node(node).params["extent"] == "support"
        g.set_param(node, "extent", "frame")
    frame = _run(g)
    doc = json.loads((RESOURCES_DIR / "graphs" / "default.json").read_text())
    for node in ("shadow", "reflection"):
        doc["nodes"][node]["version"] = 2
        del doc["nodes"][node]["params"]["extent"]
    v2 = _run(_graph(path, json.dumps(doc)))
    for port in ("shadow.shadow", "reflection.reflection", "blend.composite"):
        assert np.array_equal(v2[port], frame[port]), port
        peak = float(np.abs(frame[port]).max())
        assert peak > 0.0, port
        assert np.abs(boxed[port] - frame[port]).max() <= 1e-4 * peak, port
    # the shadow net's correction is there to be kept: the raw shadow alone is further off
    raw = boxed["render.shadow_inputs"].sum(axis=-1, keepdims=True)
    from nets.inference import resize
    assert np.abs(resize(raw, W, H) * (frame["shadow.shadow"] > 0) - frame["shadow.shadow"]).max() > 1e-3


def test_a_network_that_cannot_be_cut_runs_on_the_whole_grid_and_says_so(runs, tmp_path, monkeypatch):
    from nets.inference import NetModel
    from nodes.evaluate import Evaluator
    path, _ = _photo(tmp_path)
    g = _graph(path)
    for node in ("shadow", "reflection"):
        g.set_param(node, "extent", "frame")
    frame = Evaluator(g).evaluate([("blend", "composite")])[("blend", "composite")]
    monkeypatch.setattr(NetModel, "region_model", lambda self: None)
    g = _graph(path)
    ev = Evaluator(g)
    got = ev.evaluate([("blend", "composite")])[("blend", "composite")]
    assert np.array_equal(got, frame)
    for node in ("shadow", "reflection"):
        assert any("ran on the whole grid" in n for n in ev.last_report.runs[node].notes), node

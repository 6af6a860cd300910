"""The generic nodes inside real graphs, checked against direct formulas."""
import json
import subprocess
import shutil

import numpy as np
import OpenEXR
import pytest

from nodes.errors import NodeError
from nodes.evaluate import Evaluator
from nodes.graph import Graph, Override
from renderer import sh
from renderer.image_io import write_image
from renderer.layer_stack import write_layer_stack


def _photo(tmp_path, rgb):
    p = tmp_path / "photo.exr"
    write_image(p, rgb)
    return p


def test_blend_is_equation_1(tmp_path):
    rng = np.random.default_rng(1)
    b = rng.random((6, 7, 3), dtype=np.float32)
    g = Graph(str(tmp_path))
    g.add_node("load_image", "photo", {"path": str(_photo(tmp_path, b))})
    g.add_node("blend", "blend")
    g.connect("photo", "image", "blend", "background")
    g.set_override("photo", "alpha", Override("constant", value=[0.25]))
    g.connect("photo", "alpha", "blend", "shadow")        # S = 0.25 everywhere
    g.add_node("constant", "c", {"value": [0.1, 0.2, 0.3], "width": 7, "height": 6})
    g.connect("c", "image", "blend", "colour")
    g.connect("c", "image", "blend", "reflection")
    g.add_node("constant", "a", {"value": [0.5], "width": 7, "height": 6})
    g.connect("a", "mask", "blend", "alpha")
    out = Evaluator(g).value("blend", "composite")
    col = np.array([0.1, 0.2, 0.3], np.float32)
    expected = b * (1 - 0.25) * (1 - 0.5) + col * 0.5 + col
    assert np.allclose(out, expected, atol=1e-6)
    g.set_bypass("blend", True)
    assert np.allclose(Evaluator(g).value("blend", "composite"), b)


def test_blend_refuses_a_layer_of_another_size(tmp_path):
    g = Graph(str(tmp_path))
    g.add_node("load_image", "photo", {"path": str(_photo(tmp_path, np.zeros((6, 7, 3), np.float32)))})
    g.add_node("constant", "s", {"value": [0.5], "width": 3, "height": 3})
    g.add_node("blend", "blend")
    g.connect("photo", "image", "blend", "background")
    g.connect("s", "mask", "blend", "shadow")
    with pytest.raises(NodeError) as info:
        Evaluator(g).value("blend", "composite")
    assert info.value.node_id == "blend" and info.value.port == "shadow"


def test_relight_sums_the_basis_layers(tmp_path):
    rng = np.random.default_rng(2)
    basis = rng.normal(size=(9, 5, 4, 3)).astype(np.float32)
    layers = {f"C_sh{i}": basis[i] for i in range(9)}
    path = tmp_path / "stack.exr"
    write_layer_stack(path, layers)
    c = rng.normal(size=9).tolist()
    g = Graph(str(tmp_path))
    g.add_node("load_stack", "stack", {"path": str(path)})
    g.add_node("sh_light", "light", {"coefficients": c, "window": False})
    g.add_node("relight", "relight", {"layer": "C"})
    g.connect("stack", "stack", "relight", "stack")
    g.connect("light", "sh", "relight", "sh")
    out = Evaluator(g).value("relight", "image")
    expected = sum(c[i] * basis[i].astype(np.float64) for i in range(9))
    assert np.allclose(out, expected, atol=1e-5)
    g.set_param("relight", "layer", "Rspec")
    with pytest.raises(NodeError, match="Rspec_sh0"):
        Evaluator(g).value("relight", "image")


def test_sh_light_from_a_panorama_recovers_known_coefficients(tmp_path):
    c_true = np.array([2.0, 0.3, 0.8, -0.2, 0.1, 0.0, 0.2, 0.1, -0.1])
    dirs = sh.equirect_directions(64, 128)
    radiance = (sh.sh_basis(dirs) @ c_true).astype(np.float32)
    pano = tmp_path / "pano.exr"
    write_image(pano, np.repeat(radiance[..., None], 3, axis=2))
    g = Graph(str(tmp_path))
    g.add_node("sh_light", "light", {"mode": "panorama", "panorama": "pano.exr", "window": False})
    assert np.allclose(Evaluator(g).value("light", "sh"), c_true, atol=2e-3)
    # a yaw of 90° turns the +X lobe (c[3]) into a +Y lobe (c[1])
    g.set_param("light", "yaw_deg", 90.0)
    c = Evaluator(g).value("light", "sh")
    assert c[1] == pytest.approx(c_true[3], abs=2e-3) and c[3] == pytest.approx(-c_true[1], abs=2e-3)


def test_sh_light_windows_negative_lighting():
    g = Graph()
    # a lobe so strong that even its irradiance goes negative (the default window_for)
    g.add_node("sh_light", "light", {"coefficients": [1.0, 0, 0, 3.0, 0, 0, 0, 0, 0]})
    ev = Evaluator(g)
    c = ev.value("light", "sh")
    irradiance = sh.eval_irradiance(c, sh.fibonacci_sphere(20000))
    assert irradiance.min() >= -1e-3 * c[0] * 0.282095   # the window is found on a 4096-point grid
    assert sh.eval_irradiance(np.array([1.0, 0, 0, 3.0, 0, 0, 0, 0, 0]), sh.fibonacci_sphere(2000)).min() < 0
    assert any("windowed" in n for n in ev.last_report.runs["light"].notes)
    # window_for radiance (the dataset's rule, version-1 graphs) keeps the radiance non-negative
    g.set_param("light", "coefficients", [1.0, 0, 0, 0.8, 0, 0, 0, 0, 0])
    g.set_param("light", "window_for", "radiance")
    c = ev.value("light", "sh")
    radiance = sh.sh_basis(sh.fibonacci_sphere(20000)) @ c
    assert radiance.min() >= -1e-3 * c[0] * 0.282095
    # the same lighting windowed for irradiance is left as it is: its irradiance is non-negative
    g.set_param("light", "window_for", "irradiance")
    np.testing.assert_allclose(ev.value("light", "sh"), [1.0, 0, 0, 0.8, 0, 0, 0, 0, 0])


def test_export_stack_is_read_by_other_readers(tmp_path):
    rng = np.random.default_rng(3)
    b = rng.random((8, 10, 3), dtype=np.float32)
    g = Graph(str(tmp_path))
    g.add_node("load_image", "photo", {"path": str(_photo(tmp_path, b))})
    g.add_node("sh_light", "light")
    g.add_node("blend", "blend")
    g.add_node("constant", "s", {"value": [0.3], "width": 10, "height": 8})
    g.add_node("export_stack", "export", {"path": "layers.exr", "layer_names": "letters"})   # the paper's names
    g.connect("photo", "image", "blend", "background")
    g.connect("s", "mask", "blend", "shadow")
    g.connect("blend", "composite", "export", "composite")
    g.connect("photo", "image", "export", "background")
    g.connect("s", "mask", "export", "shadow")
    g.connect("light", "sh", "export", "sh")
    Evaluator(g).evaluate(["export"])
    path = tmp_path / "layers.exr"
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = f.channels()
        header = f.header()
        # precision auto (the default): every layer here fits half, so it is half; 11 significant bits
        assert all(c.pixels.dtype == np.float16 for c in ch.values())
        half = {"rtol": 2.0 ** -11, "atol": 2.0 ** -25}
        assert np.allclose(ch["B.R"].pixels, b[..., 0], **half) and np.allclose(ch["B.B"].pixels, b[..., 2], **half)
        assert np.allclose(ch["S.Y"].pixels, 0.3, **half)
        assert np.allclose(ch["R"].pixels, b[..., 0] * 0.7, **half)   # composite as default RGB
        meta = json.loads(header["neucomp_metadata"])
        assert meta["precision"] == "auto" and header["neucomp_precision"] == "auto"
    assert len(meta["sh_coefficients"]) == 9 and meta["graph"]["nodes"]["export"]["type"] == "export_stack"
    if shutil.which("exrheader"):
        text = subprocess.run(["exrheader", str(path)], capture_output=True, text=True, check=True).stdout
        assert "S.Y" in text and "composite.G" in text

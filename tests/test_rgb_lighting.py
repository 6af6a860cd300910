"""RGB SH lighting of the colour layer (issue 15 item 3).

References are independent of the code under test: the closed-form
projection of a panorama that is one colour above the horizon and another
below, coefficients entered by hand, rotations checked as radiance in rotated
directions, the irradiance Google's ARCore sample shader computes from
ARCore's array, and the exported header read back with OpenEXR directly.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

import renderer  # noqa: F401  (EGL before pyrender)
from nodes.evaluate import Evaluator
from nodes.graph import Graph, Override
from nodes.graph_file import load_graph
from nodes.overrides import load_override
from nodes.types import TYPE_COLOURS, PortType, check_value
from renderer import realtime
from renderer.arcore import ARCORE_SAMPLE_FACTORS, ARCORE_TO_WORLD, from_arcore
from renderer.camera import PhotoCamera
from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.objects import load_object
from renderer.placement import Placement
from renderer.sh import (RGB_TO_LUMA, SH_BAND, eval_irradiance, eval_radiance, fibonacci_sphere, luminance,
                         rotate_about_z, sh_basis)
from resources import RESOURCES_DIR

GRAPHS = Path(RESOURCES_DIR) / "graphs"
DEMO = Path(RESOURCES_DIR) / "demo"
CAM = PhotoCamera(fov_y_deg=47.0, height_mm=500.0, pitch_deg=32.0)
PLACED = Placement(x_mm=40.0, y_mm=-30.0, yaw_deg=35.0, scale=1.6)
PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}
LIGHT = np.array([2.0, -0.6, 1.5, 0.9, 0.35, -0.3, 0.4, 0.5, 0.25])
#: A warm lighting whose luminance is LIGHT (per-band tints differ, so the channels are not proportional).
TINT = np.array([[1.3, 0.95, 0.6]] * 3 + [[0.8, 1.05, 1.4]] * 6)
LIGHT_RGB = LIGHT[:, None] * TINT / (TINT @ RGB_TO_LUMA)[:, None]
#: The constants of SPEC §1 (Y_i = K_i P_i).
K = np.array([0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392, 1.092548, 0.546274])


def _light_graph(**params) -> Graph:
    g = Graph()
    g.add_node("sh_light", "light", params)
    return g


def _light_notes(graph: Graph) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``sh``, ``sh_rgb`` and the notes of the graph's node 'light'."""
    ev = Evaluator(graph)
    out = ev.evaluate([("light", "sh"), ("light", "sh_rgb")])
    sh, rgb = np.asarray(out[("light", "sh")]), np.asarray(out[("light", "sh_rgb")])
    assert check_value(PortType.SH, sh) is None and check_value(PortType.SH_RGB, rgb) is None
    return sh, rgb, list(ev.last_report.runs["light"].notes)


def _light(graph: Graph) -> tuple[np.ndarray, np.ndarray]:
    return _light_notes(graph)[:2]


def _two_colour_panorama(tmp_path, above=(1.0, 0.0, 0.0), below=(0.0, 0.0, 1.0), h=64) -> Path:
    pano = np.zeros((h, 2 * h, 3), np.float32)
    pano[: h // 2] = above
    pano[h // 2:] = below
    path = tmp_path / "two_colour.exr"
    write_image(path, pano)
    return path


def _hemisphere_sh(sign: float) -> np.ndarray:
    """Closed form of the projection of 1 on the upper (sign +1) or lower (-1) hemisphere:
    ∫ Y0 = 2π·0.282095, ∫ Y2 = ±π·0.488603, ∫ Y6 = 0.315392·(3·2π/3 − 2π) = 0, the rest 0
    by symmetry."""
    c = np.zeros(9)
    c[0] = 2.0 * math.pi * K[0]
    c[2] = sign * math.pi * K[2]
    return c


# ------------------------------------------------------------------ the port type
def test_the_port_type_checks_its_values_and_has_a_colour():
    assert PortType.SH_RGB.value == "sh_rgb" and PortType.SH_RGB in TYPE_COLOURS
    assert TYPE_COLOURS[PortType.SH_RGB] != TYPE_COLOURS[PortType.SH]
    assert check_value(PortType.SH_RGB, np.zeros((9, 3))) is None
    assert "9 × 3" in check_value(PortType.SH_RGB, np.zeros(9))
    assert "finite" in check_value(PortType.SH_RGB, np.full((9, 3), np.nan))


def test_a_constant_override_of_27_numbers_is_rgb_sh_coefficient_major():
    v = list(range(27))
    rgb = load_override(Override("constant", value=v), PortType.SH_RGB, None)
    assert rgb.shape == (9, 3) and rgb[0].tolist() == [0, 1, 2] and rgb[1, 0] == 3 and rgb[8, 2] == 26
    with pytest.raises(InputError, match="sh_rgb: 27"):
        load_override(Override("constant", value=list(range(9))), PortType.SH_RGB, None)


# ------------------------------------------------------------------ the lighting node
def test_a_panorama_red_above_and_blue_below_projects_per_channel_to_the_closed_form(tmp_path):
    g = _light_graph(mode="panorama", panorama=str(_two_colour_panorama(tmp_path, (2.0, 0.0, 0.0), (0.0, 0.0, 0.5))),
                     window=False)
    sh, rgb = _light(g)
    np.testing.assert_allclose(rgb[:, 0], 2.0 * _hemisphere_sh(+1), atol=2e-3)
    np.testing.assert_allclose(rgb[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(rgb[:, 2], 0.5 * _hemisphere_sh(-1), atol=2e-3)
    np.testing.assert_allclose(sh, rgb @ RGB_TO_LUMA, atol=1e-9)
    # radiance: red up, blue down
    up, down = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]])
    assert eval_radiance(rgb, up)[0].argmax() == 0 and eval_radiance(rgb, down)[0].argmax() == 2


def test_27_coefficients_give_sh_rgb_as_entered_and_sh_its_luminance():
    entered = np.arange(27, dtype=np.float64).reshape(9, 3) * 0.1 + np.array([3.0, 2.0, 1.0])
    sh, rgb = _light(_light_graph(mode="coefficients", coefficients_rgb=entered.reshape(-1).tolist(), window=False))
    np.testing.assert_array_equal(rgb, entered)                 # c0.R, c0.G, c0.B, c1.R, ...
    np.testing.assert_allclose(sh, 0.2126 * entered[:, 0] + 0.7152 * entered[:, 1] + 0.0722 * entered[:, 2],
                               rtol=0, atol=1e-12)
    # without them the 9 coefficients are a grey light, exactly
    c = [2.0, 0.1, 1.0, -0.2, 0.0, 0.05, 0.1, 0.0, 0.02]
    sh, rgb = _light(_light_graph(mode="coefficients", coefficients=c))
    np.testing.assert_array_equal(sh, c)
    np.testing.assert_array_equal(rgb, np.array(c)[:, None] * np.ones(3))
    with pytest.raises(Exception, match="27"):
        _light(_light_graph(mode="coefficients", coefficients_rgb=[1.0] * 9))


def _every_mode(tmp_path):
    sun = np.full((32, 64, 3), 0.05, np.float32)
    sun[3:6, 40:44] = (400.0, 300.0, 150.0)                    # a small warm sun: the window must act
    write_image(tmp_path / "sun.exr", sun)
    arcore = np.random.default_rng(4).normal(0.0, 0.1, 27)
    arcore[:3] = (0.9, 0.8, 0.7)
    yield "grey coefficients", {"mode": "coefficients"}
    yield "rgb coefficients", {"mode": "coefficients", "coefficients_rgb": LIGHT_RGB.reshape(-1).tolist()}
    yield "panorama", {"mode": "panorama", "panorama": str(tmp_path / "sun.exr")}
    yield "arcore", {"mode": "arcore", "coefficients_rgb": arcore.tolist(),
                     "arcore_main_light_direction": [0.3, 0.8, -0.2], "arcore_main_light_intensity": [2.0, 1.8, 1.2]}


@pytest.mark.parametrize("yaw, intensity, window", [(0.0, 1.0, False), (37.0, 2.5, True)])
def test_luminance_of_sh_rgb_is_sh_in_every_mode(tmp_path, yaw, intensity, window):
    for name, params in _every_mode(tmp_path):
        g = _light_graph(yaw_deg=yaw, intensity=intensity, window=window, **params)
        sh, rgb = _light(g)
        np.testing.assert_allclose(luminance(rgb), sh, rtol=0, atol=1e-9, err_msg=name)


def test_estimate_uses_the_photos_colour_with_the_same_window(tmp_path):
    g = load_graph(GRAPHS / "default.json")
    assert g.node("light").params["mode"] == "estimate"
    g.set_param("light", "yaw_deg", 20.0)
    g.set_param("light", "intensity", 1.5)
    sh, rgb = _light(g)
    np.testing.assert_allclose(luminance(rgb), sh, rtol=0, atol=1e-9)
    # the estimate's own RGB, rotated and scaled as sh is, with sh's window
    from nets.light_prior import estimate_lighting, load_prior
    from renderer.image_io import read_image
    from renderer.sh import apply_window, window_for
    # the camera the graph used (the bundled camera is auto: the photo's, not its parameters)
    from nodes.evaluate import Evaluator
    cam = Evaluator(g).evaluate([("camera", "camera")])[("camera", "camera")].to_dict()
    est = estimate_lighting(load_prior(None), read_image(DEMO / "photo.png").rgb, fov_y_deg=cam["fov_y_deg"],
                            pitch_deg=cam["pitch_deg"], roll_deg=cam["roll_deg"])
    windowed, info = window_for(1.5 * rotate_about_z(est.sh, 20.0), g.node("light").params["window_for"])
    np.testing.assert_allclose(sh, windowed, rtol=1e-12, atol=1e-12)
    expected = apply_window(1.5 * rotate_about_z(est.sh_rgb, 20.0), info.factors)
    np.testing.assert_allclose(rgb, expected, rtol=1e-9, atol=1e-9)
    assert not np.allclose(rgb[:, 0], rgb[:, 2])               # the demo photo is not grey


def test_the_window_is_found_on_the_luminance_and_applied_to_every_channel(tmp_path):
    params = dict(_every_mode(tmp_path))["panorama"]
    raw_sh, raw_rgb = _light(_light_graph(window=False, **params))
    sh, rgb, notes = _light_notes(_light_graph(window=True, **params))
    assert any("windowed" in n for n in notes)
    band_factors = []
    for band in range(3):
        keep = (SH_BAND == band) & (np.abs(raw_sh) > 1e-6)
        f = sh[keep] / raw_sh[keep]
        assert np.ptp(f) < 1e-9                      # one factor per band
        band_factors.append(f[0])
        rows = (SH_BAND == band) & np.all(np.abs(raw_rgb) > 1e-6, axis=1)
        np.testing.assert_allclose(rgb[rows] / raw_rgb[rows], f[0], rtol=1e-9)   # the same for R, G, B
    assert band_factors[0] == pytest.approx(1.0) and band_factors[2] < band_factors[1] < 1.0
    # the luminance's irradiance (window_for's default) is nowhere negative; channels share its factors
    from renderer.sh import eval_irradiance
    assert eval_irradiance(sh, fibonacci_sphere(2000)).min() > -1e-3 * sh[0]
    assert eval_irradiance(raw_sh, fibonacci_sphere(2000)).min() < 0.0       # it had to be windowed


def test_version_1_graphs_keep_the_radiance_window(tmp_path):
    import json
    from renderer.sh import eval_radiance as radiance
    params = dict(_every_mode(tmp_path))["panorama"]
    g = _light_graph(window=True, **params)
    g.set_param("light", "window_for", "radiance")
    sh_r, _ = _light(g)
    assert radiance(sh_r, fibonacci_sphere(2000)).min() > -1e-3 * sh_r[0]
    from nodes.graph_file import dumps_graph, loads_graph
    doc = json.loads(dumps_graph(g))
    doc["nodes"]["light"]["version"] = 1
    del doc["nodes"]["light"]["params"]["window_for"]
    old = loads_graph(json.dumps(doc), base_dir=str(tmp_path))
    assert old.node("light").params["window_for"] == "radiance"
    np.testing.assert_allclose(_light(old)[0], sh_r)


def test_yaw_rotates_every_channel_alike(tmp_path):
    params = {"mode": "coefficients", "coefficients_rgb": LIGHT_RGB.reshape(-1).tolist(), "window": False}
    _, rgb0 = _light(_light_graph(**params))
    _, rgb = _light(_light_graph(yaw_deg=60.0, **params))
    dirs = fibonacci_sphere(300)
    t = math.radians(60.0)
    rz = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])
    # radiance of the yawed lighting towards R ω is the original's towards ω, per channel
    np.testing.assert_allclose(eval_radiance(rgb, dirs @ rz.T), eval_radiance(rgb0, dirs), atol=1e-9)
    for k in range(3):
        np.testing.assert_allclose(rgb[:, k], rotate_about_z(rgb0[:, k], 60.0), atol=1e-12)


# ------------------------------------------------------------------ ARCore
def _arcore_shader_irradiance(a27: np.ndarray, normals_arcore: np.ndarray) -> np.ndarray:
    """``E/π`` as environmental_hdr.frag computes it from the array ARCore gives (module notes of
    renderer/arcore.py): factors times the polynomial in ARCore's world coordinates, per channel."""
    x, y, z = normals_arcore.T
    p = np.stack([np.ones_like(x), y, z, x, y * x, y * z, 3 * z * z - 1, z * x, x * x - y * y], axis=1)
    return (p * ARCORE_SAMPLE_FACTORS) @ a27.reshape(9, 3)


def test_arcore_conversion_gives_the_irradiance_of_googles_sample():
    rng = np.random.default_rng(11)
    a27 = rng.normal(size=27)
    normals = fibonacci_sphere(500)                 # ARCore world frame
    ours = eval_irradiance(from_arcore(a27), normals @ ARCORE_TO_WORLD.T)
    np.testing.assert_allclose(ours, _arcore_shader_irradiance(a27, normals), atol=2e-6 * np.abs(a27).sum())
    # the sample's factors are our constants times the cosine lobe, with Condon–Shortley signs
    lobe = np.array([1.0, 2 / 3, 2 / 3, 2 / 3, 0.25, 0.25, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(np.abs(ARCORE_SAMPLE_FACTORS), K * lobe, atol=1e-6)


def test_arcore_frame_and_main_light():
    # ARCore's +Y is our up, its -Z (where an unrotated camera looks) our +Y
    np.testing.assert_allclose(ARCORE_TO_WORLD @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(ARCORE_TO_WORLD @ [0.0, 0.0, -1.0], [0.0, 1.0, 0.0])
    assert np.linalg.det(ARCORE_TO_WORLD) == pytest.approx(1.0)
    # a main light from straight above ([0, 1, 0], "shining straight down") adds I·Y(+Z)
    c = from_arcore(np.zeros(27), [0.0, 1.0, 0.0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(c, sh_basis(np.array([0.0, 0.0, 1.0]))[:, None] * [1.0, 2.0, 3.0], atol=1e-12)
    # its irradiance / π is a distant light's of normal irradiance I, to order 3:
    # I Σ_l A_l (2l + 1) P_l(n·l) / 4π, i.e. 4.25 I / 4π facing it (exact: I / π), 0.25 I / 4π opposite
    e = eval_irradiance(c, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(e, [np.array([1.0, 2.0, 3.0]) * 4.25 / (4 * math.pi),
                                   np.array([1.0, 2.0, 3.0]) * 0.25 / (4 * math.pi)], rtol=1e-5)
    with pytest.raises(InputError):
        from_arcore(np.zeros(9))
    with pytest.raises(InputError):
        from_arcore(np.zeros(27), [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])


def test_arcore_mode_of_the_node():
    a27 = np.zeros(27)
    a27[:3] = (1.0, 0.5, 0.25)          # a uniform orange ambient light
    sh, rgb = _light(_light_graph(mode="arcore", coefficients_rgb=a27.tolist(), window=False))
    np.testing.assert_allclose(rgb, np.eye(9)[:, :1] * [1.0, 0.5, 0.25], atol=1e-12)
    np.testing.assert_allclose(sh, luminance(rgb), atol=1e-12)
    # band 1 of ARCore's shader is (−k y, k z, −k x) in ARCore's frame (y up, z towards the camera
    # that looks along −z); in ours y_a = z, z_a = −y, x_a = x
    for index, ours in ((1, -np.eye(9)[2]), (2, -np.eye(9)[1]), (3, -np.eye(9)[3])):
        a = np.zeros(27)
        a[3 * index] = 1.0              # the red channel of coefficient `index`
        _, c = _light(_light_graph(mode="arcore", coefficients_rgb=a.tolist(), window=False))
        np.testing.assert_allclose(c[:, 0], ours, atol=1e-12, err_msg=str(index))
        np.testing.assert_allclose(c[:, 1:], 0.0, atol=1e-12)
    with pytest.raises(Exception, match="coefficients_rgb"):
        _light(_light_graph(mode="arcore"))


# ------------------------------------------------------------------ the renderer
@pytest.fixture(scope="module")
def teapot(tmp_path_factory):
    mesh = load_object(RESOURCES_DIR / "objects" / "teapot.ply", albedo=[0.8, 0.5, 0.3])
    return realtime.prepare_object(mesh, cache_dir=tmp_path_factory.mktemp("prt"), **PRT_FAST)


@pytest.fixture(scope="module")
def gl():
    with realtime.LayerRenderer() as r:
        yield r


_LAYERS = ("alpha", "shadow_inputs", "raw_shadow", "sdiffn", "sdiffd", "rspec", "mirror_coverage", "sspecB",
           "rglossy", "sglossyB", "refl_spec_input", "refl_glossy_input")


@pytest.mark.parametrize("per_basis", [False, True])
@pytest.mark.parametrize("rho", [0.0, 0.5])
@pytest.mark.gl
def test_white_rgb_lighting_renders_the_monochrome_layers_exactly(gl, teapot, per_basis, rho):
    mono = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, per_basis=per_basis, bounce_albedo=rho)
    white = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, per_basis=per_basis, bounce_albedo=rho,
                      c_rgb=LIGHT[:, None] * np.ones(3))
    assert mono.lighting_rgb is None and "lighting_rgb" not in mono.metadata()
    np.testing.assert_array_equal(white.colour, mono.colour)
    for name in _LAYERS:
        np.testing.assert_array_equal(getattr(white, name), getattr(mono, name), err_msg=name)
    if per_basis:
        for name, stack in mono.basis.items():
            np.testing.assert_array_equal(white.basis[name], stack, err_msg=name)
    assert white.metadata()["lighting_rgb"] == (LIGHT[:, None] * np.ones(3)).reshape(-1).tolist()


@pytest.mark.parametrize("per_basis", [False, True])
@pytest.mark.gl
def test_pure_red_lighting_lights_only_the_red_channel(gl, teapot, per_basis):
    mono = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, per_basis=per_basis)
    red = np.zeros((9, 3))
    red[:, 0] = LIGHT
    lit = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, per_basis=per_basis, c_rgb=red)
    assert np.all(lit.colour[..., 1:] == 0.0)
    assert lit.colour[..., 0].max() > 0.1
    # the monochrome C's red channel is albedo_R Σ c (T + ρ T^b): the same floats
    np.testing.assert_array_equal(lit.colour[..., 0], mono.colour[..., 0])
    for name in _LAYERS:             # everything else stays on the luminance lighting
        np.testing.assert_array_equal(getattr(lit, name), getattr(mono, name), err_msg=name)


@pytest.mark.gl
def test_rgb_colour_layer_is_the_sum_of_the_per_channel_lightings(gl, teapot):
    """C is linear in each channel's lighting: the RGB render is channel k of the grey render of column k."""
    rgb = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, c_rgb=LIGHT_RGB)
    basis = gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, per_basis=True, c_rgb=LIGHT_RGB)
    np.testing.assert_allclose(basis.colour, rgb.colour, atol=2e-5 * rgb.colour.max())
    for k in range(3):
        grey = gl.render(teapot, PLACED, CAM, np.ascontiguousarray(LIGHT_RGB[:, k]), 320, 180)
        np.testing.assert_array_equal(rgb.colour[..., k], grey.colour[..., k])
    with pytest.raises(InputError, match="RGB lighting"):
        gl.render(teapot, PLACED, CAM, LIGHT, 320, 180, c_rgb=np.zeros(9))


# ------------------------------------------------------------------ graphs and export
def test_bundled_graphs_wire_the_rgb_lighting():
    for name in ("default", "raw"):
        g = load_graph(GRAPHS / f"{name}.json")
        assert g.node("light").type == "sh_light"
        assert g.inputs_of("render")["sh_rgb"] == ("light", "sh_rgb")
        assert g.inputs_of("render")["sh"] == ("light", "sh")
        assert g.inputs_of("export")["sh_rgb"] == ("light", "sh_rgb")
        assert g.inputs_of("export")["sh"] == ("light", "sh")
    full = load_graph(GRAPHS / "full.json")
    assert full.node("light").type == "light_net" and "sh_rgb" not in full.inputs_of("render")
    # the old parameter names stay
    light = load_graph(GRAPHS / "default.json").node("light").params
    for p in ("mode", "coefficients", "panorama", "yaw_deg", "intensity", "window", "prior"):
        assert p in light


def _header(path: Path) -> dict:
    with OpenEXR.File(str(path)) as f:
        return dict(f.header())


@pytest.mark.gl
def test_export_header_records_the_rgb_lighting_that_was_rendered(tmp_path):
    g = load_graph(GRAPHS / "raw.json")
    g.set_param("light", "mode", "coefficients")
    g.set_param("light", "coefficients_rgb", LIGHT_RGB.reshape(-1).tolist())
    g.set_param("light", "window", False)
    out = tmp_path / "stack.exr"
    g.set_param("export", "path", str(out))
    ev = Evaluator(g)
    values = ev.evaluate([("render", "rendered"), "export"])
    rendered = values[("render", "rendered")]
    np.testing.assert_array_equal(rendered.lighting_rgb, LIGHT_RGB)
    header = _header(out)
    meta = json.loads(header["neucomp_metadata"])
    np.testing.assert_array_equal(meta["sh_rgb"], rendered.lighting_rgb.reshape(-1))
    np.testing.assert_array_equal(meta["sh_coefficients"], rendered.lighting)
    assert json.loads(header["neucomp_sh_rgb"]) == meta["sh_rgb"]
    assert json.loads(header["neucomp_sh_coefficients"]) == meta["sh_coefficients"]
    assert len(meta["sh_rgb"]) == 27 and len(meta["sh_coefficients"]) == 9
    np.testing.assert_allclose(np.reshape(meta["sh_rgb"], (9, 3)) @ RGB_TO_LUMA, meta["sh_coefficients"],
                               atol=1e-9)
    # the colour layer in the file is the RGB render (as half: the export's precision auto), under the
    # bundled graph's descriptive name (C in letters)
    with OpenEXR.File(str(out), separate_channels=True) as f:
        ch = f.channels()
        c = np.stack([ch[f"colour.{k}"].pixels for k in "RGB"], axis=-1)
    assert c.dtype == np.float16 and meta["precision"] == "auto"
    np.testing.assert_allclose(c.astype(np.float32), rendered.colour, rtol=2.0 ** -11, atol=2.0 ** -25)


@pytest.mark.gl
def test_prt_render_without_sh_rgb_is_the_monochrome_render(gl):
    g = load_graph(GRAPHS / "raw.json")
    g.set_param("light", "mode", "coefficients")
    g.set_param("light", "coefficients_rgb", LIGHT_RGB.reshape(-1).tolist())
    rgb = Evaluator(g).evaluate([("render", "rendered")])[("render", "rendered")]
    g.disconnect("render", "sh_rgb")
    out = Evaluator(g).evaluate([("render", "rendered"), ("object", "object")])
    mono, obj = out[("render", "rendered")], out[("object", "object")]
    assert mono.lighting_rgb is None and "lighting_rgb" not in mono.metadata()
    np.testing.assert_array_equal(mono.lighting, rgb.lighting)
    # the render as it was called before RGB lighting existed
    direct = gl.render(obj, mono.placement, mono.camera, mono.lighting, mono.width, mono.height)
    np.testing.assert_array_equal(mono.colour, direct.colour)
    for name in _LAYERS:
        np.testing.assert_array_equal(getattr(mono, name), getattr(direct, name), err_msg=name)
        np.testing.assert_array_equal(getattr(rgb, name), getattr(direct, name), err_msg=name)
    assert not np.allclose(mono.colour, rgb.colour)


def test_export_records_the_luminance_when_only_sh_rgb_is_connected(tmp_path):
    g = Graph(str(tmp_path))
    g.add_node("constant", "b", {"value": [0.2, 0.3, 0.4], "width": 6, "height": 4})
    g.add_node("sh_light", "light", {"coefficients_rgb": LIGHT_RGB.reshape(-1).tolist(), "window": False})
    g.add_node("export_stack", "export", {"path": "x.exr"})
    g.connect("b", "image", "export", "background")
    g.connect("light", "sh_rgb", "export", "sh_rgb")
    Evaluator(g).evaluate(["export"])
    meta = json.loads(_header(tmp_path / "x.exr")["neucomp_metadata"])
    np.testing.assert_allclose(meta["sh_coefficients"], luminance(LIGHT_RGB), atol=1e-12)
    assert meta["sh_rgb"] == LIGHT_RGB.reshape(-1).tolist()


# ------------------------------------------------------------------ the app's pictures (no Qt)
@pytest.mark.gl
def test_previews_of_rgb_lighting_are_coloured():
    from app.display import describe, is_sh, layer_array, sh_latlong, sh_preview, sh_probe, thumbnail_for
    red = np.zeros((9, 3))
    red[:, 0] = LIGHT
    sphere = sh_probe(red, 48)
    centre = sphere[20:28, 20:28].reshape(-1, 3)
    assert centre[:, 0].max() > 100 and centre[:, 1:].max() == 0
    # a grey RGB lighting looks as the monochrome one
    np.testing.assert_array_equal(sh_probe(LIGHT[:, None] * np.ones(3), 48), sh_probe(LIGHT, 48))
    # red above, blue below, over a faint grey (order 3 alone goes negative: blue light at the zenith)
    two = np.stack([_hemisphere_sh(+1), np.zeros(9), _hemisphere_sh(-1)], axis=1)
    lifted = two + np.eye(9)[:, :1] * (0.6 * 2.0 * math.pi * K[0])
    pano = sh_latlong(lifted, 24)
    assert pano.shape == (24, 48, 3)
    top, bottom = pano[1].astype(int), pano[-2].astype(int)
    assert np.all(top[:, 0] > 2 * top[:, 2]) and np.all(bottom[:, 2] > 2 * bottom[:, 0])
    assert np.all(top[:, 1] == top[:, 1].min()) and top[0, 1] > 0     # the grey, in G too
    # where a channel goes negative: false colour's blue (B > G > R), not a colour of light
    negative = sh_latlong(two, 24)[0].astype(int)
    assert np.all((negative[:, 2] > negative[:, 1]) & (negative[:, 1] > negative[:, 0]))
    assert sh_preview(two, 24).shape == (24, 72, 3)
    assert thumbnail_for(two).shape[1] == 3 * thumbnail_for(two).shape[0]
    assert is_sh(two) and layer_array(two) is None and describe(two).startswith("RGB SH lighting")

"""SH Lighting's mode 'estimate' in the bundled default graph: the lighting
comes from the photo that is loaded, re-estimated when it changes."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nodes.errors import NodeError
from nodes.evaluate import Evaluator
from nodes.graph_file import load_graph
from renderer.image_io import read_image, write_image
from resources import RESOURCES_DIR

DEFAULT = Path(RESOURCES_DIR) / "graphs" / "default.json"
DEMO = Path(RESOURCES_DIR) / "demo"


def _sh(graph) -> np.ndarray:
    return np.asarray(Evaluator(graph).evaluate([("light", "sh")])[("light", "sh")], dtype=np.float64)


def test_default_graph_estimates_the_lighting_of_the_photo_it_loads(tmp_path):
    graph = load_graph(DEFAULT)
    light = graph.node("light")
    assert light.params["mode"] == "estimate"
    assert graph.inputs_of("light") == {"background": ("photo", "image"), "camera": ("camera", "camera")}
    # the public parameters of the bundled graph stay
    for name in ("coefficients", "panorama", "yaw_deg", "intensity", "window"):
        assert name in light.params
    demo = _sh(graph)
    truth = np.asarray(json.loads((DEMO / "demo.json").read_text())["lighting"]["coefficients"])
    assert 0.5 < demo[0] / truth[0] < 2.0          # the demo's own brightness, not a fixed lighting
    assert demo[2] > 0                              # light from above
    # another photo (the demo, linear, twice as bright, as an EXR: nothing clips) → its own lighting
    brighter = tmp_path / "brighter.exr"
    write_image(brighter, 2.0 * read_image(DEMO / "photo.exr").rgb)
    graph.set_param("photo", "path", str(brighter))
    np.testing.assert_allclose(_sh(graph)[0], 2.0 * _sh(_linear_demo())[0], rtol=1e-4)


def _linear_demo():
    graph = load_graph(DEFAULT)
    graph.set_param("photo", "path", str(DEMO / "photo.exr"))
    return graph


def test_estimate_follows_the_camera_and_names_a_missing_input():
    graph = load_graph(DEFAULT)
    # the bundled camera is auto (its pitch comes from the photo): hold it manual to move it
    graph.set_param("camera", "mode", "manual")
    a = _sh(graph)
    graph.set_param("camera", "pitch_deg", 40.0)
    assert not np.allclose(_sh(graph), a)
    graph.disconnect("light", "camera")
    with pytest.raises(NodeError) as err:
        _sh(graph)
    assert "light" in str(err.value) and "camera" in str(err.value)


def test_coefficient_mode_still_overrides_the_estimate():
    graph = load_graph(DEFAULT)
    c = [2.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0]
    graph.set_param("light", "mode", "coefficients")
    graph.set_param("light", "coefficients", c)
    np.testing.assert_allclose(_sh(graph), c)


def test_turning_the_estimate_keeps_it_and_turns_it(tmp_path):
    from nodes.library.lighting_nodes import ESTIMATES
    from renderer.sh import rotate_about_z
    graph = load_graph(DEFAULT)
    base = _sh(graph)
    misses = ESTIMATES.misses
    graph.set_param("light", "yaw_deg", 90.0)
    turned = _sh(graph)          # the node runs again (its parameter changed), the estimate does not
    assert ESTIMATES.misses == misses
    graph.set_param("light", "window", False)
    graph.set_param("light", "yaw_deg", 0.0)
    raw = _sh(graph)
    graph.set_param("light", "yaw_deg", 90.0)
    np.testing.assert_allclose(_sh(graph), rotate_about_z(raw, 90.0), atol=1e-9)
    assert ESTIMATES.misses == misses
    # the windowed lighting turns with it (the window acts on bands, which a turn keeps)
    np.testing.assert_allclose(turned, rotate_about_z(base, 90.0), atol=1e-6 * abs(base[0]))
    # a new photo is a new estimate
    dimmer = tmp_path / "dimmer.exr"
    write_image(dimmer, 0.5 * read_image(DEMO / "photo.exr").rgb)
    graph.set_param("photo", "path", str(dimmer))
    _sh(graph)
    assert ESTIMATES.misses == misses + 1


def test_turning_a_panorama_reads_it_once(tmp_path):
    from nodes.library.lighting_nodes import ESTIMATES
    from renderer.sh import equirect_directions
    d = equirect_directions(32, 64)
    pano = np.repeat((1.0 + d[..., :1]).astype(np.float32), 3, axis=2)       # brighter towards +X
    path = tmp_path / "pano.exr"
    write_image(path, pano)
    graph = load_graph(DEFAULT)
    graph.set_param("light", "mode", "panorama")
    graph.set_param("light", "panorama", str(path))
    a = _sh(graph)
    misses = ESTIMATES.misses
    graph.set_param("light", "yaw_deg", 180.0)
    b = _sh(graph)
    assert ESTIMATES.misses == misses
    assert a[3] > 0 > b[3]        # the light's +X side turned to −X
    write_image(path, 2.0 * pano)   # the file changed: projected again
    graph.set_param("light", "yaw_deg", 0.0)
    np.testing.assert_allclose(_sh(graph), 2.0 * a, rtol=1e-5)
    assert ESTIMATES.misses == misses + 1


def test_a_given_light_azimuth_puts_the_estimated_light_there():
    from nodes.library.lighting_nodes import ESTIMATES
    graph = load_graph(DEFAULT)
    assert graph.node("light").params["light_azimuth"] == "estimate"       # the bundled graph: unchanged
    base = _sh(graph)
    graph.set_param("light", "light_azimuth", "given")
    misses = ESTIMATES.misses
    for az in (-150.0, 0.0, 100.0):
        graph.set_param("light", "light_azimuth_deg", az)
        c = _sh(graph)
        got = np.degrees(np.arctan2(c[1], c[3]))
        assert abs((got - az + 180.0) % 360.0 - 180.0) < 12.0, (az, got)
    assert ESTIMATES.misses == misses        # the photo binned once, whatever the azimuth
    # the demo's own light azimuth (its rendering lighting): closer to that lighting than the
    # estimate without it, in direction and brightness
    truth = np.asarray(json.loads((DEMO / "demo.json").read_text())["lighting"]["coefficients"])
    graph.set_param("light", "light_azimuth_deg", float(np.degrees(np.arctan2(truth[1], truth[3]))))
    given = _sh(graph)

    def angle(c):
        return np.degrees(np.arccos(np.dot(c[[3, 1, 2]], truth[[3, 1, 2]])
                                    / np.linalg.norm(c[[3, 1, 2]]) / np.linalg.norm(truth[[3, 1, 2]])))
    assert angle(given) < 0.6 * angle(base)
    assert abs(np.log(given[0] / truth[0])) < np.log(1.25)
    graph.set_param("light", "aligned_prior", str(Path(RESOURCES_DIR) / "models" / "light_prior.npz"))
    with pytest.raises(NodeError, match="aligned prior"):
        _sh(graph)                           # a prior learnt over every yaw cannot take an azimuth

"""The app with RGB SH lighting: the inspector's coloured preview of an
``sh_rgb`` port, its 27-number constant override, and pinning a coloured
lighting into the node's coefficients."""
from __future__ import annotations

import numpy as np
import pytest

from test_app_support import boxes, make_window, state_dir, wait, window, generic_graph  # noqa: F401  (fixtures)

from nodes.evaluate import Evaluator
from renderer.sh import RGB_TO_LUMA, luminance

pytestmark = [pytest.mark.gui]

TINT = np.array([[1.3, 0.95, 0.6]] * 9)
LIGHT = np.array([3.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
LIGHT_RGB = LIGHT[:, None] * TINT / (TINT @ RGB_TO_LUMA)[:, None]


def test_the_inspector_shows_rgb_lighting_in_colour(window):
    key = ("light", "sh_rgb")
    assert key in window.layers.items
    window.doc.graph.set_param("light", "coefficients_rgb", LIGHT_RGB.reshape(-1).tolist())
    wait(window)
    thumb = window.layers._thumbs[key]
    assert thumb is not None and thumb.shape[1] == 3 * thumb.shape[0]
    sphere = thumb[:, : thumb.shape[0]].reshape(-1, 3).astype(int)
    lit = sphere[sphere.sum(axis=1) > 150]
    assert len(lit) and np.all(lit[:, 0] > lit[:, 2])            # warm light, a warm sphere


def test_a_constant_of_27_numbers_overrides_rgb_lighting(window, boxes):
    values = LIGHT_RGB.reshape(-1).tolist()
    assert window.set_override_constant("light", "sh_rgb", values)
    wait(window)
    assert window.doc.graph.nodes["light"].overrides["sh_rgb"].value == values
    got = Evaluator(window.doc.graph).evaluate([("light", "sh_rgb")])[("light", "sh_rgb")]
    np.testing.assert_array_equal(got, LIGHT_RGB)
    assert not window.set_override_constant("light", "sh_rgb", [1.0] * 9)
    assert "sh_rgb: 27" in boxes.texts("critical")[-1]


@pytest.mark.slow
def test_pin_keeps_the_colour_of_the_lighting(window):
    g = window.doc.graph
    g.set_param("light", "coefficients_rgb", LIGHT_RGB.reshape(-1).tolist())
    g.set_param("light", "yaw_deg", 90.0)
    g.set_param("light", "intensity", 2.0)
    given = Evaluator(g).evaluate([("light", "sh"), ("light", "sh_rgb")])
    window.pin_lighting("light")
    wait(window)
    params = g.nodes["light"].params
    assert params["mode"] == "coefficients" and params["yaw_deg"] == 0.0 and params["intensity"] == 1.0
    np.testing.assert_allclose(np.reshape(params["coefficients_rgb"], (9, 3)), given[("light", "sh_rgb")],
                               atol=1e-12)
    after = Evaluator(g).evaluate([("light", "sh"), ("light", "sh_rgb")])
    np.testing.assert_allclose(after[("light", "sh_rgb")], given[("light", "sh_rgb")], atol=1e-9)
    np.testing.assert_allclose(after[("light", "sh")], given[("light", "sh")], atol=1e-9)
    np.testing.assert_allclose(luminance(after[("light", "sh_rgb")]), after[("light", "sh")], atol=1e-9)
    # a grey lighting pins with no RGB coefficients
    g.set_param("light", "coefficients_rgb", [])
    window.pin_lighting("light")
    wait(window)
    assert g.nodes["light"].params["coefficients_rgb"] == []

"""Colour management (issue 17 item 2, renderer/colour_management.py) against
OpenColorIO's own processors and analytic references: the project's sRGB decoding
against OCIO's, a Gamma 2.4 file against the power law, ACEScg against the
published AP1 to Rec.709 matrix, and Load Image's colourspace parameter."""
from __future__ import annotations

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")

from nodes.evaluate import Evaluator  # noqa: E402
from nodes.graph import Graph  # noqa: E402
from renderer.colour import linear_to_srgb, srgb_to_linear  # noqa: E402
from renderer.colour_management import (AUTO, CONFIG_URI, WORKING_SPACE, displays, input_spaces,  # noqa: E402
                                        to_display, to_working, views)
from renderer.errors import InputError  # noqa: E402
from renderer.image_io import write_image  # noqa: E402

#: ACEScg (AP1, D60) to linear Rec.709 (D65, Bradford), as published with ACES.
AP1_TO_REC709 = np.array([[1.70505, -0.62179, -0.08326],
                          [-0.13026, 1.14080, -0.01055],
                          [-0.02400, -0.12897, 1.15297]])


def _ocio(src, dst, rgb):
    cpu = ocio.Config.CreateFromFile(CONFIG_URI).getProcessor(src, dst).getDefaultCPUProcessor()
    out = np.ascontiguousarray(rgb, np.float32).copy()
    cpu.applyRGB(out)
    return out


def _ramp():
    v = np.linspace(0.0, 1.0, 64, dtype=np.float32)
    return np.stack([v, v[::-1], np.full_like(v, 0.3)], -1)[None]


def test_the_project_srgb_curve_is_ocios():
    code = _ramp()
    np.testing.assert_allclose(to_working(code, "sRGB Encoded Rec.709 (sRGB)"), srgb_to_linear(code), atol=2e-6)
    np.testing.assert_allclose(to_display(srgb_to_linear(code), "sRGB - Display", "Un-tone-mapped"), code,
                               atol=2e-4)


def test_gamma_and_acescg_against_analytic_references():
    code = _ramp()
    np.testing.assert_allclose(to_working(code, "Gamma 2.4 Encoded Rec.709"), code ** 2.4, atol=1e-5)
    rgb = np.random.default_rng(1).uniform(0, 2, (4, 5, 3)).astype(np.float32)
    np.testing.assert_allclose(to_working(rgb, "ACEScg"), rgb @ AP1_TO_REC709.T, rtol=2e-3, atol=2e-3)
    np.testing.assert_array_equal(to_working(rgb, WORKING_SPACE), rgb)


def test_the_lists_and_a_bad_name():
    spaces = input_spaces()
    assert spaces[0] == AUTO and "ACEScg" in spaces and "ARRI LogC3 (EI800)" in spaces
    assert not any(s.endswith(" - Display") for s in spaces)
    assert "sRGB - Display" in displays() and "Un-tone-mapped" in views("sRGB - Display")
    with pytest.raises(InputError, match="'ACES CG' is not in OpenColorIO"):
        to_working(_ramp(), "ACES CG")
    with pytest.raises(InputError, match="view 'Film'"):
        to_display(_ramp(), "sRGB - Display", "Film")
    # exposure is a scene-linear gain before the view
    lin = np.full((1, 1, 3), 0.18, np.float32)
    np.testing.assert_allclose(to_display(lin, exposure_stops=1.0), to_display(2 * lin), atol=1e-6)


def _load(path, **params):
    g = Graph()
    g.add_node("load_image", "photo", dict(path=str(path), **params))
    return np.asarray(Evaluator(g).evaluate([("photo", "image")])[("photo", "image")])


def test_load_image_reads_the_files_values_in_their_space(tmp_path):
    code = np.repeat(np.repeat(_ramp(), 4, axis=0), 1, axis=1)        # (4, 64, 3)
    png = tmp_path / "log.png"
    write_image(png, srgb_to_linear(code))                           # the file holds the codes
    stored = linear_to_srgb(srgb_to_linear(code))                   # what 8 bits keep of them
    stored = np.round(stored * 255) / 255
    got = _load(png, colourspace="ARRI LogC3 (EI800)")
    np.testing.assert_allclose(got, _ocio("ARRI LogC3 (EI800)", WORKING_SPACE, stored), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(_load(png), srgb_to_linear(stored), atol=1e-5)          # auto: as before
    exr = tmp_path / "acescg.exr"
    rgb = np.random.default_rng(2).uniform(0, 4, (6, 7, 3)).astype(np.float32)
    write_image(exr, rgb)
    np.testing.assert_allclose(_load(exr, colourspace="ACEScg"), _ocio("ACEScg", WORKING_SPACE, rgb), atol=1e-5)
    np.testing.assert_array_equal(_load(exr), rgb)
    with pytest.raises(Exception, match="not in OpenColorIO"):
        _load(exr, colourspace="nonsense")

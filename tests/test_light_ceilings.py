"""The lighting estimate's ceilings (nets/light_ceilings.py): the azimuthal
average against brute force and the SH layout, the yaw-blind brightness
against properties that must hold, and the ceilings in an evaluation report."""
from __future__ import annotations

import math

import numpy as np
import pytest

from nets.light_ceilings import CEILINGS, azimuthal_average, hdr_photo, yaw_blind_c0_ratio
from nets.light_eval import (PhotoSpec, evaluate_panorama, format_markdown, make_photo, report)
from nets.light_prior import fit_prior, panorama_sample
from renderer.sh import equirect_directions, project_equirect, rotate_about_z
from renderer.sky_grid import SkyGrid

from tests.test_light_prior import analytic_sky

GRID = SkyGrid()
#: ARCore layout (SPEC §1): the m = 0 terms are Y00, Y10 (z) and Y20 (3z² − 1).
M_ZERO = [0, 2, 6]


def _spec(yaw=30.0, pitch=20.0, fov=50.0) -> PhotoSpec:
    return PhotoSpec(yaw, pitch, fov, 160, 120, 0.18, (1.0, 1.0, 1.0), 90)


def test_azimuthal_average_keeps_the_m0_terms_and_matches_brute_force():
    c = np.random.default_rng(3).normal(size=9)
    avg = azimuthal_average(c)
    brute = np.mean([rotate_about_z(c, t) for t in np.linspace(0.0, 360.0, 720, endpoint=False)], axis=0)
    np.testing.assert_allclose(avg, brute, atol=1e-12)
    expected = np.zeros(9)
    expected[M_ZERO] = c[M_ZERO]
    np.testing.assert_allclose(avg, expected, atol=1e-12)
    np.testing.assert_allclose(azimuthal_average(rotate_about_z(c, 77.0)), avg, atol=1e-12)
    rgb = np.stack([c, 2 * c, -c], axis=1)
    np.testing.assert_allclose(azimuthal_average(rgb), np.stack([avg, 2 * avg, -avg], axis=1), atol=1e-12)
    with pytest.raises(ValueError, match="5"):
        azimuthal_average(c, turns=4)


def _symmetric_sky(h: int = 64) -> np.ndarray:
    """A panorama that depends on elevation only: bright overhead, dim ground."""
    z = equirect_directions(h, 2 * h)[..., 2]
    lum = np.where(z > 0, 0.5 + 3.0 * z ** 4, 0.1)
    return np.repeat(lum[..., None], 3, axis=2).astype(np.float32)


def test_yaw_blind_brightness_is_exact_without_azimuth_and_averages_to_one():
    assert yaw_blind_c0_ratio(_symmetric_sky(), _spec()) == pytest.approx(1.0, rel=1e-3)
    d = equirect_directions(64, 128)
    pano = (_symmetric_sky() * (1.0 + 0.9 * d[..., :1])).astype(np.float32)     # brighter towards +X
    spec = _spec()
    # at the yaws it averages over, the ratios' geometric mean is 1 by construction
    logs = [math.log(yaw_blind_c0_ratio(pano, _spec(yaw=360.0 * k / 8), yaws=8)) for k in range(8)]
    assert sum(logs) == pytest.approx(0.0, abs=1e-9)
    assert max(abs(x) for x in logs) > 0.05       # the yaw matters here
    assert yaw_blind_c0_ratio(pano, spec) > 0.0


def test_hdr_photo_is_the_phone_photo_before_its_processing():
    pano = analytic_sky(np.random.default_rng(7), 64)
    spec = PhotoSpec(100.0, 30.0, 60.0, 160, 90, 0.2, (1.05, 0.98, 0.97), 95)
    photo, exposure = make_photo(pano, spec)
    hdr = hdr_photo(pano, spec, exposure)
    assert hdr.shape == photo.shape and hdr.dtype == np.float32
    assert float(np.mean(np.abs(np.clip(hdr, 0.0, 1.0) - photo))) < 0.01


def test_the_ceilings_join_the_report():
    rng = np.random.default_rng(9)
    panos = {f"sky{k}": analytic_sky(rng, 64) for k in range(4)}
    panos["flat"] = _symmetric_sky()
    prior = fit_prior([panorama_sample(n, p, GRID) for n, p in panos.items() if n != "flat"])
    specs = [_spec(yaw=y) for y in (0.0, 140.0)]
    rows = evaluate_panorama(prior, panos["flat"], "flat", specs, project_equirect(panos["flat"]), ceilings=True)
    for r in rows:
        assert set(CEILINGS) <= set(r)
        # no azimuth to guess: the yaw-blind ceiling is the truth itself
        assert r["yaw_blind"]["si_rmse"] < 1e-3
        assert r["yaw_blind"]["c0_ratio"] == pytest.approx(1.0, rel=1e-3)
    rows += evaluate_panorama(prior, panos["sky0"], "sky0", specs, project_equirect(panos["sky0"]),
                              ceilings=True)
    result = report(rows)
    assert set(CEILINGS) <= set(result["all"])
    md = format_markdown(result)
    assert "| yaw_blind |" in md and "| estimate_hdr |" in md
    plain = report(evaluate_panorama(prior, panos["sky1"], "sky1", specs[:1], project_equirect(panos["sky1"])))
    assert "yaw_blind" not in plain["all"] and "| yaw_blind |" not in format_markdown(plain)

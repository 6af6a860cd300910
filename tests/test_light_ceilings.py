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


def test_turned_to_gives_the_truths_azimuth_and_keeps_the_rest():
    from nets.light_ceilings import turned_to
    from nets.light_eval import dominant_direction
    rng = np.random.default_rng(4)
    c, truth = rng.normal(size=9), rng.normal(size=9)
    c[0], truth[0] = 3.0, 2.0
    t = turned_to(c, truth)
    d, e = dominant_direction(t), dominant_direction(truth)
    assert math.atan2(d[1], d[0]) == pytest.approx(math.atan2(e[1], e[0]), abs=1e-9)
    np.testing.assert_allclose(azimuthal_average(t), azimuthal_average(c), atol=1e-12)   # only turned
    flat = c.copy()
    flat[[1, 3]] = 0.0                            # no azimuth to turn
    np.testing.assert_allclose(turned_to(flat, truth), flat)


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
    given = {"azimuth_given", "azimuth_given_20"}          # these need an aligned prior (below)
    for r in rows:
        assert set(CEILINGS) - given <= set(r)
        # no azimuth to guess: the yaw-blind ceiling is the truth itself
        assert r["yaw_blind"]["si_rmse"] < 1e-3
        assert r["yaw_blind"]["c0_ratio"] == pytest.approx(1.0, rel=1e-3)
    aligned = fit_prior([panorama_sample(n, p, GRID) for n, p in panos.items() if n != "flat"], aligned=True)
    rows += evaluate_panorama(prior, panos["sky0"], "sky0", specs, project_equirect(panos["sky0"]),
                              ceilings=True, aligned_prior=aligned)
    assert all(given <= set(r) for r in rows[2:])
    result = report(rows)
    assert set(CEILINGS) <= set(result["all"])
    md = format_markdown(result)
    assert "| yaw_blind |" in md and "| estimate_hdr |" in md
    plain = report(evaluate_panorama(prior, panos["sky1"], "sky1", specs[:1], project_equirect(panos["sky1"])))
    assert "yaw_blind" not in plain["all"] and "| yaw_blind |" not in format_markdown(plain)


def test_an_aligned_prior_puts_the_light_where_it_is_given():
    from nets.light_eval import make_photo
    from nets.light_prior import bin_photo, estimate_from_cells, estimate_lighting
    from renderer.errors import InputError
    rng = np.random.default_rng(21)
    skies = [analytic_sky(rng, 64) for _ in range(8)]
    samples = [panorama_sample(f"s{k}", p, GRID) for k, p in enumerate(skies)]
    aligned = fit_prior(samples, aligned=True)
    plain = fit_prior(samples)
    assert aligned.aligned and not plain.aligned
    mean = aligned.mean_sh()
    assert mean[3] > 0.1 * mean[0] and abs(mean[1]) < 1e-9 * mean[0]     # towards +X, symmetric in y
    assert abs(plain.mean_sh()[3]) < 1e-9 * mean[0]                    # every yaw: no azimuth
    photo, _ = make_photo(skies[0], _spec(yaw=40.0, pitch=25.0, fov=60.0))
    cells = bin_photo(GRID, photo, fov_y_deg=60.0, pitch_deg=25.0)
    for az in (-120.0, 10.0, 75.0):
        sh = estimate_from_cells(aligned, cells, az).sh
        got = math.degrees(math.atan2(sh[1], sh[3]))
        assert abs((got - az + 180.0) % 360.0 - 180.0) < 12.0, (az, got)
    with pytest.raises(InputError, match="aligned prior"):
        estimate_lighting(plain, photo, fov_y_deg=60.0, pitch_deg=25.0, azimuth_deg=10.0)
    with pytest.raises(InputError, match="needs the light's azimuth"):
        estimate_lighting(aligned, photo, fov_y_deg=60.0, pitch_deg=25.0)


def test_an_aligned_prior_round_trips(tmp_path):
    from nets.light_prior import load_prior, save_prior
    rng = np.random.default_rng(22)
    aligned = fit_prior([panorama_sample(f"s{k}", analytic_sky(rng, 64), GRID) for k in range(3)], aligned=True)
    back = load_prior(save_prior(aligned, tmp_path / "a.npz"))
    assert back.aligned and np.allclose(back.mean, aligned.mean)


@pytest.mark.slow
def test_a_given_azimuth_beats_the_estimate_on_skies_it_never_saw():
    from nets.light_eval import leave_one_out
    rng = np.random.default_rng(11)
    panos = {f"sky{k}": analytic_sky(rng) for k in range(14)}
    samples = [panorama_sample(n, p, GRID) for n, p in panos.items()]
    r = report(leave_one_out(samples, panos, list(panos)[:6], views=6, seed=2, ceilings=True))["all"]
    assert r["azimuth_given"]["median_si_rmse"] < 0.8 * r["estimate"]["median_si_rmse"]
    assert r["azimuth_given"]["median_angle_deg"] < 0.6 * r["estimate"]["median_angle_deg"]
    assert r["azimuth_given_20"]["median_si_rmse"] < r["estimate"]["median_si_rmse"]


def test_l1_azimuth_reads_the_dominant_direction_off_the_sh():
    from renderer.sh import l1_azimuth
    from nets.light_ceilings import azimuth_of
    c = np.zeros(9)
    c[0] = 1.0
    assert l1_azimuth(c) is None and azimuth_of(c) is None            # ambient: no azimuth
    c[2] = 0.8
    assert l1_azimuth(c) is None                                      # straight above: none either
    for az in (-170.0, -30.0, 0.0, 95.0):
        turned = rotate_about_z(np.array([1.0, 0.0, 0.5, 0.6, 0, 0, 0, 0, 0]), az)   # (c_3, c_1) = (x, y)
        assert l1_azimuth(turned) == pytest.approx(az, abs=1e-9)
    c[3] = 1e-7                                                       # the threshold is the caller's
    assert l1_azimuth(c) is None and azimuth_of(c) == pytest.approx(0.0)

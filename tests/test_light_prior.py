"""The lighting estimate from a photo (renderer/sky_grid.py, nets/light_prior.py,
nets/light_eval.py): geometry checked against closed forms, the estimate
against properties that must hold and against the baselines on a family of
analytic skies it never saw."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nets.light_eval import (PhotoSpec, baselines, dominant_direction, leave_one_out, make_photo,
                             photo_figures, report, true_lighting)
from nets.light_prior import (C0_PER_MEAN, Hyper, estimate_lighting, fit_prior, load_prior,
                              panorama_sample, save_prior)
from renderer.errors import InputError
from renderer.panorama import crop_perspective
from renderer.sh import equirect_directions, equirect_solid_angles, eval_radiance, project_equirect
from renderer.sky_grid import SkyGrid, cell_basis, panorama_cells, photo_cells

GRID = SkyGrid()


def analytic_sky(rng: np.random.Generator, h: int = 128) -> np.ndarray:
    """An outdoor-like panorama: a sky brightening towards the horizon, a sun
    disc at a random direction, a Lambertian ground lit by both (RGB, linear)."""
    d = equirect_directions(h, 2 * h)
    sun_az, sun_el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(10, 70))
    sun = np.array([np.cos(sun_az) * np.cos(sun_el), np.sin(sun_az) * np.cos(sun_el), np.sin(sun_el)])
    cosg = d @ sun
    sky = rng.uniform(0.3, 1.0) * (1.0 + 2.0 * (1 - d[..., 2]) ** 3) * (1 + 1.5 * np.exp(3 * (cosg - 1)))
    sun_power = rng.uniform(2, 30)       # irradiance of the sun over that of the sky
    sa = equirect_solid_angles(h, 2 * h)
    disc = cosg > np.cos(np.radians(4.0))
    up = d[..., 2] > 0
    lum = np.where(up, sky, 0.0)
    sky_e = float(np.sum((lum * np.maximum(d[..., 2], 0) * sa)))
    lum = lum + np.where(disc & up, sun_power * sky_e / max(float(np.sum(sa[disc & up]) * sun[2]), 1e-9), 0)
    e_up = float(np.sum(lum * np.maximum(d[..., 2], 0) * sa))
    albedo = rng.uniform(0.1, 0.4)
    lum = np.where(up, lum, albedo * e_up / np.pi)
    tint = np.array([0.9, 1.0, 1.15])
    return (lum[..., None] * tint).astype(np.float32)


def test_cell_basis_projects_like_the_panorama():
    c = np.array([3.0, 0.4, 1.2, -0.5, 0.3, -0.2, 0.3, 0.25, -0.15])
    smooth = eval_radiance(c, equirect_directions(256, 512).reshape(-1, 3)).reshape(256, 512)
    approx = cell_basis(GRID).T @ panorama_cells(smooth, GRID).ravel()
    np.testing.assert_allclose(approx, c, atol=0.01 * c[0])
    # a sun: c_0 stays exact (cells keep the energy); the rest loses where in its cell the sun is
    pano = analytic_sky(np.random.default_rng(0), 256)[..., 1]
    exact = project_equirect(pano)
    approx = cell_basis(GRID).T @ panorama_cells(pano, GRID).ravel()
    assert approx[0] == pytest.approx(exact[0], rel=1e-9)
    assert np.max(np.abs(approx - exact)) < 0.06 * exact[0]


def test_cell_of_matches_the_panorama_convention():
    dirs = GRID.directions().reshape(-1, 3)
    assert np.array_equal(GRID.cell_of(dirs), np.arange(GRID.size))


@pytest.mark.parametrize("fov,pitch,w,h", [(47.0, 28.44, 160, 120), (70.0, 5.0, 192, 108)])
def test_photo_covers_the_solid_angle_of_its_frustum(fov, pitch, w, h):
    photo = np.ones((h, w, 3), np.float32)
    seen = photo_cells(photo, GRID, fov_y_deg=fov, pitch_deg=pitch)
    a = math.atan(math.tan(math.radians(fov) / 2) * w / h)
    b = math.radians(fov) / 2
    frustum = 4.0 * math.asin(math.sin(a) * math.sin(b))       # solid angle of a rectangular pyramid
    assert float(seen.coverage @ GRID.solid_angles().ravel()) == pytest.approx(frustum, rel=0.01)


def test_a_crop_shows_the_panorama_cells_it_covers():
    pano = analytic_sky(np.random.default_rng(1), 256)
    photo = crop_perspective(pano, yaw_deg=90.0, pitch_deg=10.0, fov_y_deg=60.0, width=480, height=360)
    seen = photo_cells(photo, GRID, fov_y_deg=60.0, pitch_deg=10.0, clip_level=None)
    truth = panorama_cells(pano, GRID).reshape(GRID.size, 3)   # yaw 90: the photo frame is the panorama's
    full = seen.coverage > 0.99
    assert full.sum() >= 4
    np.testing.assert_allclose(seen.radiance[full], truth[full], rtol=0.08)


def _samples(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return [panorama_sample(f"sky{k}", analytic_sky(rng), GRID) for k in range(n)]


@pytest.fixture(scope="module")
def prior():
    return fit_prior(_samples(12, 3))


def test_estimate_scales_with_exposure_and_rejects_bad_photos(prior):
    pano = analytic_sky(np.random.default_rng(99))
    photo = crop_perspective(pano, yaw_deg=30.0, pitch_deg=20.0, fov_y_deg=50.0, width=160, height=120)
    kw = dict(fov_y_deg=50.0, pitch_deg=20.0, clip_level=None)
    a = estimate_lighting(prior, photo, **kw).sh
    b = estimate_lighting(prior, 7.0 * photo, **kw).sh
    np.testing.assert_allclose(b, 7.0 * a, rtol=1e-6)
    with pytest.raises(InputError, match="non-finite"):
        estimate_lighting(prior, np.full((8, 8, 3), np.nan, np.float32), fov_y_deg=50.0, pitch_deg=20.0)


def test_estimate_of_a_mirrored_photo_is_the_mirrored_lighting(prior):
    pano = analytic_sky(np.random.default_rng(5))
    photo = crop_perspective(pano, yaw_deg=0.0, pitch_deg=15.0, fov_y_deg=60.0, width=160, height=120)
    kw = dict(fov_y_deg=60.0, pitch_deg=15.0, clip_level=None)
    a = estimate_lighting(prior, photo, **kw).sh
    b = estimate_lighting(prior, photo[:, ::-1], **kw).sh
    flip_x = np.array([1, 1, 1, -1, -1, 1, 1, -1, 1])     # x → −x in the photo's frame
    np.testing.assert_allclose(b, a * flip_x, atol=2e-3 * abs(a[0]))


def test_prior_round_trips_and_refuses_newer_versions(prior, tmp_path):
    p = save_prior(prior, tmp_path / "prior.npz")
    back = load_prior(p)
    np.testing.assert_allclose(back.mean, prior.mean)
    np.testing.assert_allclose(back.cov, prior.cov, rtol=1e-6, atol=1e-7)
    assert back.hyper == prior.hyper
    with np.load(p) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        mean, cov = z["mean"], z["cov"]
    meta["version"] = 99
    np.savez(tmp_path / "newer.npz", mean=mean, cov=cov, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    with pytest.raises(InputError, match="newer"):
        load_prior(tmp_path / "newer.npz")
    with pytest.raises(InputError, match="not found"):
        load_prior(tmp_path / "missing.npz")


def test_figures_of_a_perfect_and_a_constant_estimate():
    truth = np.array([3.0, 0.4, 1.2, -0.5, 0.1, 0.0, 0.3, 0.2, 0.1])
    f = photo_figures(2.0 * truth, truth)
    assert f["si_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert f["angle_deg"] == pytest.approx(0.0, abs=1e-6)
    assert f["c0_ratio"] == pytest.approx(2.0)
    up = dominant_direction(np.array([1.0, 0, 0, 0, 0, 0, 0, 0, 0]))
    assert np.allclose(up, [0, 0, 1])
    g = photo_figures(np.array([3.0, 0, 0, 0, 0, 0, 0, 0, 0]), truth)
    assert g["angle_deg"] == pytest.approx(math.degrees(math.acos(1.2 / math.sqrt(0.4**2 + 1.2**2 + 0.5**2))))


def test_phone_photo_truth_follows_exposure_and_white_balance():
    pano = analytic_sky(np.random.default_rng(8))
    spec = PhotoSpec(40.0, 20.0, 50.0, 96, 72, 0.18, (1.1, 0.97, 0.9), 90)
    photo, exposure = make_photo(pano, spec)
    assert photo.dtype == np.float32 and photo.shape == (72, 96, 3) and photo.max() <= 1.0
    sh = project_equirect(pano)
    truth = true_lighting(sh, spec, exposure)
    lum = sh @ np.array([0.2126, 0.7152, 0.0722])
    gains = np.asarray(spec.wb_gains) * np.array([0.2126, 0.7152, 0.0722])
    assert truth[0] == pytest.approx(exposure * float(sh[0] @ gains), rel=1e-9)
    assert truth[0] != pytest.approx(exposure * lum[0], rel=1e-3)
    base = baselines(fit_prior(_samples(3, 4)), photo)
    assert base["ambient"][0] == pytest.approx(C0_PER_MEAN * float(np.mean(photo @ np.array([0.2126, 0.7152,
                                                                                             0.0722]))))


@pytest.mark.slow
def test_leave_one_out_beats_the_baselines_on_skies_it_never_saw():
    rng = np.random.default_rng(11)
    panos = {f"sky{k}": analytic_sky(rng) for k in range(14)}
    samples = [panorama_sample(n, p, GRID) for n, p in panos.items()]
    rows = leave_one_out(samples, panos, list(panos)[:6], views=6, seed=2, hyper=Hyper())
    r = report(rows)["all"]
    assert r["photos"] == 36
    assert r["estimate"]["median_si_rmse"] < min(r["ambient"]["median_si_rmse"], r["mean_sh"]["median_si_rmse"])
    # brightness: the baselines take the photo's mean for the sphere's; the estimate knows better
    est_c0 = abs(math.log(r["estimate"]["median_c0_ratio"]))
    assert est_c0 < abs(math.log(r["ambient"]["median_c0_ratio"]))
    assert r["estimate"]["c0_within_1_5"] > r["ambient"]["c0_within_1_5"]

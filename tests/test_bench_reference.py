"""``bench reference``'s equal-noise interpolation (benchmarks/reference.py) on
analytic noise, and ``bench photo``'s unseen photo variants: known answers, no
timing (the benchmarks print figures; they never assert speed)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.reference import equal_noise_spp, fitted_sigma2, loglog_interp, region_errors


def test_equal_noise_spp_of_pure_monte_carlo_noise():
    # noise ∝ 1/sqrt(spp): the crossing is exactly (σ / target)², wherever it falls
    sigma = 0.3
    spps = [1, 2, 4, 8, 16, 32]
    errors = [sigma / math.sqrt(s) for s in spps]
    for target in (0.2, 0.1, 0.07, sigma / math.sqrt(8)):
        spp, extrapolated = equal_noise_spp(spps, errors, target)
        assert spp == pytest.approx((sigma / target) ** 2, rel=1e-9) and not extrapolated
    # beyond the sweep: extrapolated on the same line, and said so
    spp, extrapolated = equal_noise_spp(spps, errors, 0.01)
    assert spp == pytest.approx(900.0, rel=1e-9) and extrapolated
    # below 1 spp (1 spp already better than the target)
    spp, extrapolated = equal_noise_spp(spps, errors, 0.6)
    assert spp == pytest.approx(0.25, rel=1e-9) and extrapolated


def test_equal_noise_spp_uses_the_first_crossing_of_noisy_errors():
    spps = [1, 2, 4, 8]
    errors = [0.4, 0.25, 0.21, 0.1]                  # not exactly 1/sqrt(spp)
    spp, extrapolated = equal_noise_spp(spps, errors, 0.3)
    slope = math.log(0.25 / 0.4) / math.log(2.0)
    assert spp == pytest.approx(math.exp(math.log(0.3 / 0.4) / slope)) and 1 < spp < 2 and not extrapolated
    with pytest.raises(ValueError):
        equal_noise_spp([1], [0.1], 0.1)


def test_loglog_interp_is_exact_on_power_laws():
    xs = [1, 2, 4, 8]
    ys = [3.0 * x ** 0.9 for x in xs]
    for x in (1.5, 3.0, 6.0, 16.0):                  # inside and beyond
        assert loglog_interp(x, xs, ys) == pytest.approx(3.0 * x ** 0.9)


def test_fitted_sigma2_includes_the_reference_noise():
    sigma2, n_ref = 0.04, 512
    spps = np.array([1, 2, 4, 8, 16])
    errors = np.sqrt(sigma2 * (1.0 / spps + 1.0 / n_ref))
    assert fitted_sigma2(spps, errors, n_ref) == pytest.approx(sigma2)


def test_region_errors():
    ref = np.zeros((4, 4, 3), np.float32)
    img = ref.copy()
    img[0, 0] = 2.0
    region = np.zeros((4, 4), bool)
    region[0, :2] = True
    e = region_errors(img, ref, region)
    assert e["rmse"] == pytest.approx(math.sqrt(2.0)) and e["l1"] == pytest.approx(1.0)
    assert e["rmse_image"] == pytest.approx(math.sqrt(4.0 / 16.0))


def test_photo_variants_are_all_different(tmp_path):
    import cv2

    from benchmarks.photo import photo_variant
    src = (np.arange(48 * 64 * 3) % 251).reshape(48, 64, 3).astype(np.uint8)
    images = [cv2.imread(photo_variant(src, k, str(tmp_path))) for k in range(1, 13)]
    assert all(im.shape == src.shape for im in images)
    assert len({im.tobytes() for im in images} | {src.tobytes()}) == 13

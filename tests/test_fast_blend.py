"""The frame blend of the run-time path against the one definition of Eq. 1."""
from __future__ import annotations

import numpy as np
import pytest

from renderer.compositing import blend
from renderer.fast_blend import alpha_box, blend_frame


def _layers(seed: int, h: int = 37, w: int = 53):
    rng = np.random.default_rng(seed)
    f = lambda *shape: rng.normal(size=shape).astype(np.float32)  # noqa: E731 - signed, any range
    alpha = np.zeros((h, w, 1), np.float32)
    alpha[5:20, 11:30] = rng.random((15, 19, 1), dtype=np.float32)
    return f(h, w, 3), f(h, w, 1), alpha, f(h, w, 3), f(h, w, 3)


@pytest.mark.parametrize("seed", range(4))
def test_blend_frame_is_bit_identical_to_eq_1(seed):
    b, s, a, c, r = _layers(seed)
    want = blend(b, s, a, c, r)
    got = blend_frame(b, s, a, c, r)
    assert got.dtype == np.float32 and got.flags.c_contiguous and got.shape == b.shape
    assert np.array_equal(got, want)


def test_constants_and_an_empty_alpha_broadcast_like_eq_1():
    b, s, a, c, r = _layers(7)
    zero1, zero3 = np.zeros((1, 1, 1), np.float32), np.zeros((1, 1, 3), np.float32)
    for args in [(b, zero1, a, c, r), (b, s, zero1, zero3, r), (b, s, np.zeros_like(a), c, zero3),
                 (b, np.full((1, 1, 1), 0.25, np.float32), a, np.full((1, 1, 3), 2.0, np.float32), r)]:
        want = np.broadcast_to(blend(*args), b.shape)
        assert np.array_equal(blend_frame(*args), want)


def test_other_dtypes_go_through_the_definition():
    b, s, a, c, r = (x.astype(np.float64) for x in _layers(3))
    got = blend_frame(b, s, a, c, r)
    assert got.dtype == np.float32
    assert np.allclose(got, blend(b, s, a, c, r), atol=1e-6)


def test_alpha_box_is_the_tight_support():
    a = np.zeros((10, 12, 1), np.float32)
    assert alpha_box(a) is None
    a[3, 4] = 0.5
    a[7, 9] = -1e-30
    assert alpha_box(a) == (3, 8, 4, 10)

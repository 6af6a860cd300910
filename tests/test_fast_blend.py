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


def test_the_boxed_one_pass_blend_is_eq_1_for_sealed_and_writable_layers():
    """Layers marked with their supports take the box path (the photo copied outside the box
    into a recycled buffer, Eq. 1 compiled inside it): bit for bit Eq. 1, whether the layers
    are read-only graph values or fresh arrays, frame after frame."""
    from renderer.layer_support import mark_support
    h, w = 600, 1000                    # over the frame pool's 1 MB: its buffers are recycled
    rng = np.random.default_rng(5)
    photo = rng.random((h, w, 3), dtype=np.float32)
    for frame, sealed in enumerate((True, False, True)):
        y0, x0 = 40 + 7 * frame, 60 + 11 * frame
        s = np.zeros((h, w, 1), np.float32)
        a = np.zeros((h, w, 1), np.float32)
        c = np.full((h, w, 3), np.nan, np.float32)          # not read where A is 0
        r = np.zeros((h, w, 3), np.float32)
        s[y0:y0 + 90, x0:x0 + 150] = rng.random((90, 150, 1), dtype=np.float32)
        a[y0 + 10:y0 + 50, x0 + 20:x0 + 70] = rng.random((40, 50, 1), dtype=np.float32) + np.float32(0.01)
        c[y0 + 10:y0 + 50, x0 + 20:x0 + 70] = rng.normal(size=(40, 50, 3)).astype(np.float32)
        r[y0 + 60:y0 + 120, x0:x0 + 100] = rng.normal(size=(60, 100, 3)).astype(np.float32)
        mark_support(s, (y0, y0 + 90, x0, x0 + 150))
        mark_support(r, (y0 + 60, y0 + 120, x0, x0 + 100))
        if sealed:
            for x in (s, a, c, r):
                x.setflags(write=False)
        got = blend_frame(photo, s, a, c, r)
        want = blend(photo, s, a, np.nan_to_num(c), r)
        assert np.array_equal(got, want), frame


@pytest.mark.parametrize("rows", [900, 901])
def test_a_large_box_in_two_bands_is_the_one_band_blend_bit_for_bit(rows, monkeypatch):
    """With two threads a box of SPLIT_MIN_PIXELS or more is blended in two bands of rows at once
    (the lower on a helper thread): the same bytes as one band, and as Eq. 1, whether the box is
    marked (photo outside it) or the whole frame, with an even or odd number of rows."""
    import renderer.fast_blend as fast_blend
    from renderer.layer_support import mark_support
    h, w = rows, 700
    rng = np.random.default_rng(rows)
    b = rng.random((h, w, 3), dtype=np.float32)
    s = np.zeros((h, w, 1), np.float32)
    a = np.zeros((h, w, 1), np.float32)
    c = rng.normal(size=(h, w, 3)).astype(np.float32)
    r = np.zeros((h, w, 3), np.float32)
    s[50:850] = rng.random((800, w, 1), dtype=np.float32)
    a[300:600, 100:500] = rng.random((300, 400, 1), dtype=np.float32)
    r[40:860, 20:680] = rng.normal(size=(820, 660, 3)).astype(np.float32)
    want = blend(b, s, a, c, r)
    unmarked = blend_frame(b, s, a, c, r, threads=2)          # the whole frame, in two bands
    mark_support(s, (50, 850, 0, w))
    mark_support(r, (40, 860, 20, 680))
    calls = []
    real = fast_blend._eq1_box
    monkeypatch.setattr(fast_blend, "_eq1_box", lambda *args: calls.append(args[-4:]) or real(*args))
    one = blend_frame(b, s, a, c, r, threads=1)
    two = blend_frame(b, s, a, c, r, threads=2)
    assert np.array_equal(unmarked, want) and np.array_equal(one, want) and np.array_equal(two, want)
    assert calls[0] == (40, 860, 0, w) and sorted(calls[1:]) == [(40, 450, 0, w), (450, 860, 0, w)]


def test_warming_loads_the_frame_kernels_a_frame_runs():
    """warm_frame_kernels leaves the compiled kernels of the Blend, the glossy blur, the floor
    shadows, the draws' read-back and the still groups' composite loaded (each with the signature a frame calls), as the engine's own process needs before
    it is ready."""
    from renderer import fast_blend, glossy, group_raster, read_back, shadow_kernels
    from renderer.numba_cache import warm_frame_kernels, warm_frame_kernels_in_background
    warm_frame_kernels()
    for kernel in (fast_blend._eq1_box.compiled(), glossy._variable_blur_lines.compiled(), glossy._reach_box.compiled(),
                   shadow_kernels._accumulate.compiled(), read_back._arrange.compiled(),
                   group_raster._composite.compiled()):
        assert len(kernel.signatures) == 1, kernel
    warm_frame_kernels_in_background()
    warm_frame_kernels_in_background()          # once a process
    from renderer import numba_cache
    assert len(numba_cache._WARMING) == 1
    numba_cache._WARMING[0].join(60)
    assert len(fast_blend._eq1_box.compiled().signatures) == 1

"""The viewer's reduction of large frames to the size shown (app.display_reduce): against OpenCV's
resize (an independent implementation of the same mapping), a rectangle against the whole, and a
drag's frames redone only around the object against the whole conversion of each frame."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.display import to_rgb8
from app.display_reduce import ReducedFrames, affected_rect, area_factor, reduce_rect


@pytest.mark.parametrize("size,shown", [((1920, 1080), (1000, 563)), ((1920, 1080), (900, 506)),
                                        ((3840, 2160), (1100, 619)), ((960, 540), (320, 180)),
                                        ((640, 480), (601, 451))])
def test_the_reduction_is_opencv_s_area_then_bilinear_resize(size, shown):
    """An integer area step (cv2.INTER_AREA at an integer ratio), then cv2.INTER_LINEAR: within
    float32 rounding of OpenCV on random values, whatever the ratio."""
    rng = np.random.default_rng(3)
    w, h = size
    a = rng.random((h, w, 3), dtype=np.float32) * 4.0
    k = area_factor(size, *shown)
    step = cv2.resize(a, (w // k, h // k), interpolation=cv2.INTER_AREA) if k > 1 else a
    want = cv2.resize(step, shown, interpolation=cv2.INTER_LINEAR)
    got = reduce_rect(a, *shown)
    assert got.shape == (shown[1], shown[0], 3) and got.dtype == np.float32 and got.flags.c_contiguous
    assert np.abs(got - want).max() < 4e-5


sizes = st.tuples(st.integers(40, 300), st.integers(40, 300), st.integers(1, 4))


@settings(max_examples=60, deadline=None)
@given(sizes, st.floats(0.05, 1.0), st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_a_box_of_the_frame_changes_only_its_affected_rectangle_and_a_rectangle_is_the_whole_s_pixels(
        dims, scale, corners):
    """Any frame, shown size and box: the reduction of the rectangle :func:`affected_rect` names
    is those pixels of the whole reduction bit for bit, and new values inside the box leave every
    shown pixel outside the rectangle as it was."""
    w, h, c = dims
    tw, th = max(1, int(w * scale)), max(1, int(h * scale))
    rng = np.random.default_rng(w * 1000 + h)
    a = rng.random((h, w, c), dtype=np.float32)
    y0, y1 = sorted(int(v * h) for v in corners[:2])
    x0, x1 = sorted(int(v * w) for v in corners[2:])
    rect = affected_rect((y0, y1, x0, x1), (w, h), tw, th)
    whole = reduce_rect(a, tw, th)
    b = a.copy()
    b[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0, c), dtype=np.float32) + 2.0
    changed = reduce_rect(b, tw, th)
    ry0, ry1, rx0, rx1 = rect
    outside = np.ones((th, tw), bool)
    outside[ry0:ry1, rx0:rx1] = False
    assert np.array_equal(changed[outside], whole[outside])
    if y1 > y0 and x1 > x0:
        assert ry1 > ry0 and rx1 > rx0 and not np.array_equal(changed[~outside], whole[~outside])
        assert np.array_equal(reduce_rect(b, tw, th, rect), changed[ry0:ry1, rx0:rx1])
    else:
        assert rect == (0, 0, 0, 0)


def test_a_drag_s_frames_are_reduced_again_only_around_the_object_and_equal_a_whole_conversion(monkeypatch):
    """ReducedFrames frame after frame (blended composites of one photo, the object moving), then
    new settings, false colour, another photo, an unmarked array, another shown size: the bytes of
    the whole reduction and encoding every time; the moving frames reduce only a rectangle."""
    import app.display_reduce as module
    from renderer.fast_blend import blend_frame
    from test_frame_buffers import effect_layers

    rng = np.random.default_rng(11)
    h, w, tw, th = 360, 640, 300, 169
    photos = [rng.random((h, w, 3), dtype=np.float32) * 1.5 for _ in range(2)]

    def composite(photo, k):
        y0, x0 = 30 + 11 * k, 40 + 23 * k
        return blend_frame(photo, *effect_layers(rng, h, w, (y0, y0 + 70, x0, x0 + 90)))

    reduced = []
    real = module.reduce_rect

    def counting(array, width, height, rect=None):
        reduced.append(rect)
        return real(array, width, height, rect)

    monkeypatch.setattr(module, "reduce_rect", counting)
    frames = ReducedFrames()
    sequence = [(photos[0], k, {}, (tw, th)) for k in range(5)]
    sequence += [(photos[0], 5, {"exposure": 1.0}, (tw, th)), (photos[0], 6, {"exposure": 1.0}, (tw, th)),
                 (photos[0], 7, {"false_colour": True}, (tw, th)), (photos[1], 8, {}, (tw, th)),
                 (photos[1], 9, {}, (tw, th)), (photos[1], 10, {}, (200, 113))]
    for photo, k, options, shown in sequence:
        c = composite(photo, k)
        reduced.clear()
        got = frames.picture(c, *shown, **options)
        assert got.shape == (shown[1], shown[0], 3) and got.flags.c_contiguous
        assert np.array_equal(got, to_rgb8(real(c, *shown), **options)), (k, options)
        incremental = k in (1, 2, 3, 4, 6, 9)          # the same photo, size and settings as the last
        assert (reduced[0] is not None) == incremental, (k, reduced)
        if incremental:
            y0, y1, x0, x1 = reduced[0]
            assert (y1 - y0) * (x1 - x0) < 0.6 * shown[0] * shown[1]
    plain = photos[1] * 0.5                                  # no photo box: converted whole
    assert np.array_equal(frames.picture(plain, tw, th), to_rgb8(real(plain, tw, th)))

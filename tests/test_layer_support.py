"""Support boxes of full-size layers (renderer.layer_support) and the blend that uses them.

The enlargement is checked against the full bilinear resize it replaces (the
same floats), its box against the pixels that are non-zero, and the boxed
blend against Eq. 1's one definition, bit for bit.
"""
from __future__ import annotations

import gc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nets.inference import resize
from renderer.compositing import blend
from renderer.fast_blend import blend_frame
from renderer.layer_support import EMPTY, known_support, mark_support, nonzero_box, union, upsample_supported

SIZES = [(228, 128, 1920, 1080), (228, 128, 1280, 720), (171, 128, 1280, 960), (228, 128, 3840, 2160),
         (97, 61, 1001, 703), (228, 128, 1921, 1080), (5, 4, 17, 9)]


def _confined(rng, h, w, channels):
    a = np.zeros((h, w, channels), np.float32)
    y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
    y1, x1 = min(h, y0 + int(rng.integers(1, 40))), min(w, x0 + int(rng.integers(1, 60)))
    a[y0:y1, x0:x1] = rng.normal(size=(y1 - y0, x1 - x0, channels)).astype(np.float32)
    return a


def _inside(box, shape):
    m = np.zeros(shape[:2], bool)
    m[box[0]:box[1], box[2]:box[3]] = True
    return m


@pytest.mark.parametrize("w, h, width, height", SIZES)
def test_enlargement_is_the_full_resize_and_its_box_holds_every_non_zero_pixel(w, h, width, height):
    rng = np.random.default_rng(w * height)
    for channels in (1, 3):
        for _ in range(6):
            a = _confined(rng, h, w, channels)
            got, want = upsample_supported(a, width, height), resize(a, width, height)
            assert got.shape == (height, width, channels) and got.dtype == np.float32 and got.flags.c_contiguous
            assert np.array_equal(got, want)
            box = known_support(got)
            assert box is not None
            assert not np.any(want[~_inside(box, want.shape)])
            nz = np.argwhere(np.any(want != 0, axis=2))
            tight = (nz[:, 0].min(), nz[:, 0].max() + 1, nz[:, 1].min(), nz[:, 1].max() + 1)
            # the recorded box is the tight one give or take a few pixels of slack
            assert all(abs(int(b) - int(t)) <= 4 for b, t in zip(box, tight))


def test_a_zero_layer_is_empty_and_a_shrink_is_not_marked():
    z = upsample_supported(np.zeros((8, 10, 3), np.float32), 40, 32)
    assert known_support(z) == EMPTY and not np.any(z)
    a = np.ones((40, 50, 1), np.float32)
    small = upsample_supported(a, 20, 10)
    assert known_support(small) is None and np.array_equal(small, resize(a, 20, 10))


def test_a_mark_belongs_to_the_array_object_only():
    a = mark_support(np.zeros((6, 7, 1), np.float32), (1, 3, 2, 9))
    assert known_support(a) == (1, 3, 2, 7)                    # clipped to the layer
    assert known_support(a.copy()) is None and known_support(a[1:]) is None and known_support(1 - a) is None
    assert known_support(mark_support(np.zeros((4, 4, 1), np.float32), (3, 2, 0, 4))) == EMPTY
    key = id(a)
    del a
    gc.collect()
    from renderer import layer_support
    assert key not in layer_support._BOXES
    assert mark_support(np.zeros((2, 2, 1)), None) is not None


def test_union_and_nonzero_box():
    assert union([EMPTY, (1, 4, 2, 5), (3, 9, 0, 3), EMPTY]) == (1, 9, 0, 5)
    assert union([EMPTY]) == EMPTY
    a = np.zeros((5, 6, 2), np.float32)
    assert nonzero_box(a) == EMPTY
    a[2, 4, 1] = -1.0
    a[3, 1, 0] = 2.0
    assert nonzero_box(a) == (2, 4, 1, 5)


def test_nonzero_box_is_the_box_of_the_nonzero_pixels():
    """Against np.argwhere over random sparse layers of 1 to 9 channels (NaN, -0.0 and
    denormals among the values: NaN is non-zero, -0.0 is zero)."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        h, w, c = (int(v) for v in rng.integers(1, 30, 3) % np.array([30, 30, 10]) + np.array([0, 0, 1]))
        h, w = max(h, 1), max(w, 1)
        a = np.zeros((h, w, c), np.float32)
        for _ in range(int(rng.integers(0, 5))):
            a[rng.integers(h), rng.integers(w), rng.integers(c)] = rng.choice([1.0, -0.0, np.nan, -1e-40, 3.5])
        hits = np.argwhere(a != 0)
        want = EMPTY if not len(hits) else (int(hits[:, 0].min()), int(hits[:, 0].max()) + 1,
                                            int(hits[:, 1].min()), int(hits[:, 1].max()) + 1)
        assert nonzero_box(a) == want


def _frame(rng, h=90, w=160):
    b = rng.normal(size=(h, w, 3)).astype(np.float32)
    s = np.zeros((h, w, 1), np.float32)
    s[30:70, 40:120] = rng.random((40, 80, 1), dtype=np.float32)
    a = np.zeros((h, w, 1), np.float32)
    a[35:60, 60:90] = rng.random((25, 30, 1), dtype=np.float32)
    c = rng.normal(size=(h, w, 3)).astype(np.float32)          # non-zero outside A: must not leak
    r = np.zeros((h, w, 3), np.float32)
    r[55:90, 50:110] = rng.normal(size=(35, 60, 3)).astype(np.float32)
    return b, s, a, c, r


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 31), marks=st.tuples(st.booleans(), st.booleans(), st.booleans()),
       loose=st.integers(0, 12))
def test_the_boxed_blend_is_eq_1_bit_for_bit(seed, marks, loose):
    rng = np.random.default_rng(seed)
    b, s, a, c, r = _frame(rng)
    want = blend(b, s, a, c, r)
    for layer, box, marked in ((s, (30, 70, 40, 120), marks[0]), (a, (35, 60, 60, 90), marks[1]),
                               (r, (55, 90, 50, 110), marks[2])):
        if marked:              # a true box, or a looser one: both say "0 outside"
            mark_support(layer, (box[0] - loose, box[1] + loose, box[2] - loose, box[3] + loose))
    got = blend_frame(b, s, a, c, r)
    assert got.dtype == np.float32 and got.flags.c_contiguous
    assert np.array_equal(got, want)
    outside = ~(_inside((30, 90, 40, 120), b.shape))
    assert np.array_equal(got[outside], b[outside])


def test_constant_layers_and_empty_marks_give_the_photo():
    rng = np.random.default_rng(5)
    b = rng.normal(size=(20, 30, 3)).astype(np.float32)
    zero1, zero3 = np.zeros((1, 1, 1), np.float32), np.zeros((1, 1, 3), np.float32)
    s = mark_support(np.zeros((20, 30, 1), np.float32), EMPTY)
    got = blend_frame(b, s, zero1, zero3, zero3)
    assert np.array_equal(got, b) and got is not b
    half = np.full((1, 1, 1), 0.5, np.float32)                  # a non-zero constant reaches everywhere
    assert np.array_equal(blend_frame(b, half, zero1, zero3, zero3), blend(b, half, zero1, zero3, zero3))


def test_other_sizes_resize_as_the_networks_resize():
    rng = np.random.default_rng(2)
    for shape, size in (((40, 50, 1), (20, 10)), ((40, 50, 3), (60, 40)), ((40, 50, 3), (50, 40)),
                        ((40, 50, 3), (30, 80))):
        a = rng.normal(size=shape).astype(np.float32)
        got = upsample_supported(a, *size)
        assert np.array_equal(got, resize(a, *size)) and known_support(got) is None


@pytest.mark.parametrize("marked", [False, True])
def test_mattes_and_ids_read_inside_the_box_are_argmax_and_the_planes(marked):
    """RenderedLayers.mask_layers reads only the objects' rectangle: the same mattes and
    the same id layer as numpy's argmax over the objects (first of equals, 0 where none)."""
    from renderer.realtime_layers import RenderedLayers

    class Layers:                       # the three attributes mask_layers reads
        object_names = ("a", "b", "c")
        masks, mask_layers = RenderedLayers.masks, RenderedLayers.mask_layers

        def __init__(self, m):
            self.object_masks, self.alpha = m, m[..., :1]

        def objects_metadata(self):
            return []

    rng = np.random.default_rng(4)
    m = np.zeros((60, 80, 3), np.float32)
    m[10:40, 20:70] = rng.random((30, 50, 3)).round(1)         # ties and zeros inside
    if marked:
        mark_support(m, (10, 40, 20, 70))
    out = Layers(m).mask_layers()
    ids = (np.argmax(m, axis=-1) + 1).astype(np.float32)
    ids[m.max(axis=-1) <= 0.0] = 0.0
    assert np.array_equal(out["id"][..., 0], ids) and out["id"].shape == (60, 80, 1)
    for k, name in enumerate("abc"):
        assert np.array_equal(out[f"mask_{name}"], m[..., k:k + 1])

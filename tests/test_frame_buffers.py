"""Recycled full-frame buffers (renderer.frame_buffers): what a reused buffer holds is what a
fresh one would, whatever its last user wrote, and a buffer anything still holds is never reused."""
from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer.fast_blend import blend_frame
from renderer.frame_buffers import FrameBuffers
from renderer.layer_support import known_support, mark_support

SHAPE = (300, 400, 3)          # 1.4 MB: pooled (MIN_BYTES is 1 MiB)


def _box(draw_values, h, w):
    y0, y1 = sorted(draw_values[:2])
    x0, x1 = sorted(draw_values[2:])
    return (y0 * h // 100, max(y1 * h // 100, y0 * h // 100 + 1), x0 * w // 100, max(x1 * w // 100, x0 * w // 100 + 1))


def effect_layers(rng, h: int, w: int, box) -> list[np.ndarray]:
    """S, A (one channel) and C, R (three) of an object in ``box`` (y0, y1, x0, x1): random inside,
    0 outside, each marked with the box, as the nodes make them (also used by test_app_display)."""
    y0, y1, x0, x1 = box
    layers = []
    for c in (1, 1, 3, 3):
        a = np.zeros((h, w, c), np.float32)
        a[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0, c), dtype=np.float32)
        layers.append(mark_support(a, box))
    return layers


boxes = st.lists(st.integers(0, 100), min_size=4, max_size=4).map(lambda v: _box(v, *SHAPE[:2]))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(boxes, st.booleans()), min_size=2, max_size=6))
def test_a_reused_zeros_buffer_is_all_zero_whatever_its_last_user_wrote(uses):
    pool = FrameBuffers()
    rng = np.random.default_rng(1)
    for box, marked in uses:
        a = pool.zeros(SHAPE)
        assert a.flags.writeable and a.flags.c_contiguous and a.dtype == np.float32
        assert not a.any()
        assert known_support(a) is None          # the last user's box is not this value's
        y0, y1, x0, x1 = box
        a[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0, 3), dtype=np.float32) + 0.5
        if marked:
            mark_support(a, box)
            with pytest.raises(ValueError):
                a[0, 0, 0] = 1.0                  # a marked value is read-only
        del a                                     # the next use may take it back
    assert pool.reused == len(uses) - 1 and pool.made == 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(boxes, st.booleans(), boxes), min_size=2, max_size=6))
def test_a_reused_buffer_is_zero_outside_the_box_its_caller_fills(uses):
    """FrameBuffers.zeros(shape, filled=box): the last user's support is cleared except where the
    caller says it writes next, so that once the caller has written that box the array is what a
    fresh one written there would be; whatever the boxes (overlapping, apart, inside each other)."""
    pool = FrameBuffers()
    rng = np.random.default_rng(2)
    for box, marked, filled in uses:
        a = pool.zeros(SHAPE, filled=filled)
        fy0, fy1, fx0, fx1 = filled
        a[fy0:fy1, fx0:fx1] = 0.0                 # what the caller writes (here: zeros)
        assert not a.any()
        y0, y1, x0, x1 = box
        a[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0, 3), dtype=np.float32) + 0.5
        if marked:
            mark_support(a, box)
        del a
    assert pool.made + pool.reused == len(uses)


def test_two_layers_of_one_shape_keep_to_their_own_buffers():
    """A frame's two layers of one shape (the colour, a small box, and the reflection, a large one),
    each made while the other's last is still held: after a few frames each takes the buffer it
    left (nothing of the other's large box to clear), and the pool holds one buffer more, not more."""
    from renderer import frame_buffers as fb
    pool = FrameBuffers()
    small, large = (50, 90, 100, 180), (120, 300, 20, 390)
    held = {}
    cleared = []
    real = fb._clear_box
    try:
        fb._clear_box = lambda a, box, filled=None: (cleared.append(sum(
            (b[1] - b[0]) * (b[3] - b[2]) for b in fb._outside(box or (0, a.shape[0], 0, a.shape[1]), filled))
            if box != (0, 0, 0, 0) else 0), real(a, box, filled))
        for frame in range(8):
            for name, box in (("colour", small), ("reflection", large)):
                a = pool.zeros(SHAPE, filled=box)
                y0, y1, x0, x1 = box
                a[y0:y1, x0:x1] = 1.0
                held[name] = mark_support(a, box)      # the last frame's is freed now
    finally:
        fb._clear_box = real
    assert pool.made <= 4
    assert max(cleared[-6:]) < (small[1] - small[0]) * (small[3] - small[2])


def test_a_buffer_that_anything_holds_is_not_handed_out_again():
    pool = FrameBuffers()
    kept = pool.zeros(SHAPE)
    view = pool.zeros(SHAPE)[10:20]               # a view holds its base
    third = pool.zeros(SHAPE)
    assert len({id(kept), id(view.base), id(third)}) == 3 and pool.made == 3
    del third
    again = pool.zeros(SHAPE)
    assert again.base is None and id(again) not in (id(kept), id(view.base)) and pool.reused == 1


def test_the_pool_keeps_its_share_of_the_newest_buffers():
    """Buffers a cache keeps for long do not crowd out a drag's: the newest ones are kept."""
    pool = FrameBuffers(per_shape=2)
    held = [pool.zeros(SHAPE) for _ in range(4)]
    assert pool.made == 4 and [id(s.array) for s in pool._slots[("zeros", SHAPE)]] == [id(a) for a in held[2:]]
    assert all(not a.any() for a in held)
    for _ in range(3):                            # a drag beside the two held: one buffer, over and over
        frame = pool.zeros(SHAPE)
        del frame
    assert pool.made == 5 and pool.reused == 2
    small = pool.zeros((4, 4, 3))                 # under MIN_BYTES: never pooled
    assert not small.any() and sum(len(v) for v in pool._slots.values()) == 2


def test_the_byte_limit_drops_free_buffers_of_other_shapes_first():
    pool = FrameBuffers(max_bytes=3 * int(np.prod(SHAPE)) * 4)
    for _ in range(2):
        pool.zeros(SHAPE)                         # freed at once: one slot, reused
    other = [pool.zeros((SHAPE[0], SHAPE[1] + 8, 3)) for _ in range(3)]
    assert ("zeros", SHAPE) not in pool._slots    # the free one went to make room
    # the third does not fit beside the two in use: the oldest is forgotten (its holder keeps it)
    assert [id(s.array) for s in pool._slots[("zeros", other[0].shape)]] == [id(a) for a in other[1:]]
    assert not any(a.any() for a in other)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(boxes, st.booleans()), min_size=2, max_size=6))
def test_photo_outside_equals_the_photo_outside_the_box_across_reuses_and_photos(uses):
    pool = FrameBuffers()
    rng = np.random.default_rng(2)
    photos = [rng.random(SHAPE, dtype=np.float32) for _ in range(2)]
    for box, second in uses:
        photo = photos[int(second)]
        out = pool.photo_outside(photo, box)
        y0, y1, x0, x1 = box
        outside = np.ones(SHAPE[:2], bool)
        outside[y0:y1, x0:x1] = False
        np.testing.assert_array_equal(out[outside], photo[outside])
        out[y0:y1, x0:x1] = -1.0                  # the caller fills the box
        out.flags.writeable = False
        del out
    assert pool.reused == len(uses) - 1


def test_the_blend_of_a_drag_is_bit_identical_to_fresh_buffers_and_reuses_them(monkeypatch):
    """blend_frame over moving objects: the same floats as with the pool off, and the pool is used."""
    from renderer import fast_blend, frame_buffers
    rng = np.random.default_rng(3)
    h, w = 360, 640
    photo = rng.random((h, w, 3), dtype=np.float32)

    frames = [effect_layers(rng, h, w, (40 + 20 * k, 130 + 20 * k, 60 + 37 * k, 180 + 37 * k)) for k in range(6)]
    pool = FrameBuffers()
    monkeypatch.setattr(fast_blend, "FRAMES", pool)
    pooled = []
    for s, a, c, r in frames:
        out = blend_frame(photo, s, a, c, r)
        pooled.append(out.copy())
        assert not out.flags.writeable
        del out
    assert pool.reused == len(frames) - 1
    monkeypatch.setattr(frame_buffers, "MIN_BYTES", 1 << 60)
    for (s, a, c, r), got in zip(frames, pooled):
        np.testing.assert_array_equal(got, blend_frame(photo, s, a, c, r))


def test_threads_never_share_a_buffer():
    pool = FrameBuffers(per_shape=3)
    seen, errors = [], []
    barrier = threading.Barrier(3)

    def work(k):
        try:
            barrier.wait()
            for _ in range(30):
                a = pool.zeros(SHAPE)
                a[...] = k                         # a shared buffer would show another thread's k
                assert np.all(a == k)
                a[...] = 0
                seen.append(id(a))
                del a
        except BaseException as exc:               # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k + 1,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert pool.reused > 0


def test_a_large_buffer_made_new_gets_a_spare_written_ahead():
    """A buffer of SPARE_MIN_BYTES or more made new is followed by one spare of its shape, made
    on a helper thread: the next frame that needs one while the first is held claims the spare
    (all zeros, nothing made), and a small buffer gets none."""
    from renderer.frame_buffers import SPARE_MIN_BYTES, FrameBuffers
    pool = FrameBuffers()
    shape = (1080, 1920, 3)
    assert 4 * np.prod(shape) >= SPARE_MIN_BYTES
    first = pool.zeros(shape)
    first[5:9, 7:11] = 3.0
    assert pool.wait_for_spares() and pool.spares == 1 and pool.made == 1
    second = pool.zeros(shape)              # the first is still held
    assert second is not first and pool.made == 1 and pool.reused == 1
    assert not np.any(second)
    photo = np.full(shape, 0.25, np.float32)
    out = pool.photo_outside(photo, (10, 20, 30, 40))
    assert pool.wait_for_spares() and pool.spares == 2 and pool.made == 2
    again = pool.photo_outside(photo, (0, 5, 0, 5))     # the spare: the photo copied outside the box
    assert again is not out and pool.made == 2
    inside = np.zeros(shape[:2], bool)
    inside[0:5, 0:5] = True
    assert np.all(again[~inside] == 0.25)
    small = pool.zeros((100, 100, 1))
    assert pool.wait_for_spares() and pool.spares == 2 and small is not None


def test_a_frame_counted_and_reserved_is_made_again_from_free_buffers_while_the_first_is_held():
    """count_from/counted tell what one frame took, by kind and shape; reserve makes free buffers
    up to those counts (pages written, all zeros): a second frame like it, while everything of the
    first is still held, makes no buffer and gets what a fresh one holds."""
    pool = FrameBuffers()
    big, small = (1080, 1920, 3), (1080, 1920, 1)
    photo = np.full(big, 0.5, np.float32)

    def frame():
        layers = [pool.zeros(big), pool.zeros(big), pool.zeros(small)]
        for a in layers:
            a[100:200, 300:400] = 7.0
            mark_support(a, (100, 200, 300, 400))
        return layers + [pool.photo_outside(photo, (100, 200, 300, 400))]

    pool.count_from()
    first = frame()
    counts = pool.counted()
    assert counts == {("zeros", big): 2, ("zeros", small): 1, ("photo", big): 1}
    assert pool.counted() == {}                       # counting stopped
    pool.wait_for_spares()
    pool.reserve(counts, wait=True)
    assert {k: pool.free_count(k) for k in counts} == counts
    made = pool.made
    second = frame()
    assert pool.made == made
    assert all(a is not b for a, b in zip(first, second))
    outside = np.ones(big[:2], bool)
    outside[100:200, 300:400] = False
    assert all(not np.any(a[outside]) for a in second[:3]) and np.all(second[3][outside] == 0.5)


def test_reserve_stays_within_the_byte_limit_and_never_drops_a_held_buffer():
    """reserve only fills the pool's room: free buffers of other shapes go for it, held ones stay."""
    shape = (512, 512, 3)                             # 3 MiB
    nbytes = 4 * int(np.prod(shape))
    pool = FrameBuffers(max_bytes=3 * nbytes)
    held = [pool.zeros(shape), pool.zeros(shape)]
    other = pool.zeros((600, 600, 1))                 # 1.4 MB, then freed
    del other
    pool.wait_for_spares()
    pool.reserve({("zeros", shape): 5}, wait=True)
    pooled = sum(s.array.nbytes for slots in pool._slots.values() for s in slots)
    assert pooled <= 3 * nbytes
    assert pool.free_count(("zeros", shape)) == 1 and pool.reserved <= 1
    assert all(any(s.array is h for s in pool._slots[("zeros", shape)]) for h in held)


def test_reserve_does_not_drop_what_it_made_for_another_shape():
    """Where the pool has room for one of two shapes asked for, the first is made and kept: the
    second does not push it out again."""
    a, b = ("zeros", (512, 512, 3)), ("zeros", (512, 512, 4))
    pool = FrameBuffers(max_bytes=5 << 20)            # room for the 3 MiB one, not both
    pool.reserve({a: 1, b: 1}, wait=True)
    assert pool.free_count(a) == 1 and pool.free_count(b) == 0 and pool.reserved == 1

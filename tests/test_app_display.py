"""Display conversion of the viewer and the inspector, against the sRGB
formula of renderer.colour (an independent implementation)."""
from __future__ import annotations

import numpy as np
import pytest

from app.display import channel_choices, select_channels, sh_probe, thumbnail, thumbnail_for, to_rgb8
from renderer.colour import linear_to_srgb


def _exact(x):
    return np.rint(linear_to_srgb(np.clip(np.asarray(x, np.float64), 0, 1)) * 255)


def test_srgb_within_one_level_on_a_fine_ramp():
    ramp = np.linspace(0, 1, 200001, dtype=np.float32).reshape(1, -1, 1)
    got = to_rgb8(ramp, channel="c0")
    assert got.shape == (1, 200001, 3) and got.dtype == np.uint8
    assert np.abs(got[..., 0].astype(int) - _exact(ramp[..., 0])).max() <= 1
    assert (got[..., 0] == got[..., 2]).all()


def test_exposure_nan_inf_and_negative():
    a = np.array([[[0.1, 0.2, 0.05], [np.nan, np.inf, -1.0]]], np.float32)
    two = to_rgb8(a, exposure=1.0)
    assert np.abs(two[0, 0].astype(int) - _exact(2 * a[0, 0])).max() <= 1
    assert list(to_rgb8(a)[0, 1]) == [0, 255, 0]
    # the same with a gain, and -inf, huge and tiny negative values
    b = np.array([[[np.nan, -np.inf, 1e30], [-1e-30, 0.0, 0.5]]], np.float32)
    for stops in (-3.0, 0.0, 2.5):
        got = to_rgb8(b, exposure=stops)
        assert list(got[0, 0]) == [0, 0, 255] and list(got[0, 1, :2]) == [0, 0]
        assert abs(int(got[0, 1, 2]) - int(_exact(0.5 * 2 ** stops))) <= 1


def test_the_compiled_encoding_gives_the_codes_of_opencv_s_four_passes():
    """encode_srgb8's one compiled pass against the OpenCV passes it replaced (clip at 0 and
    1/gain, sqrt, convertScaleAbs with 255·√gain, table): the same 8-bit codes everywhere."""
    import math

    import cv2

    from app.display import SQRT_SRGB_LUT, encode_srgb8

    def four_passes(x, gain):
        flat = np.ascontiguousarray(x, dtype=np.float32).reshape(x.shape[0], -1)
        y = cv2.max(flat, 0.0)
        cv2.min(y, min(1.0 / gain, 3e38), dst=y)
        code = cv2.convertScaleAbs(cv2.sqrt(y, dst=y), alpha=255.0 * math.sqrt(gain))
        return cv2.LUT(code, SQRT_SRGB_LUT).reshape(x.shape)

    rng = np.random.default_rng(4)
    x = (rng.random((97, 131, 3), dtype=np.float32) * 1.6 - 0.3).astype(np.float32)
    x[0, :6, 0] = [np.nan, np.inf, -np.inf, 1e30, -1e-30, 1.0]
    ramp = np.linspace(0.0, 1.0, 65537, dtype=np.float32).reshape(1, -1, 1)
    for gain in (1.0, 0.125, 2.0 ** 2.5, 1e-3, 1e3):
        for a in (x, x[:, ::2], ramp):
            assert np.array_equal(encode_srgb8(a, gain), four_passes(a, gain)), gain


def test_channels_and_false_colour():
    a = np.zeros((2, 2, 3), np.float32)
    a[..., 1] = 0.5
    assert channel_choices(a) == ["RGB", "R", "G", "B", "L"]
    assert np.array_equal(select_channels(a, "G"), a[..., 1:2])
    lum = select_channels(a, "L")[..., 0]
    assert np.allclose(lum, 0.7152 * 0.5)
    with pytest.raises(ValueError):
        select_channels(a, "c7")
    signed = np.array([[[-1.0], [0.0], [1.0]]], np.float32)
    fc = to_rgb8(signed, channel="c0", false_colour=True)[0].astype(int)
    assert fc[0, 2] > 200 and fc[0, 0] < 120       # negative: blue
    assert fc[2, 0] > 200 and fc[2, 2] < 120       # positive: orange
    assert fc[1].max() == 0                        # zero: black


def test_thumbnails():
    big = np.random.default_rng(0).random((720, 1280, 9), dtype=np.float32)
    t = thumbnail(big, 112)
    assert t.shape == (63, 112, 3) and t.dtype == np.uint8
    assert thumbnail_for({"B": big[..., :3], "S": big[..., :1]}).shape == (63, 112, 3)
    assert thumbnail_for(np.ones((1, 1, 3), np.float32)).shape == (56, 56, 3)
    assert thumbnail_for(object()) is None
    # light from above: the top of the probe sphere is brighter than its bottom
    probe = sh_probe([1.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 64)
    assert probe[10, 32].mean() > probe[54, 32].mean()


def test_sh_preview_shows_a_sphere_and_a_latlong_panorama():
    from app.display import sh_latlong, sh_preview
    # light from +X (c_3 > 0): the centre column of the panorama looks along +X
    c = [1.0, 0.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0]
    pano = sh_latlong(c, 32)
    assert pano.shape == (32, 64, 3) and pano.dtype == np.uint8
    assert pano[16, 32].mean() > pano[16, 1].mean()          # +X brighter than −X (the edges)
    up = sh_latlong([1.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 32)
    assert up[1, 32].mean() > up[30, 32].mean()              # row 0 is the zenith
    assert sh_preview(c, 32).shape == (32, 96, 3)
    assert thumbnail_for(np.asarray(c)).shape == (37, 111, 3)


def test_display_and_view_transforms_follow_opencolorio():
    """The viewer's displays and views are OCIO's: the default pair is the fast sRGB path
    (within one level of OCIO's sRGB display), others are OCIO's processors, quantised."""
    ocio = pytest.importorskip("PyOpenColorIO")
    from renderer.colour_management import CONFIG_URI, WORKING_SPACE
    rng = np.random.default_rng(3)
    lin = rng.uniform(0.0, 1.2, (8, 9, 3)).astype(np.float32)

    def ocio_display(display, view):
        cfg = ocio.Config.CreateFromFile(CONFIG_URI)
        t = ocio.DisplayViewTransform(src=WORKING_SPACE, display=display, view=view)
        out = lin.copy()
        cfg.getProcessor(t).getDefaultCPUProcessor().applyRGB(out)
        return np.clip(np.round(out * 255), 0, 255)

    fast = to_rgb8(lin).astype(int)
    assert np.abs(fast - ocio_display("sRGB - Display", "Un-tone-mapped")).max() <= 1
    for display, view in (("Rec.1886 Rec.709 - Display", "Un-tone-mapped"),
                          ("sRGB - Display", "ACES 2.0 - SDR 100 nits (Rec.709)")):
        got = to_rgb8(lin, display=display, view=view).astype(int)
        assert np.abs(got - ocio_display(display, view)).max() <= 1, (display, view)
        assert np.abs(got - fast).max() > 3                      # a different picture
    brighter = to_rgb8(lin, gamma=2.0).astype(int)
    assert np.all(brighter >= fast - 1) and brighter.mean() > fast.mean() + 5


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_a_frame_reduced_for_display_is_its_area_mean(channels):
    """The viewer's reduction of a large frame (app.display_reduce.reduce_rect): the exact
    size, and on smooth content the area mean of the frame within a hundredth."""
    import cv2
    from app.display_reduce import reduce_rect as reduce_for_display
    h, w = 900, 1600
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    a = np.stack([(x / w) ** 2, y / h, 0.5 + 0.2 * np.sin(x / 97.0), 0.25 + 0 * x][:channels], axis=-1)
    for size in ((700, 394), (400, 225), (1600, 900)):
        got = reduce_for_display(a, *size)
        assert got.shape == (size[1], size[0], channels) and got.dtype == np.float32
        want = cv2.resize(a, size, interpolation=cv2.INTER_AREA).reshape(got.shape)
        assert np.abs(got - want).max() < 0.01


def test_an_8_bit_picture_shrunk_for_the_viewer_is_its_area_mean():
    """The viewer's scaling of an 8-bit picture (app.display.shrink_picture): its dtype and
    size; below half size within two levels of the area mean on smooth content; at half size
    exactly the area mean; above half size the bilinear resampling, as before."""
    import cv2
    from app.display import shrink_picture
    h, w = 1080, 1920
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    a = np.clip(np.stack([255 * (x / w) ** 2, 255 * y / h, 128 + 60 * np.sin(x / 97.0)], axis=-1), 0, 255)
    a = a.astype(np.uint8)
    for size in ((880, 495), (700, 394), (960, 540), (1200, 675), (2400, 1350)):
        got = shrink_picture(a, *size)
        assert got.shape == (size[1], size[0], 3) and got.dtype == np.uint8 and got.flags.c_contiguous
        area = cv2.resize(a, size, interpolation=cv2.INTER_AREA).astype(int)
        if size[0] * 2 <= w:
            assert np.abs(got.astype(int) - area).max() <= 2, size
        if size == (960, 540):
            assert np.array_equal(got, area)
        if size[0] * 2 > w:
            assert np.array_equal(got, cv2.resize(a, size, interpolation=cv2.INTER_LINEAR))


def test_a_drag_s_composites_are_encoded_again_only_where_they_changed_and_equal_a_whole_encoding(monkeypatch):
    """FrameEncoder against to_rgb8 of the whole frame, frame after frame: blended composites of
    one photo with a moving object, then new settings, false colour, another photo, an unmarked
    array.  The same bytes every time; the encoding is redone only in the boxes."""
    from app.display import FrameEncoder
    from renderer.fast_blend import blend_frame
    from renderer.layer_support import known_photo_box
    from test_frame_buffers import effect_layers

    import app.display as display
    rng = np.random.default_rng(7)
    h, w = 240, 320
    monkeypatch.setattr(display, "INCREMENTAL_MIN_PIXELS", h * w)     # this small frame counts as large
    photos = [rng.random((h, w, 3), dtype=np.float32) * 1.5 for _ in range(2)]

    def composite(photo, k):
        y0, x0 = 20 + 13 * k, 30 + 21 * k
        return blend_frame(photo, *effect_layers(rng, h, w, (y0, y0 + 60, x0, x0 + 80)))

    enc = FrameEncoder()
    calls = []
    real = display.to_rgb8

    def counting(array, **kw):
        calls.append(array.shape[:2])
        return real(array, **kw)

    display.to_rgb8 = counting
    try:
        frames = [(photos[0], k, {}) for k in range(5)]
        frames += [(photos[0], 5, {"exposure": 1.0}), (photos[0], 6, {"exposure": 1.0, "channel": "L"}),
                   (photos[0], 7, {"false_colour": True}), (photos[1], 8, {}), (photos[1], 9, {})]
        for photo, k, settings in frames:
            c = composite(photo, k)
            assert known_photo_box(c) is not None and known_photo_box(c)[0] is photo
            calls.clear()
            got = enc.encode(c, **settings)
            assert np.array_equal(got, real(c, **settings)), (k, settings)
        plain = photos[1] * 0.5                          # no photo box: encoded whole
        assert np.array_equal(enc.encode(plain), real(plain))
    finally:
        display.to_rgb8 = real
    # the last composite of photo 1 followed photo 1's other one: only their boxes were encoded
    enc2 = FrameEncoder()
    display.to_rgb8 = counting
    try:
        enc2.encode(composite(photos[1], 0))
        calls.clear()
        enc2.encode(composite(photos[1], 1))
        assert len(calls) == 1 and calls[0][0] * calls[0][1] < h * w / 2, calls
        monkeypatch.setattr(display, "INCREMENTAL_MIN_PIXELS", h * w + 1)      # a small frame: whole
        calls.clear()
        enc2.encode(composite(photos[1], 2))
        assert calls == [(h, w)]
    finally:
        display.to_rgb8 = real


def test_a_thumbnail_reduces_the_layer_before_it_replaces_nan_and_inf():
    """A 1080p layer's thumbnail (app.display.thumbnail): the area mean of the layer, encoded;
    a NaN or an infinity changes only the thumbnail pixels whose area holds it (NaN black,
    +inf white), and the picture is the clean layer's everywhere else."""
    import cv2
    from app.display import thumbnail
    rng = np.random.default_rng(5)
    a = rng.random((1080, 1920, 3), dtype=np.float32) * 0.8
    clean = thumbnail(a)
    assert clean.shape == (63, 112, 3) and clean.dtype == np.uint8
    assert np.array_equal(clean, to_rgb8(cv2.resize(a, (112, 63), interpolation=cv2.INTER_AREA)))
    for value, shown in ((np.nan, 0), (np.inf, 255)):
        b = a.copy()
        b[500, 1000] = value
        got = thumbnail(b)
        differs = np.argwhere(np.any(got != clean, axis=2))
        assert 1 <= len(differs) <= 4, differs
        ty, tx = 500 * 63 / 1080, 1000 * 112 / 1920
        assert np.all(np.abs(differs - [ty, tx]) <= 1.5), differs
        assert np.all(got[tuple(differs.T)] == shown)

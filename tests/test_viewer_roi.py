"""The viewer's region of interest and alpha view (issue 17): the ROI's
statistics and ROI-limited display against plain numpy, the ROI's drag
geometry, and the real viewer panel driven with QTest mouse events."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from app.display import channel_choices, pick_channel, select_channels, to_rgb8
from app.display_roi import dimmed, format_roi_statistics, roi_box, roi_statistics, to_rgb8_roi

RNG = np.random.default_rng(17)


def _numbers(text: str, name: str) -> np.ndarray:
    """The numbers after ``name [`` in a readout line."""
    return np.array([float(v) for v in re.search(name + r" \[([^\]]*)\]", text).group(1).split()])


# ------------------------------------------------------------------ numpy
def test_roi_statistics_match_numpy_with_nan_and_a_smaller_layer():
    a = RNG.normal(0.3, 2.0, (45, 80, 4)).astype(np.float32)      # a layer at 1/4 of a 320×180 photo
    a[12, 20, 1] = np.nan
    roi = (41, 30, 163, 101)                                         # photo pixels, half-open
    s = roi_statistics(a, roi, (320, 180))
    x0, y0, x1, y1 = 41 // 4, 30 // 4, -(-163 // 4), -(-101 // 4)   # every layer pixel the ROI touches
    assert s.box == (x0, y0, x1, y1) == (10, 7, 41, 26)
    crop = a[y0:y1, x0:x1].astype(np.float64)
    assert s.count == crop.shape[0] * crop.shape[1]
    for got, want in ((s.min, np.nanmin(crop, axis=(0, 1))), (s.max, np.nanmax(crop, axis=(0, 1))),
                      (s.mean, np.nanmean(crop, axis=(0, 1)))):
        assert got.shape == (4,) and np.allclose(got, want, rtol=1e-12, atol=0)
    text = format_roi_statistics(s)
    assert text.startswith("ROI 31×19 px")
    assert np.allclose(_numbers(text, "mean"), crop.reshape(-1, 4).mean(0, where=~np.isnan(crop.reshape(-1, 4))),
                       rtol=1e-3, atol=1e-4)
    # the photo's own resolution, a constant, and a region off the picture
    full = roi_statistics(a, (3, 4, 5, 9))
    assert full.box == (3, 4, 5, 9) and np.allclose(full.max, a[4:9, 3:5].max(axis=(0, 1)))
    const = np.full((1, 1, 3), 0.25, np.float32)
    assert roi_box((100, 50, 120, 60), (320, 180), const.shape) == (0, 0, 1, 1)
    assert roi_statistics(a, (400, 0, 500, 10), (320, 180)) is None
    assert format_roi_statistics(None) == "ROI: outside the picture"
    assert roi_box((-10, -5, 7, 3), None, (20, 30)) == (0, 0, 7, 3)


def test_only_the_roi_goes_through_the_display_conversion():
    a = RNG.random((60, 90, 3), dtype=np.float32) * 2.0
    box = (13, 7, 50, 41)
    settings = dict(channel="G", exposure=0.5, gamma=1.0)
    last = to_rgb8(RNG.random((60, 90, 3), dtype=np.float32))   # the last frame
    outside = dimmed(last)
    assert np.array_equal(outside, last // 2)
    out = to_rgb8_roi(a, box, outside, **settings)
    x0, y0, x1, y1 = box
    assert out.shape == (60, 90, 3) and out.dtype == np.uint8 and out.flags.c_contiguous
    assert np.array_equal(out[y0:y1, x0:x1], to_rgb8(a[y0:y1, x0:x1], **settings))
    mask = np.ones((60, 90), bool)
    mask[y0:y1, x0:x1] = False
    assert np.array_equal(out[mask], last[mask] // 2)            # outside: the dimmed last frame
    assert np.array_equal(to_rgb8_roi(a, box, None, **settings)[mask], np.zeros((mask.sum(), 3), np.uint8))


def test_the_picture_around_the_roi_follows_proxy_frames_and_new_photos():
    from app.viewer_roi import RoiPicture
    last = to_rgb8(RNG.random((60, 90, 3), dtype=np.float32))
    pic = RoiPicture()
    pic.reset(last)
    half = RNG.random((30, 45, 3), dtype=np.float32)
    rgb, box = pic.picture(half, (20, 10, 40, 30), (90, 60), {}, proxy=2)      # a drag's proxy frame
    assert box == (10, 5, 20, 15) and rgb.shape == (30, 45, 3)
    assert np.array_equal(rgb[box[1]:box[3], box[0]:box[2]], to_rgb8(half[5:15, 10:20]))
    assert np.array_equal(pic.base, last // 2)                                 # the full frame stays the base
    other = RNG.random((40, 50, 3), dtype=np.float32)                          # another photo, full resolution
    rgb, box = pic.picture(other, (100, 0, 120, 10), (50, 40), {})
    assert box is None and np.array_equal(rgb, to_rgb8(other) // 2)


def test_alpha_is_a_channel_choice():
    rgba = RNG.random((4, 5, 4), dtype=np.float32)
    mask = RNG.random((4, 5, 1), dtype=np.float32)
    assert channel_choices(rgba) == ["RGB", "R", "G", "B", "A", "L"]
    assert channel_choices(mask) == ["c0", "A"]
    assert np.array_equal(select_channels(rgba, "A"), rgba[..., 3:4])
    assert np.array_equal(select_channels(rgba, "c3"), rgba[..., 3:4])     # saved settings' name still works
    assert np.array_equal(select_channels(mask, "A"), mask)
    with pytest.raises(ValueError):
        select_channels(rgba[..., :3], "A")
    grey = to_rgb8(rgba, channel="A")
    assert np.array_equal(grey[..., 0], grey[..., 2]) and np.array_equal(grey, to_rgb8(rgba[..., 3:], channel="c0"))
    assert pick_channel("c3", channel_choices(rgba)) == "A"
    assert pick_channel("A", channel_choices(mask)) == "A"
    assert pick_channel("A", ["RGB", "R", "G", "B", "L"]) == "RGB"


def test_roi_drag_geometry():
    from app.viewer_roi import RoiEditor
    e = RoiEditor()
    assert not e.press(10, 10, 2.0, (200, 100))                 # off: the press is the placement's
    e.set_enabled(True)
    assert e.press(150.4, 80.2, 2.0, (200, 100))                # armed: draws
    e.move(250, 20.6)                                           # dragged past the photo's right edge
    assert e.active_roi() == (150.4, 20.6, 200.0, 80.2)
    assert e.release() and e.roi == (150, 21, 200, 80) and not e.armed
    assert not e.press(175, 70, 2.0, (200, 100))                # inside, off the handles: placement's
    assert e.press(151, 79, 2.0, (200, 100)) and e.part == "bl"
    e.move(121, 99)
    assert e.release() and e.roi == (120, 21, 200, 100)
    assert e.press(160, 60.5, 2.0, (200, 100)) and e.part == "move"
    e.move(100, 10)                                             # moved, kept on the photo
    assert e.release() and e.roi == (60, 0, 140, 79)
    e.set_enabled(False)
    e.set_enabled(True)                                         # on again: armed; a click keeps the ROI
    assert e.press(5, 5, 2.0, (200, 100))
    assert not e.release() and e.roi == (60, 0, 140, 79) and not e.armed


# ------------------------------------------------------------------ the viewer
@pytest.fixture
def panel(qtbot, tmp_path, monkeypatch):
    """A viewer panel of 900 × 600 on screen, its settings in a temporary folder."""
    pytest.importorskip("pytestqt")
    monkeypatch.setenv("NEUCOMP_STATE_DIR", str(tmp_path / "state"))
    from app.document import Document
    from app.placement import PlacementController
    from app.viewer import ViewerPanel
    panel = ViewerPanel(PlacementController(Document()))
    qtbot.addWidget(panel)
    panel.resize(900, 600)
    panel.show()
    qtbot.waitExposed(panel)
    return panel


@pytest.mark.gui
def test_the_viewer_roi_is_dragged_shown_measured_and_remembered(panel, qtbot):
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest
    from app.document import Document
    from app.placement import PlacementController
    from app.settings import viewer_roi
    from app.viewer import ViewerPanel

    c = panel.canvas
    c.photo_size = (320, 180)                                   # the layer is at half the photo's size
    a = RNG.random((90, 160, 4), dtype=np.float32) * 1.5
    panel.set_value(("n", "matte"), a)
    assert [panel.channel.itemText(i) for i in range(panel.channel.count())] == ["RGB", "R", "G", "B", "A", "L"]
    full = c.rgb8.copy()
    assert np.array_equal(full, to_rgb8(a))

    panel.activateWindow()
    QTest.qWaitForWindowActive(panel)
    c.setFocus()
    QTest.keyClick(c, Qt.Key.Key_W, Qt.KeyboardModifier.AltModifier)     # Alt+W: ROI on, armed
    assert panel.roi_button.isChecked() and c.roi.armed
    assert not c.grab().isNull()                                        # the "drag to draw" line paints

    def at(col, row) -> QPoint:
        return c.photo_to_widget(col, row).toPoint()

    start, end = at(41, 31), at(203, 141)
    QTest.mousePress(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, start)
    QTest.mouseMove(c, at(120, 90))
    QTest.mouseMove(c, end)
    QTest.mouseRelease(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, end)
    p0, p1 = c.widget_to_photo(start.toPointF()), c.widget_to_photo(end.toPointF())
    want = (round(p0[0]), round(p0[1]), round(p1[0]), round(p1[1]))
    assert c.roi.roi == want and abs(want[0] - 41) <= 1 and abs(want[3] - 141) <= 1
    assert viewer_roi() == (True, want)
    shot = c.grab().toImage()                                           # the rectangle is drawn where the ROI is
    left, top = c.photo_to_widget(want[0], want[1]).toPoint().x(), c.photo_to_widget(want[0], want[1]).toPoint().y()
    bottom = c.photo_to_widget(want[0], want[3]).toPoint().y()
    yellow = [(shot.pixelColor(left + dx, y).red(), shot.pixelColor(left + dx, y).blue())
              for dx in (-1, 0, 1) for y in range(top + 8, bottom - 8)]
    assert sum(r > 200 and b < 160 for r, b in yellow) > (bottom - top) / 4

    x0, y0 = math.floor(want[0] / 2), math.floor(want[1] / 2)
    x1, y1 = math.ceil(want[2] / 2), math.ceil(want[3] / 2)
    rgb = c.rgb8
    assert np.array_equal(rgb[y0:y1, x0:x1], to_rgb8(a[y0:y1, x0:x1]))
    mask = np.ones(a.shape[:2], bool)
    mask[y0:y1, x0:x1] = False
    assert np.array_equal(rgb[mask], full[mask] // 2)                   # dimmed last frame around it

    crop = a[y0:y1, x0:x1].reshape(-1, 4).astype(np.float64)
    text = panel.roi_label.text()
    assert panel.roi_label.isVisibleTo(panel) and f"ROI {x1 - x0}×{y1 - y0} px" in text
    for name, want_v in (("min", crop.min(0)), ("max", crop.max(0)), ("mean", crop.mean(0))):
        assert np.allclose(_numbers(text, name), want_v, rtol=1e-3, atol=1e-4)

    # alpha inside the ROI only
    panel.channel.setCurrentText("A")
    assert np.array_equal(c.rgb8[y0:y1, x0:x1], to_rgb8(a[y0:y1, x0:x1, 3:]))
    assert np.array_equal(c.rgb8[mask], full[mask] // 2)

    # the right edge, zoomed in: the ROI stays in photo pixels
    c.zoom_about(2.0, c.rect().center().toPointF())
    grab, to = at(want[2], (want[1] + want[3]) / 2), at(want[2] + 30, (want[1] + want[3]) / 2)
    QTest.mousePress(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, grab)
    QTest.mouseMove(c, to)
    QTest.mouseRelease(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, to)
    assert c.roi.roi[:2] == want[:2] and c.roi.roi[3] == want[3] and abs(c.roi.roi[2] - want[2] - 30) <= 1
    # a press inside it, off the handles, is the placement gestures' (no ROI drag)
    QTest.mousePress(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, at(want[0] + 20, want[1] + 10))
    assert c.roi.part is None
    QTest.mouseRelease(c, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, at(want[0] + 20, want[1] + 10))

    kept = c.roi.roi
    panel.roi_button.click()                                            # off: the whole picture again
    assert np.array_equal(c.rgb8, to_rgb8(a, channel="A"))
    assert viewer_roi() == (False, kept)
    panel.roi_button.click()
    again = ViewerPanel(PlacementController(Document()))                # a new session: remembered
    qtbot.addWidget(again)
    assert again.roi_button.isChecked() and again.canvas.roi.roi == kept and not again.canvas.roi.armed


@pytest.mark.gui
def test_a_large_frame_is_converted_at_the_size_it_is_shown_and_again_when_zoomed(panel):
    """A 4K-class frame in a fitted view: the picture is the frame reduced in linear light,
    then encoded (app.viewer.ViewerPanel._reduced_for_display), laid out over the full size;
    at 1:1 it is the whole frame's picture again, and the readouts read the frame itself."""
    import cv2
    from app.viewer import DISPLAY_COPY_MIN_PIXELS

    c = panel.canvas
    h, w = 1600, 2600
    assert h * w > DISPLAY_COPY_MIN_PIXELS
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    a = np.stack([x / w, y / h, 0.25 + 0.0 * x], axis=-1).astype(np.float32)     # smooth ramps
    panel.set_value(("n", "big"), a)
    assert c.image_size() == (w, h) and c.layout == (w, h)
    th, tw = c.rgb8.shape[:2]
    assert (tw, th) == c.shown_size((w, h)) and tw * 3 <= w * 2
    want = to_rgb8(cv2.resize(a, (tw, th), interpolation=cv2.INTER_AREA))
    assert np.abs(c.rgb8.astype(int) - want.astype(int)).max() <= 2
    assert np.array_equal(c.array, a)                          # readouts read the frame
    c.one_to_one()                                             # shown at full size: converted whole
    assert c.layout is None and c.rgb8.shape[:2] == (h, w)
    assert np.array_equal(c.rgb8, to_rgb8(a))
    c.fit()
    panel.refresh(keep_channels=True)
    assert c.layout == (w, h) and c.rgb8.shape[1] == c.shown_size((w, h))[0]


@pytest.mark.gui
def test_a_drag_s_1080p_composites_are_shown_reduced_and_redone_only_around_the_object(panel, monkeypatch):
    """Blended 1080p composites of one photo, the object moving, in a fitted view: each picture
    is the whole frame reduced in linear light and encoded (app.display_reduce), drawn as it is
    (no scaling in the paint); the frames after the first reduce only a rectangle of it."""
    import app.display_reduce as module
    from app.display_reduce import reduce_rect
    from renderer.fast_blend import blend_frame
    from test_frame_buffers import effect_layers

    c = panel.canvas
    rng = np.random.default_rng(5)
    h, w = 1080, 1920
    photo = rng.random((h, w, 3), dtype=np.float32)
    rects = []
    real = module.reduce_rect
    monkeypatch.setattr(module, "reduce_rect", lambda a, tw, th, rect=None: rects.append(rect) or real(a, tw, th, rect))
    for k in range(4):
        y0, x0 = 300 + 20 * k, 600 + 45 * k
        frame = blend_frame(photo, *effect_layers(rng, h, w, (y0, y0 + 200, x0, x0 + 260)))
        rects.clear()
        panel.set_value(("blend", "composite"), frame)
        tw, th = c.shown_size((w, h))
        assert c.layout == (w, h) and c.rgb8.shape == (th, tw, 3) and tw < 0.9 * w
        assert np.array_equal(c.rgb8, to_rgb8(reduce_rect(frame, tw, th)))
        assert (rects[0] is None) == (k == 0), rects
        c.repaint()
        assert c._scaled_rgb is c.rgb8                     # shown at its own size: no scaling

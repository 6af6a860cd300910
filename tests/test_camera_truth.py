"""The camera benchmark's ground truth (:mod:`renderer.camera_truth`): line
support under the true camera, and crops as sharp as their panorama allows."""
from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.camera import PhotoCamera
from renderer.camera_scenes import render_scene
from renderer.camera_truth import LINE_RICH_MIN, native_crop_size, sharp_crop, true_line_support
from renderer.panorama import crop_perspective
from renderer.vanishing import detect_segments


@pytest.fixture(scope="module")
def room():
    cam = PhotoCamera(55.0, 1600.0, 25.0, 6.0)
    return cam, render_scene("indoor", cam, 320, 240, seed=1, yaw_deg=20.0)


@pytest.mark.parametrize("detector", ["lsd", "fld"])
def test_a_tiled_room_is_line_rich_under_its_true_camera(room, detector):
    cam, img = room
    support = true_line_support(detect_segments(img, detector=detector), cam, (320, 240))
    assert support["line_rich"]
    assert support["vertical"] >= 2 * LINE_RICH_MIN and support["horizontal"] >= 2 * LINE_RICH_MIN
    # the scene is turned by yaw 20 degrees: its walls run at azimuths -20 and 70 (mod 180)
    assert min(abs((support["azimuth_deg"] - a + 90.0) % 180.0 - 90.0) for a in (160.0, 70.0)) < 1.0


def test_a_wrong_camera_explains_few_lines(room):
    cam, img = room
    seg = detect_segments(img, detector="lsd")
    wrong = PhotoCamera(55.0, 1600.0, 25.0, -6.0)        # the roll's sign flipped
    assert true_line_support(seg, wrong, (320, 240))["vertical"] < 3
    assert not true_line_support(seg, wrong, (320, 240))["line_rich"]


def test_no_segments_is_not_line_rich():
    s = true_line_support(np.zeros((0, 4)), PhotoCamera(50.0, 1500.0, 20.0, 0.0), (320, 240))
    assert s["vertical"] == 0 and s["horizontal"] == 0 and not s["line_rich"]


def test_native_crop_size_matches_the_source_density():
    # 60 degrees of a 4096-wide panorama: 2 tan(30) * 4096 / 2 pi = 753 px high -> clamped to 640 x 480
    assert native_crop_size(60.0, 4096) == (640, 480)
    # 75 degrees of a 1024-wide one: 2 tan(37.5) * 1024 / 2 pi = 250.1 px high, 4:3
    w, h = native_crop_size(75.0, 1024)
    assert abs(h - 2 * math.tan(math.radians(37.5)) * 1024 / (2 * math.pi)) < 1.0 and abs(w - 4 * h / 3) < 1.0
    # narrow views of a soft panorama stay at the target's smallest photos
    assert native_crop_size(35.0, 512) == (256, 192)


def test_sharp_crop_filters_a_fine_panorama_instead_of_aliasing():
    """One-pixel stripes of 0 and 1: a crop far coarser than the stripes is their mean, 0.5."""
    h = 1024
    stripes = np.zeros((h, 2 * h, 3), np.float32)
    stripes[:, 1::2] = 1.0
    cam = PhotoCamera(60.0, 1500.0, 10.0, 0.0)
    img = sharp_crop(stripes, cam, 30.0, (128, 96))
    assert abs(float(img.mean()) - 0.5) < 0.02 and float(img.std()) < 0.05
    naive = crop_perspective(stripes, yaw_deg=30.0, pitch_deg=10.0, fov_y_deg=60.0, width=128, height=96)
    assert float(naive.std()) > 0.1           # what point sampling gives: aliasing


def test_sharp_crop_is_the_plain_crop_when_the_panorama_is_not_finer():
    rng = np.random.default_rng(0)
    pano = rng.uniform(0, 1, (64, 128, 3)).astype(np.float32)
    cam = PhotoCamera(50.0, 1500.0, 20.0, 5.0)
    np.testing.assert_array_equal(
        sharp_crop(pano, cam, 40.0, (64, 48)),
        crop_perspective(pano, yaw_deg=40.0, pitch_deg=20.0, fov_y_deg=50.0, width=64, height=48, roll_deg=5.0))

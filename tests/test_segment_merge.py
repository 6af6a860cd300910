"""renderer/segment_merge.py: FLD's segment merge, compiled.

Checked against OpenCV itself: the Fast Line Detector's own merged output
(``do_merge=True``) for the same image, on the demo photo and on rendered
rooms and streets of renderer.camera_scenes; and the merge's rule on
hand-made segments.
"""
import numpy as np
import pytest

import cv2

from renderer.camera import PhotoCamera
from renderer.camera_scenes import render_scene
from renderer.image_io import read_image, to_srgb8
from renderer.segment_merge import merge_segments
from renderer.vanishing import FLD_DISTANCE
from resources import RESOURCES_DIR

FLD = dict(length_threshold=10, distance_threshold=FLD_DISTANCE, canny_th1=20.0, canny_th2=50.0,
           canny_aperture_size=3)


def _gray(rgb: np.ndarray) -> np.ndarray:
    img = np.clip(rgb[..., :3], 0.0, None)
    img = img / max(float(np.percentile(img, 99.0)), 1e-9)
    return cv2.cvtColor(to_srgb8(img.astype(np.float32)), cv2.COLOR_RGB2GRAY)


def _photos():
    yield "demo", read_image(RESOURCES_DIR / "demo" / "photo.png").rgb
    for kind, seed in (("indoor", 3), ("outdoor", 5)):
        camera = PhotoCamera(fov_y_deg=55.0, height_mm=1500.0, pitch_deg=12.0, roll_deg=4.0)
        yield kind, render_scene(kind, camera, 640, 480, seed=seed)


@pytest.mark.parametrize("name, rgb", list(_photos()), ids=lambda v: v if isinstance(v, str) else "")
def test_the_merge_is_the_detectors_own(name, rgb):
    gray = _gray(rgb)
    want = cv2.ximgproc.createFastLineDetector(**FLD, do_merge=True).detect(gray).reshape(-1, 4)
    raw = cv2.ximgproc.createFastLineDetector(**FLD, do_merge=False).detect(gray).reshape(-1, 4)
    got = merge_segments(raw, gray, FLD_DISTANCE)
    assert len(raw) > len(want) > 20                  # something was merged, and much was found
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-3)


def test_collinear_neighbours_merge_and_crossing_ones_do_not():
    gray = np.zeros((100, 200), np.uint8)
    gray[:50] = 200                                   # bright above the row-50 edge
    along = np.array([[20.0, 50.0, 80.0, 50.2], [90.0, 50.3, 150.0, 50.4]], np.float32)
    one = merge_segments(along, gray, FLD_DISTANCE)
    assert one.shape == (1, 4)
    assert min(one[0, 0], one[0, 2]) == pytest.approx(20.0, abs=0.2)
    assert max(one[0, 0], one[0, 2]) == pytest.approx(150.0, abs=0.2)
    crossing = np.array([[20.0, 50.0, 80.0, 50.0], [100.0, 20.0, 100.0, 80.0]], np.float32)
    np.testing.assert_array_equal(merge_segments(crossing, gray, FLD_DISTANCE), crossing)
    far = np.array([[20.0, 50.0, 40.0, 50.0], [120.0, 50.0, 140.0, 50.0]], np.float32)   # 80 px gap
    assert len(merge_segments(far, gray, FLD_DISTANCE)) == 2
    assert merge_segments(np.zeros((0, 4), np.float32), gray, FLD_DISTANCE).shape == (0, 4)

"""The camera estimate (issue #16 item 1): EXIF field of view, vanishing-point
geometry, sign conventions, null answers, and ``neucomp camera``."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from renderer.camera import PhotoCamera
from renderer.camera_estimate import estimate_camera
from renderer.camera_scenes import render_scene
from renderer.exif_camera import FULL_FRAME_DIAGONAL_MM, read_exif_fov
from renderer.image_io import write_image
from renderer.vanishing import fit_camera, segment_residuals, world_to_camera


def _segments_of(camera: PhotoCamera, w: int, h: int, seed: int = 0) -> np.ndarray:
    """Segments of 3D lines along world X, Y and Z, projected by the camera itself."""
    rng = np.random.default_rng(seed)
    eye = camera.position()
    segs = []
    for axis in range(3):
        for _ in range(40):
            ray = camera.pixel_rays(np.array([rng.uniform(0, w), rng.uniform(0, h)]), w, h)
            p = eye + rng.uniform(1500, 6000) * ray
            q = p.copy()
            q[axis] += rng.choice([-1.0, 1.0]) * rng.uniform(200, 600)
            px, depth = camera.world_to_pixel(np.stack([p, q]), w, h)
            if np.all(depth > 0) and np.all(np.isfinite(px)):
                segs.append(px.reshape(4))
    seg = np.array(segs)
    inside = np.all((seg[:, [0, 2]] > 0) & (seg[:, [0, 2]] < w) & (seg[:, [1, 3]] > 0) & (seg[:, [1, 3]] < h), axis=1)
    return seg[inside & (np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 20)]


def test_world_to_camera_is_the_photo_cameras_rotation():
    for pitch, roll in ((20.0, 0.0), (35.0, 7.0), (5.0, -9.0)):
        cam = PhotoCamera(50.0, 1500.0, pitch, roll)
        np.testing.assert_allclose(world_to_camera(math.radians(pitch), math.radians(roll)),
                                   cam.pose()[:3, :3].T, atol=1e-12)


def test_segment_residuals_zero_through_the_point_and_at_infinity():
    seg = np.array([[0.0, 0.0, 10.0, 10.0], [5.0, 0.0, 5.0, 3.0]])
    r = segment_residuals(seg, np.array([[20.0, 20.0, 1.0], [0.0, 1.0, 0.0]]))
    assert r[0, 0] < 1e-12 and r[1, 1] < 1e-12
    assert r[0, 1] == pytest.approx(math.sin(math.radians(45.0)), rel=1e-9)


@pytest.mark.parametrize("fov,pitch,roll", [(55.0, 20.0, 0.0), (40.0, 8.0, 6.0), (70.0, 40.0, -9.0)])
def test_exact_segments_give_the_camera_back(fov, pitch, roll):
    w, h = 800, 600
    cam = PhotoCamera(fov, 1600.0, pitch, roll)
    fit = fit_camera(_segments_of(cam, w, h), (w, h))
    assert fit is not None
    assert math.degrees(fit.pitch) == pytest.approx(pitch, abs=0.05)
    assert math.degrees(fit.roll) == pytest.approx(roll, abs=0.05)
    assert math.degrees(fit.fov_y) == pytest.approx(fov, abs=0.1)
    assert fit.horizon_row == pytest.approx(cam.horizon_row(w, h), abs=0.5)


def test_known_focal_is_kept():
    w, h = 640, 480
    cam = PhotoCamera(60.0, 1600.0, 25.0, 3.0)
    f = cam.intrinsics(w, h)[0]
    fit = fit_camera(_segments_of(cam, w, h, seed=3), (w, h), focal=f)
    assert fit.focal == f and fit.focal_fixed
    assert math.degrees(fit.pitch) == pytest.approx(25.0, abs=0.05)


@pytest.mark.parametrize("kind,roll", [("indoor", 6.0), pytest.param("outdoor", -7.0, marks=pytest.mark.slow)])
def test_render_with_known_roll_is_recovered_in_the_issues_sign(kind, roll):
    """PhotoCamera roll +r turns the horizon counter-clockwise; the estimate's roll is -r."""
    w, h = 320, 240
    cam = PhotoCamera(55.0, 1600.0, 18.0, roll)
    est = estimate_camera(render_scene(kind, cam, w, h, seed=1, yaw_deg=20.0))
    assert est.source == "lines"
    assert est.roll_deg == pytest.approx(-roll, abs=1.0)
    assert est.photo_camera_roll() == pytest.approx(roll, abs=1.0)
    assert est.pitch_deg == pytest.approx(18.0, abs=1.0)
    assert est.fov_y_deg == pytest.approx(55.0, abs=3.0)
    assert est.horizon_y == pytest.approx(cam.horizon_row(w, h), abs=0.02 * h)
    # the horizon's right end is lower (larger row) when the issue's roll is positive
    (x0, y0), (x1, y1) = cam.horizon_line(w, h)
    assert math.copysign(1.0, y1 - y0) == math.copysign(1.0, est.roll_deg)


def _jpeg_with_exif(path, size, *, f35=None, focal=None, res=None, orientation=None):
    img = Image.fromarray(np.full((size[1], size[0], 3), 128, np.uint8))
    exif = Image.Exif()
    if orientation:
        exif[0x0112] = orientation
    sub = {}
    if f35:
        sub[0xA405] = f35
    if focal:
        sub[0x920A] = focal
    if res:
        sub[0xA20E], sub[0xA20F], sub[0xA210] = res[0], res[1], 3    # pixels per centimetre
        sub[0xA002], sub[0xA003] = size
    exif[0x8769] = sub
    img.save(path, exif=exif.tobytes())
    return path


def test_exif_35mm_equivalent(tmp_path):
    p = _jpeg_with_exif(tmp_path / "a.jpg", (600, 400), f35=28)
    r = read_exif_fov(p)
    want = 2 * math.degrees(math.atan(0.5 * FULL_FRAME_DIAGONAL_MM * 400 / math.hypot(600, 400) / 28))
    assert r.route == "35mm" and r.fov_y_deg == pytest.approx(want, rel=1e-9)
    # a 3:2 frame at 28 mm equivalent: 24 mm high, the textbook 46.4 degrees
    assert r.fov_y_deg == pytest.approx(46.4, abs=0.1)


def test_exif_orientation_swaps_height(tmp_path):
    p = _jpeg_with_exif(tmp_path / "b.jpg", (600, 400), f35=28, orientation=6)
    r = read_exif_fov(p)
    assert r.orientation == 6
    want = 2 * math.degrees(math.atan(0.5 * FULL_FRAME_DIAGONAL_MM * 600 / math.hypot(600, 400) / 28))
    assert r.fov_y_deg == pytest.approx(want, rel=1e-9)


def test_exif_focal_plane_resolution(tmp_path):
    # 4000 px over a 2.4 cm high sensor side: 1666.67 px/cm; focal 24 mm: 2*atan(12/24)
    p = _jpeg_with_exif(tmp_path / "c.jpg", (600, 400), focal=24.0, res=(600 / 3.6, 400 / 2.4))
    r = read_exif_fov(p)
    assert r.route == "focal_plane"
    assert r.fov_y_deg == pytest.approx(2 * math.degrees(math.atan(12.0 / 24.0)), rel=1e-6)


def test_no_exif_is_a_reason(tmp_path):
    p = tmp_path / "d.png"
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(p)
    r = read_exif_fov(p)
    assert r.fov_y_deg is None and "no EXIF" in r.reason
    r = read_exif_fov(_jpeg_with_exif(tmp_path / "e.jpg", (60, 40), focal=24.0))
    assert r.fov_y_deg is None and "35 mm" in r.reason


def test_exif_fov_is_used_and_lines_give_the_rest(tmp_path):
    w, h = 320, 240
    cam = PhotoCamera(50.0, 1600.0, 15.0, 4.0)
    from renderer.exif_camera import ExifFov
    est = estimate_camera(render_scene("indoor", cam, w, h, seed=2), ExifFov(50.0, route="35mm"))
    assert est.source == "exif+lines"
    assert est.sources["fov_y_deg"] == "exif" and est.fov_y_deg == 50.0
    assert est.pitch_deg == pytest.approx(15.0, abs=1.0)


@pytest.mark.parametrize("what", ["noise", "sky", "flat"])
def test_no_lines_answers_none(what):
    rng = np.random.default_rng(0)
    h, w = 240, 320
    if what == "noise":
        img = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    elif what == "sky":
        rows = np.linspace(0.2, 0.9, h, dtype=np.float32)[:, None, None]
        img = np.broadcast_to(rows * np.array([0.5, 0.7, 1.0], np.float32), (h, w, 3)).copy()
        img += rng.normal(0, 0.01, img.shape).astype(np.float32)
    else:
        img = np.full((h, w, 3), 0.4, np.float32)
    est = estimate_camera(np.clip(img, 0, None))
    assert est.source == "none" and est.confidence == 0.0
    assert all(getattr(est, k) is None for k in ("fov_y_deg", "pitch_deg", "roll_deg", "horizon_y"))
    assert set(est.reasons) == {"fov_y_deg", "pitch_deg", "roll_deg", "horizon_y"}


def test_cli_json_one_object_per_photo_in_order(tmp_path, capsys):
    from app.cli import main
    a = tmp_path / "room.png"
    write_image(a, render_scene("indoor", PhotoCamera(55.0, 1600.0, 20.0, 0.0), 240, 180, seed=1))
    b = tmp_path / "grey.png"
    Image.fromarray(np.full((100, 120, 3), 90, np.uint8)).save(b)
    assert main(["camera", "--json", str(a), str(b)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    objs = [json.loads(line) for line in lines]
    assert [o["photo"] for o in objs] == [str(a), str(b)]
    for o in objs:
        for key in ("fov_y_deg", "pitch_deg", "roll_deg", "horizon_y", "source", "confidence", "reason"):
            assert key in o
        assert 0.0 <= o["confidence"] <= 1.0
    assert objs[0]["source"] == "lines" and abs(objs[0]["pitch_deg"] - 20.0) < 1.5
    assert objs[1]["source"] == "none" and objs[1]["pitch_deg"] is None and objs[1]["reason"]["pitch_deg"]


def test_cli_bad_file_is_one_line_naming_it(tmp_path, capsys):
    from app.cli import main
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not a jpeg at all")
    good = tmp_path / "grey.png"
    Image.fromarray(np.full((50, 60, 3), 90, np.uint8)).save(good)
    code = main(["camera", "--json", str(bad), str(good), str(tmp_path / "missing.png")])
    out = capsys.readouterr()
    assert code == 2
    err = out.err.strip().splitlines()
    assert len(err) == 2 and "broken.jpg" in err[0] and "missing.png" in err[1]
    assert "Traceback" not in out.err
    assert json.loads(out.out.strip())["photo"] == str(good)


def test_random_segments_give_a_finite_answer_or_none():
    rng = np.random.default_rng(5)
    for seed in range(6):
        seg = rng.uniform(0, 320, (30, 4)) * np.array([1.0, 0.75, 1.0, 0.75])
        fit = fit_camera(seg, (320, 240), seed=seed)
        if fit is not None:
            assert all(math.isfinite(v) for v in (fit.pitch, fit.roll, fit.fov_y, fit.focal))

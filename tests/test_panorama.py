"""Perspective crops of equirect panoramas, the crop's lighting and the demo."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from renderer.image_io import read_image
from renderer.panorama import crop_lighting, crop_perspective, photo_frame_rotation
from resources import RESOURCES_DIR

DEMO_DIR = RESOURCES_DIR / "demo"


def direction_panorama(h: int, w: int) -> np.ndarray:
    """Panorama whose pixels hold their own direction, written from the convention."""
    u = (np.arange(w) + 0.5) / w
    e = (0.5 - (np.arange(h) + 0.5) / h) * np.pi
    phi = (0.5 - u) * 2.0 * np.pi
    e, phi = np.meshgrid(e, phi, indexing="ij")
    return np.stack([np.cos(phi) * np.cos(e), np.sin(phi) * np.cos(e), np.sin(e)], -1).astype(np.float32)


def pinhole_rays(yaw, pitch, roll, fov, width, height):
    """Camera rays from Euler angles (an independent formulation of the camera).

    The camera starts looking along +X with +Z up and right = −Y; it is rolled
    about its viewing axis (positive: clockwise as the photographer sees it,
    i.e. +roll about the forward axis +X), pitched down (+pitch about +Y) and
    turned to azimuth yaw (about +Z).
    """
    rot = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_matrix()
    t = np.tan(np.radians(fov) / 2)
    xs = ((np.arange(width) + 0.5) / width * 2 - 1) * t * width / height
    ys = (1 - (np.arange(height) + 0.5) / height * 2) * t
    ys, xs = np.meshgrid(ys, xs, indexing="ij")
    base = np.stack([np.ones_like(xs), -xs, ys], -1)
    base /= np.linalg.norm(base, axis=-1, keepdims=True)
    return base @ rot.T


@pytest.mark.parametrize("yaw,pitch", [(0.0, 0.0), (37.3, 12.9), (-141.0, -25.5), (180.0, 40.0), (95.0, 70.0)])
def test_centre_pixel_samples_view_direction(yaw, pitch):
    rng = np.random.default_rng(1)
    pano = rng.random((64, 128, 3), dtype=np.float32)
    crop = crop_perspective(pano, yaw_deg=yaw, pitch_deg=pitch, fov_y_deg=50, width=7, height=5)
    # Direct lookup: azimuth yaw, elevation −pitch, pixel coordinates by hand.
    col = (0.5 - yaw / 360.0) * 128 - 0.5
    row = (0.5 + pitch / 180.0) * 64 - 0.5
    padded = np.concatenate([pano, pano[:, :1]], axis=1)  # wrap the seam explicitly
    want = [map_coordinates(padded[..., k], [[row], [col % 128]], order=1)[0] for k in range(3)]
    np.testing.assert_allclose(crop[2, 3], want, atol=1e-5)


def test_integer_pixel_centre_is_exact():
    pano = np.zeros((32, 64, 1), np.float32)
    pano[10, 20, 0] = 1.0
    yaw = (0.5 - 20.5 / 64) * 360.0
    pitch = -(0.5 - 10.5 / 32) * 180.0
    crop = crop_perspective(pano, yaw_deg=yaw, pitch_deg=pitch, fov_y_deg=10, width=3, height=3)
    assert crop.shape == (3, 3, 1) and crop.dtype == np.float32
    assert crop[1, 1, 0] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("yaw,pitch,roll,fov", [(0, 0, 0, 60), (75, 20, 0, 55), (-120, 15, 12, 50),
                                                (180, -10, -30, 70), (33, 35, 90, 40)])
def test_crop_of_direction_panorama_matches_pinhole_rays(yaw, pitch, roll, fov):
    pano = direction_panorama(256, 512)
    w, h = 48, 27
    crop = crop_perspective(pano, yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll, fov_y_deg=fov, width=w, height=h)
    got = crop / np.linalg.norm(crop, axis=-1, keepdims=True)
    want = pinhole_rays(yaw, pitch, roll, fov, w, h)
    angle = np.degrees(np.arccos(np.clip((got * want).sum(-1), -1, 1)))
    # Bilinear interpolation of a 0.7°-pixel direction field: far below a pixel.
    assert angle.max() < 0.05


def test_positive_roll_turns_the_horizon_counter_clockwise():
    """As renderer.camera: positive roll turns the camera clockwise, so a point
    on the horizon right of the centre moves up in the image."""
    pano = np.zeros((180, 360, 1), np.float32)
    pano[89:91, 190:195] = 1.0  # horizon, 10-15° right of +X (azimuth < 0)
    flat = crop_perspective(pano, yaw_deg=0, pitch_deg=0, fov_y_deg=40, width=81, height=81)
    rolled = crop_perspective(pano, yaw_deg=0, pitch_deg=0, roll_deg=20, fov_y_deg=40, width=81, height=81)
    row_of = lambda img: np.average(np.arange(81), weights=img[..., 0].sum(1))
    col_of = lambda img: np.average(np.arange(81), weights=img[..., 0].sum(0))
    assert col_of(flat) > 40.5
    assert row_of(rolled) < row_of(flat) - 1


@pytest.mark.parametrize("yaw", [0.0, 75.0, -143.0, 180.0])
def test_photo_frame_rotation_sends_view_to_plus_y(yaw):
    R = photo_frame_rotation(yaw)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    a = np.radians(yaw)
    np.testing.assert_allclose(R @ [np.cos(a), np.sin(a), 0.0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 0, 1.0], [0, 0, 1], atol=1e-12)
    # With pitch θ the view maps to SPEC's camera direction: from (0, −h/tanθ, h) to the origin.
    th, hgt = np.radians(20.0), 1600.0
    spec_dir = np.array([0.0, hgt / np.tan(th), -hgt])
    spec_dir /= np.linalg.norm(spec_dir)
    view = np.array([np.cos(a) * np.cos(th), np.sin(a) * np.cos(th), -np.sin(th)])
    np.testing.assert_allclose(R @ view, spec_dir, atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 62.0, -120.0])
def test_crop_lighting_bright_spot_at_view_azimuth_points_to_plus_y(yaw):
    h, w = 64, 128
    dirs = direction_panorama(h, w).astype(np.float64)
    a, e = np.radians(yaw), np.radians(25.0)
    spot = np.array([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)])
    lum = 0.1 + 50.0 * np.exp((dirs @ spot - 1.0) / 0.01)
    pano = np.repeat(lum[..., None], 3, axis=-1).astype(np.float32)
    c, info = crop_lighting(pano, yaw)
    assert c.shape == (9,)
    assert c[1] > 0 and abs(c[1]) > abs(c[2]) and abs(c[1]) > abs(c[3])
    assert abs(c[3]) < 0.02 * c[1]  # no sideways (x) component
    assert 0.0 <= info.strength <= 1.0


def test_crop_lighting_of_uniform_panorama_is_constant_radiance():
    # L = 0.7 everywhere: c0 = 0.7 ∫ Y0 dω = 0.7 · 0.282095 · 4π, all others 0, no window.
    pano = np.full((64, 128, 3), 0.7, np.float32)
    c, info = crop_lighting(pano, 40.0)
    np.testing.assert_allclose(c[0], 0.7 * 0.282095 * 4 * np.pi, rtol=1e-4)
    np.testing.assert_allclose(c[1:], 0.0, atol=1e-3)
    assert info.strength == 0.0


def _demo_record():
    path = DEMO_DIR / "demo.json"
    if not path.is_file():
        pytest.fail(f"{path} is missing: run python tools/build_demo.py")
    return json.loads(path.read_text())


def _source_or_skip(record):
    src = Path(record["source"])
    if not src.is_file():
        pytest.skip(f"{src} not installed (Debian package blender-data); cannot re-derive the demo")
    return read_image(src).rgb * np.float32(record["exposure"])


def test_demo_lighting_matches_source_panorama():
    record = _demo_record()
    pano = _source_or_skip(record)
    c, info = crop_lighting(pano, record["crop"]["yaw_deg"])
    np.testing.assert_allclose(record["lighting"]["coefficients"], c, rtol=1e-7, atol=1e-9 * abs(c[0]))
    assert record["lighting"]["window"]["strength"] == pytest.approx(info.strength, abs=1e-9)
    # The windowed lighting is the unwindowed one scaled per band.
    raw = np.asarray(record["lighting"]["unwindowed"])
    band = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
    f = np.asarray(record["lighting"]["window"]["factors"])[band]
    np.testing.assert_allclose(record["lighting"]["coefficients"], raw * f, rtol=1e-8, atol=1e-9 * abs(c[0]))


def test_demo_photo_is_the_crop_of_the_source():
    record = _demo_record()
    cam, crop = record["camera"], record["crop"]
    png = cv2.imread(str(DEMO_DIR / record["photo"]), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == (crop["height"], crop["width"], 3)
    assert (DEMO_DIR / record["photo"]).stat().st_size < 2_000_000
    pano = _source_or_skip(record)
    lin = crop_perspective(pano, yaw_deg=crop["yaw_deg"], pitch_deg=cam["pitch_deg"], fov_y_deg=cam["fov_y_deg"],
                           width=crop["width"], height=crop["height"], roll_deg=cam["roll_deg"])
    # Independent sRGB encoding (IEC 61966-2-1), 8-bit.
    x = np.clip(lin.astype(np.float64), 0, 1)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    want = np.round(srgb * 255)[..., ::-1]
    assert np.abs(png.astype(float) - want).max() <= 1


def test_demo_camera_puts_horizon_in_upper_third():
    cam = _demo_record()["camera"]
    # Horizon: elevation 0, i.e. pitch above the optical axis.
    frac = np.tan(np.radians(cam["pitch_deg"])) / np.tan(np.radians(cam["fov_y_deg"]) / 2)
    row_from_top = 0.5 - frac / 2
    assert 0.0 < row_from_top < 1 / 3


def test_load_demo():
    from renderer.demo import load_demo

    demo = load_demo()
    assert demo["photo"].is_file()
    if demo["photo_linear"] is not None:  # the linear copy is the same picture before 8-bit encoding
        lin = read_image(demo["photo_linear"]).rgb
        png = read_image(demo["photo"]).rgb
        ok = lin.max(-1) < 0.9  # not clipped in the PNG
        assert np.abs(np.clip(lin, 0, 1) - png)[ok].max() < 0.01
    assert set(demo["camera"]) == {"fov_y_deg", "height_mm", "pitch_deg", "roll_deg"}
    assert demo["lighting"].shape == (9,) and demo["lighting"][0] > 0
    assert demo["camera"]["height_mm"] > 1000  # millimetres, not metres


@pytest.mark.parametrize("yaw,pitch,roll", [(75.0, 20.0, 0.0), (-30.0, 28.44, 7.0)])
def test_crop_rays_in_photo_frame_match_photo_camera(yaw, pitch, roll):
    """The crop, seen in the photo's world frame, is the picture renderer.camera's
    PhotoCamera takes: same ray through every pixel."""
    from renderer.camera import PhotoCamera

    w, h, fov = 64, 36, 55.0
    crop = crop_perspective(direction_panorama(256, 512), yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll,
                            fov_y_deg=fov, width=w, height=h)
    got = crop @ photo_frame_rotation(yaw).T
    got /= np.linalg.norm(got, axis=-1, keepdims=True)
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    cam = PhotoCamera(fov_y_deg=fov, height_mm=1600.0, pitch_deg=pitch, roll_deg=roll)
    want = cam.pixel_rays(np.stack([cols, rows], -1), w, h)
    angle = np.degrees(np.arccos(np.clip((got * want).sum(-1), -1, 1)))
    assert angle.max() < 0.05

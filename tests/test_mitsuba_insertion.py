"""Whole insertions against Mitsuba 3 path tracing (tools/mitsuba_insertion.py,
tools/mitsuba_scene.py): the frames the environments are given to Mitsuba in,
the region geometry, and one small diffuse-floor insertion under the smooth
SH sky, with thresholds on what holds today and a check that they can fail."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from renderer.sh import equirect_directions, sh_basis

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("mitsuba")


def _tool(name: str):
    if name in sys.modules:
        return sys.modules[name]
    path = ROOT / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ins():
    return _tool("mitsuba_insertion")


@pytest.fixture(scope="module")
def ms():
    return _tool("mitsuba_scene")


# ------------------------------------------------------------------ frames ----

def test_panorama_frame_in_mitsuba(ms):
    """A panorama in the project's equirect convention, turned by the photo-frame
    rotation of a crop, lights the world from the directions it should."""
    from renderer.panorama import direction_to_equirect, photo_frame_rotation, sample_equirect
    h, w = 64, 128
    dirs = equirect_directions(h, w)
    lobes = ((1.0, 0.0, 0.3), (0.0, 0.8, 0.6), (-0.5, -0.5, 0.2))   # three smooth bumps, panorama frame
    rad = 0.2 + sum((k + 1) * np.maximum(dirs @ (np.array(a) / np.linalg.norm(a)), 0) ** 4
                    for k, a in enumerate(lobes))
    pano = np.stack([rad, 0.5 * rad, 0.25 * rad + 0.1], -1).astype(np.float32)
    rot = photo_frame_rotation(30.0)
    world = np.array([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0.3, -0.7, 0.4],
                      *[rot @ (np.array(a) / np.linalg.norm(a)) for a in lobes]])
    got = ms.emitter_radiance(ms.panorama_envmap_dict(pano, rot), world)
    col, row = direction_to_equirect((world / np.linalg.norm(world, axis=1, keepdims=True)) @ rot, h, w)
    want = sample_equirect(pano, col, row)
    np.testing.assert_allclose(got, want, rtol=0.03, atol=0.01)
    # A wrong turn (the panorama frame taken as the world frame) is caught.
    wrong = ms.emitter_radiance(ms.panorama_envmap_dict(pano), world)
    assert np.abs(wrong - want).max() > 0.3


def test_sh_sky_as_a_panorama_matches_the_envmap_of_the_object_check(ins, ms):
    """The insertion tool gives Mitsuba the SH sky as a panorama in our convention;
    the object check (tools/mitsuba_object_check.py) as a map in Mitsuba's layout.
    Both send the same radiance, and the panorama projects back onto the sky's SH."""
    env = ins.sh_environment()
    c = ms.sky_lighting("sky")
    np.testing.assert_allclose(env.coefficients, c, atol=2e-3 * c[0])
    dirs = np.array([[0.45, -0.35, 0.82], [0, 0, 1], [1, 0, 0.1], [0, 1, 0.2], [-0.6, 0.5, 0.3], [0, -1, 0.05]])
    want = sh_basis(dirs / np.linalg.norm(dirs, axis=1, keepdims=True)) @ c
    via_pano = ms.emitter_radiance(env.emitter(), dirs).mean(1)
    via_map = ms.envmap_radiance(c, dirs)
    np.testing.assert_allclose(via_pano, want, rtol=0.01)
    np.testing.assert_allclose(via_map, want, rtol=0.01)


def test_real_panorama_environment(ins, ms):
    """A library panorama: its dominant light is turned to the chosen world azimuth,
    its floor irradiance / π is 1, its coefficients are those the crop helpers give,
    and Mitsuba's emitter is brightest where the panorama's sun lands in the world."""
    from datagen.light_library import library_entries
    from renderer.errors import InputError
    from renderer.panorama import crop_lighting_unwindowed
    try:
        names = {e.name for e in library_entries() if e.real}
    except InputError as exc:
        pytest.skip(f"the lighting library cache is absent: {exc}")
    name = ins.DEFAULT_PANORAMAS[0]
    if name not in names:
        pytest.skip(f"{name} is not in the lighting library cache")
    env = ins.panorama_environment(name)
    d = env.dominant_direction()
    assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(ins.PANORAMA_LIGHT_AZIMUTH_DEG, abs=0.1)
    assert ins.floor_irradiance(env.panorama) == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(env.coefficients, crop_lighting_unwindowed(env.panorama, env.yaw_deg), rtol=1e-9)
    lum = ins.luminance(env.panorama)
    j, k = np.unravel_index(np.argmax(lum), lum.shape)
    sun = env.rotation @ equirect_directions(*lum.shape)[j, k]
    away = env.rotation @ -equirect_directions(*lum.shape)[j, k]
    bright, dark = ms.emitter_radiance(env.emitter(), np.stack([sun, away])) @ ins.RGB_TO_LUMA
    assert bright > 0.3 * lum.max() and bright > 100 * dark


# ----------------------------------------------------------------- regions ----

def test_footprint_distance(ins):
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * 100
    pts = np.array([[0.0, 0.0], [99.0, -50.0], [150.0, 0.0], [0.0, -130.0], [130.0, 140.0]])
    np.testing.assert_allclose(ins.footprint_distance(pts, square), [0, 0, 50, 30, 50], atol=1e-9)
    np.testing.assert_allclose(ins.footprint_distance(pts, square[::-1]), [0, 0, 50, 30, 50], atol=1e-9)


def test_zoom_box_keeps_the_aspect_ratio(ins):
    m = np.zeros((90, 120), bool)
    m[40:50, 60:64] = True
    x0, y0, x1, y1 = ins.zoom_box(m, margin=0.0)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(120 / 90, abs=0.1)
    assert x0 <= 60 and x1 >= 64 and y0 <= 40 and y1 >= 50
    assert ins.zoom_box(np.zeros((9, 12), bool)) is None


# ---------------------------------------------------------------- insertion ----

@pytest.fixture(scope="module")
def diffuse_sphere(ins, tmp_path_factory):
    """The sphere on the Lambertian floor under the SH sky, raw graph, 128 x 96, 32 spp."""
    spec = ins.SceneSpec("sphere", "diffuse", "sh", *ins.OBJECTS["sphere"])
    out = tmp_path_factory.mktemp("mitsuba-insertion")
    return ins.run_scene(spec, ins.sh_environment(), size=(128, 96), spp=32, max_depth=6, out_dir=out,
                         variants=("raw",), return_images=True)


@pytest.mark.gl
def test_diffuse_floor_insertion_against_path_tracing(diffuse_sphere):
    r = diffuse_sphere
    assert r["mask_iou"] > 0.95                            # same object, same size, same place (measured 0.98)
    assert r["regions"]["object"] > 300 and r["regions"]["ring"] > 1000 and r["regions"]["far"] > 2000
    raw = r["raw"]
    # The object's mean luminance within ±10 % (measured 0.99-1.00).
    assert abs(raw["object"]["ratio"] - 1) < 0.10, raw["object"]
    # Far from the object the composite is nearly the photo (the sphere still hides a
    # little of the sky there: measured 0.3 % of the luminance), and so is the path tracing
    # (measured 0.65 %: its noise where paths meet the sphere).
    assert raw["far"]["l1_photo"] < 0.005 * raw["far"]["reference"], raw["far"]
    assert raw["far"]["l1_rel"] < 0.01, raw["far"]
    # The raw shadow removes the light the path tracing's object removes, ±20 % (measured 1.0).
    assert abs(raw["ring"]["removed_ratio"] - 1) < 0.20, raw["ring"]
    assert r["targets"] == {}                              # targets are judged only with both graphs
    assert Path(r["sheet"]).stat().st_size > 10_000


@pytest.mark.gl
def test_the_comparison_catches_a_lighting_error(ins, diffuse_sphere, tmp_path):
    """The same scene with the lighting 30 % too bright fails the object target."""
    from renderer.image_io import write_image
    r = diffuse_sphere
    photo = tmp_path / "photo.exr"
    write_image(photo, r["images"]["photo"])
    spec = ins.SceneSpec("sphere", "diffuse", "sh", *ins.OBJECTS["sphere"])
    bright = ins.run_graph("raw.json", photo, spec, 1.3 * ins.sh_environment().coefficients)
    f = ins.region_figures(r["images"]["photo"], r["images"]["reference"], bright["composite"], r["masks"]["object"])
    assert abs(f["ratio"] - 1) > 0.2, f


@pytest.mark.gl
def test_table_and_targets(ins, diffuse_sphere):
    r = dict(diffuse_sphere)
    for v in ins.GRAPHS:
        r.setdefault(v, r["raw"])
    spec = ins.SceneSpec("sphere", "diffuse", "sh", *ins.OBJECTS["sphere"])
    r["targets"] = ins.judge(spec, r)
    assert set(r["targets"]["raw"]) == {"object", "floor"}
    assert r["targets"]["raw"]["object"] is True
    text = ins.table([r])
    assert text.count("\n") == 1 + len(ins.GRAPHS) and "sh-diffuse-sphere" in text
    assert ins.summary([r])["raw"]["object"] == {"ok": 1, "fail": 0, "n/a": 0}

"""The raw composite (paper Table 2, "raw" rows) of the bundled demo, written as
pictures to out/test-renders/ for people to look at, with sanity checks that
can fail: the composite changes the photo only around the object, the
shadow falls away from the demo's sun (behind the camera on the right), the
object is opaque at its centre, nothing is NaN.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import renderer  # noqa: F401  (EGL before pyrender)
from renderer import demo, realtime
from renderer.camera import PhotoCamera
from renderer.image_io import read_image, write_image
from renderer.objects import load_object
from renderer.placement import Placement
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gl]

OUT = Path(__file__).resolve().parents[1] / "out" / "test-renders"


def _false_colour(layer: np.ndarray) -> np.ndarray:
    """Signed single- or multi-channel layer (h, w, C) -> RGB: red positive, blue negative."""
    v = layer.mean(axis=-1) if layer.ndim == 3 else layer
    peak = float(np.abs(v).max()) or 1.0
    rgb = np.zeros(v.shape + (3,), np.float32)
    rgb[..., 0] = np.clip(v / peak, 0, 1)
    rgb[..., 2] = np.clip(-v / peak, 0, 1)
    return rgb


def _tile(image: np.ndarray, label: str, size=(426, 240)) -> np.ndarray:
    """Linear image -> labelled 8-bit sRGB tile (as a float in [0, 1], sRGB)."""
    img = np.asarray(image, np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    img = cv2.resize(np.ascontiguousarray(img), size, interpolation=cv2.INTER_AREA)
    srgb = np.where(img <= 0.0031308, 12.92 * img, 1.055 * np.clip(img, 0, None) ** (1 / 2.4) - 0.055)
    srgb = np.clip(srgb, 0, 1)
    cv2.putText(srgb, label, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (1.0, 1.0, 0.2), 1, cv2.LINE_AA)
    return srgb


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = demo.load_demo()
    photo = read_image(d["photo_linear"] or d["photo"]).rgb
    cam = PhotoCamera(**d["camera"])
    mesh = load_object(RESOURCES_DIR / "objects" / "teapot.ply")
    obj = realtime.prepare_object(mesh, cache_dir=tmp_path_factory.mktemp("prt"))
    h, w = photo.shape[:2]
    with realtime.LayerRenderer() as r:
        layers = r.render(obj, Placement(), cam, d["lighting"], w, h)
    comp = realtime.raw_composite(photo, layers)
    return {"photo": photo, "camera": cam, "obj": obj, "layers": layers, "composite": comp, "demo": d}


def test_writes_pictures(scene):
    OUT.mkdir(parents=True, exist_ok=True)
    L, photo, comp = scene["layers"], scene["photo"], scene["composite"]
    w, h = L.width, L.height
    up = lambda a: realtime.upsample(a, w, h)
    pictures = {
        "raw_composite": comp,
        "colour": L.colour * L.alpha,
        "alpha": L.alpha,
        "raw_shadow": up(L.raw_shadow),
        "rspec": up(L.rspec) * 4.0,
        "rglossy": up(L.rglossy) * 4.0,
        "sspecB": up(L.sspecB) * 4.0,
        "sglossyB": up(L.sglossyB) * 4.0,
        "refl_spec_input_false": up(_false_colour(L.refl_spec_input)),
        "refl_glossy_input_false": up(_false_colour(L.refl_glossy_input)),
        "shadow_inputs_false": up(_false_colour(L.shadow_inputs)),
    }
    for name, img in pictures.items():
        write_image(OUT / f"{name}.png", np.ascontiguousarray(img, np.float32))
    sheet_items = [("photo", photo), ("raw composite", comp), ("colour x alpha", pictures["colour"]),
                   ("alpha", L.alpha), ("raw shadow", pictures["raw_shadow"]),
                   ("Rspec x4", pictures["rspec"]), ("Rglossy x4", pictures["rglossy"]),
                   ("SspecB x4", pictures["sspecB"]), ("SglossyB x4", pictures["sglossyB"]),
                   ("Rspec - SspecB (signed)", pictures["refl_spec_input_false"]),
                   ("Rglossy - SglossyB (signed)", pictures["refl_glossy_input_false"]),
                   ("shadow inputs (signed mean)", pictures["shadow_inputs_false"])]
    tiles = [_tile(img, label) for label, img in sheet_items]
    rows = [np.concatenate(tiles[i:i + 3], axis=1) for i in range(0, len(tiles), 3)]
    sheet = np.concatenate(rows, axis=0)
    # The tiles are already sRGB: undo the encoding write_image will apply.
    linear = np.where(sheet <= 0.04045, sheet / 12.92, ((sheet + 0.055) / 1.055) ** 2.4)
    write_image(OUT / "contact_sheet.png", linear.astype(np.float32))
    # Side by side, 4x enlarged: the photo and the composite around the object.
    pts = _project(scene["camera"], scene["obj"].box_corners, w, h)
    cx, cy = pts.mean(axis=0).astype(int)
    x0, y0 = max(0, cx - 80), max(0, cy - 45)
    crop = [cv2.resize(np.ascontiguousarray(img[y0:y0 + 90, x0:x0 + 160]), (640, 360),
                       interpolation=cv2.INTER_NEAREST) for img in (photo, comp)]
    write_image(OUT / "crop_photo_vs_composite.png", np.concatenate(crop, axis=1))
    for name in list(pictures) + ["contact_sheet", "crop_photo_vs_composite"]:
        assert (OUT / f"{name}.png").stat().st_size > 1000


def test_no_nan(scene):
    L = scene["layers"]
    for name, arr in L.combined().items():
        assert np.all(np.isfinite(arr)), name
    assert np.all(np.isfinite(scene["composite"]))


def _project(cam, points, w, h):
    pix, _ = cam.world_to_pixel(np.asarray(points, float), w, h)
    return pix


def test_composite_changes_only_near_the_object(scene):
    L, photo, comp, cam, obj = (scene[k] for k in ("layers", "photo", "composite", "camera", "obj"))
    w, h = L.width, L.height
    diff = np.abs(comp - photo).max(axis=-1)
    changed = diff > 1e-6
    assert changed.sum() > 2000                       # the object, its shadow and reflection
    # Allowed: the projection of the floor square holding the shadow field,
    # the object's and its mirror image's bounding boxes, plus the bilinear
    # reach of the network grid (one network pixel ~ 6 px) and margin.
    field = obj.prt.shadow
    gy, gx = field.shape
    lo = field.origin_xy - 2 * field.cell_mm
    hi = field.origin_xy + field.cell_mm * (np.array([gx, gy]) + 1)
    square = [[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]
    box = obj.box_corners
    pts = np.concatenate([_project(cam, square, w, h), _project(cam, box, w, h),
                          _project(cam, box * [1, 1, -1], w, h)])
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - 14
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 14
    allowed = np.zeros_like(changed)
    allowed[max(0, y0):y1, max(0, x0):x1] = True
    assert not np.any(changed & ~allowed)
    # ... and that region is a small part of the photo.
    assert allowed.mean() < 0.25


def _patch(img, cam, centre_xy, w, h, half=2):
    col, row = _project(cam, [[centre_xy[0], centre_xy[1], 0.0]], w, h)[0]
    c, r = int(col), int(row)
    return img[r - half:r + half, c - half:c + half]


def test_shadow_falls_away_from_the_sun(scene):
    """The demo's sun is behind the camera (-y) on the right (+x), high up: the
    lighting's linear band points to (+x, -y, +z), so the shadow falls forward
    (+y) and to the left (-x).  Seen from this camera (20 degrees down) the
    teapot (200 x 124 mm, 98 mm tall) hides the floor behind it, so compare
    the floor just beyond its left end with the floor just beyond its right
    end: the left must be darkened clearly, and much more than the right."""
    L, photo, comp, cam = (scene[k] for k in ("layers", "photo", "composite", "camera"))
    c = scene["demo"]["lighting"]
    assert c[3] > 0 and c[1] < 0 and c[2] > 0       # the premise about the demo's light
    w, h = L.width, L.height
    dark = {}
    for side, xy in (("left", (-125.0, 0.0)), ("right", (125.0, 0.0))):
        assert _patch(L.alpha, cam, xy, w, h).max() == 0.0      # floor, not the teapot
        dark[side] = 1 - _patch(comp, cam, xy, w, h).mean() / _patch(photo, cam, xy, w, h).mean()
    assert dark["left"] > 0.05
    assert dark["left"] > 3 * max(dark["right"], 0.0)


def test_object_is_opaque_at_its_centre(scene):
    L, cam, obj = scene["layers"], scene["camera"], scene["obj"]
    centre = 0.5 * (obj.box_corners.min(axis=0) + obj.box_corners.max(axis=0))
    col, row = _project(cam, [centre], L.width, L.height)[0]
    assert L.alpha[int(row), int(col), 0] == 1.0
    # The composite there is the object's colour, not the photo.
    np.testing.assert_allclose(scene["composite"][int(row), int(col)], L.colour[int(row), int(col)],
                               rtol=1e-6)

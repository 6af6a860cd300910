"""The dataset's path tracer agrees with the real-time PRT renderer on the same scene.

Same object (a star shape of Eq. 17, Lambertian, uniform albedo), camera and
lighting.  The path tracer runs with the real-time renderer's light
transport as far as it goes: no specular lobe (f0 = 0); two scattering
events (the reference floor's reflection is one, so the object is lit
directly in the reflections; in C one interreflection is included, which
PRT leaves out).  Stated tolerances (SPEC-level agreement, not bit
equality: the real-time renderer interpolates per-vertex transfer and
anti-aliases with a 2 x 2 grid, the tracer estimates per pixel with 64
jittered paths):

- A: IoU of the A > 0.5 masks ≥ 0.95, mean |ΔA| over the image < 0.01;
- C: after a 3 x 3 box filter, median relative difference < 8 % on interior
  object pixels, mean ratio within 5 %;
- S_diff (Eq. 11): mean absolute difference < 0.02 on floor pixels;
- R_spec silhouette (pixels whose mirror ray hits the object, SspecB / (0.5 Y_0)
  in the dataset): IoU ≥ 0.95;
- glossy layers (an image-space approximation by design in the real-time
  renderer): totals of R_glossy and S_glossy∘B within 30 %; their measured
  differences are printed.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyrender")

from datagen.lighting import SceneLighting
from datagen.scene import CameraSpec, Floor, Scene, SurfaceMaterial, make_object
from datagen.tracer import PathTracer, RenderSettings
from renderer.camera import PhotoCamera
from renderer.placement import Placement
from renderer.prt import vertex_normals
from renderer.star_shape import star_shape_mesh

pytestmark = [pytest.mark.gl]

W = 96
LIGHT = np.array([1.0, 0.25, 0.5, 0.15, 0.05, 0.05, 0.1, 0.05, 0.02]) / 0.282095
ALBEDO = (0.7, 0.5, 0.3)
OFFSET = np.array([30.0, -20.0, 0.0])


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    from renderer import realtime
    from renderer.objects import Mesh

    v, f = star_shape_mesh(np.random.default_rng(2), subdivisions=3, size_mm=650.0)
    v = v - np.array([0.0, 0.0, v[:, 2].min()])
    mesh = Mesh(v, f, np.tile(ALBEDO, (len(v), 1)), name="star")
    obj = realtime.prepare_object(mesh, cache_dir=tmp_path_factory.mktemp("prt"), vertex_samples=256,
                                  floor_samples=1024, grid_size=64)
    cam = PhotoCamera(fov_y_deg=47.0, height_mm=650.0, pitch_deg=28.0)
    try:
        renderer = realtime.LayerRenderer()
    except Exception as exc:  # noqa: BLE001  (no EGL here: any failure to make a context)
        pytest.skip(f"real-time renderer unavailable: {exc}")
    with renderer as r:
        # bounce_albedo=0: the FG pass's placeholder floor sends no light back to the object.
        rt = r.render(obj, Placement(x_mm=OFFSET[0], y_mm=OFFSET[1]), cam, LIGHT, W, W, short_side=W,
                      per_basis=True, bounce_albedo=0.0)
    placed = make_object(v, f, SurfaceMaterial(0.5, f0=0.0, albedo=ALBEDO), bake=False)
    placed.vertices = (mesh.vertices + OFFSET).astype(np.float32)   # exactly where the placement puts it
    placed.normals = vertex_normals(placed.vertices, placed.faces)
    scene = Scene([placed], 0, Floor(SurfaceMaterial(0.5)), CameraSpec(tuple(cam.position()), cam.fov_y_deg),
                  SceneLighting(LIGHT, LIGHT, {}, [], 1.0))
    pt = PathTracer(scene, RenderSettings(W, W, 64, max_bounces=2), seed=1).render(passes=("FG",))
    return rt, pt


def relit(a):
    return np.tensordot(LIGHT.astype(np.float32), a, axes=(0, 0))


def iou(a, b):
    return float((a & b).sum()) / float((a | b).sum())


def box3(a):
    import cv2
    return cv2.blur(a.astype(np.float32), (3, 3), borderType=cv2.BORDER_REPLICATE)


def test_alpha_agrees(both):
    rt, pt = both
    a_rt, a_pt = rt.alpha[..., 0], pt["A"][..., 0]
    assert iou(a_rt > 0.5, a_pt > 0.5) >= 0.95
    assert np.abs(a_rt - a_pt).mean() < 0.01


def test_colour_agrees(both):
    import cv2
    rt, pt = both
    a_rt, a_pt = rt.alpha[..., 0], pt["A"][..., 0]
    inside = cv2.erode(((a_rt > 0.999) & (a_pt > 0.999)).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert inside.sum() > 100
    c_rt = np.stack([box3(rt.colour[..., k]) for k in range(3)], -1)[inside].mean(-1)
    c_pt = np.stack([box3(relit(pt["C"])[..., k]) for k in range(3)], -1)[inside].mean(-1)
    rel = np.abs(c_pt - c_rt) / np.maximum(c_rt, 1e-3)
    assert np.median(rel) < 0.08
    assert abs(c_pt.mean() / c_rt.mean() - 1.0) < 0.05


def test_diffuse_shadow_agrees(both):
    rt, pt = both
    floor = (rt.alpha[..., 0] < 1e-3) & (pt["A"][..., 0] < 1e-3)
    s_pt = relit(pt["Sdiffn"])[..., 0] / relit(pt["Sdiffd"])[..., 0]
    s_rt = rt.raw_shadow[..., 0]
    assert s_rt[floor].max() > 0.5                      # there is a shadow to compare
    assert np.abs(s_pt - s_rt)[floor].mean() < 0.02


def test_mirror_silhouette_and_glossy_totals(both):
    rt, pt = both
    mirror_pt = pt["SspecB"][0][..., 0] / (0.5 * 0.282095)     # fraction of mirror rays hitting the object
    mirror_rt = rt.mirror_coverage[..., 0]
    assert (mirror_rt > 0.5).sum() > 100
    assert iou(mirror_rt > 0.5, mirror_pt > 0.5) >= 0.95
    totals = {"Rglossy": (rt.rglossy.sum(), relit(pt["Rglossy"]).sum()),
              "SglossyB": (rt.sglossyB.sum(), relit(pt["SglossyB"]).sum()),
              "Rspec": (rt.rspec.sum(), relit(pt["Rspec"]).sum())}
    for name, (a, b) in totals.items():
        print(f"{name}: real-time total {a:.3f}, path-traced {b:.3f} ({100 * (b / a - 1):+.1f} %)")
        assert abs(b / a - 1.0) < 0.3, name

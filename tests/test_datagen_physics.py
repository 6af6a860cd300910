"""Physics checks of the dataset path tracer against independent values."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from datagen.brdf import material_brdf, sample_material
from datagen.lighting import SceneLighting
from datagen.scene import CameraSpec, Floor, Scene, SurfaceMaterial, make_object
from datagen.tracer import PathTracer, RenderSettings
from renderer.sh import FLOOR_DENOMINATOR, sh_basis
from renderer.star_shape import star_shape_mesh

CAMERA = CameraSpec((0.0, -1200.0, 650.0), 47.0)
CONST = np.array([1.0 / 0.282095] + [0.0] * 8)          # L(ω) = 1 everywhere
# A non-negative, clearly directional lighting (checked in test_lighting_is_non_negative).
LIT = np.array([1.0, 0.25, 0.5, 0.15, 0.05, 0.05, 0.1, 0.05, 0.02]) / 0.282095


def lighting(c) -> SceneLighting:
    c = np.asarray(c, dtype=np.float64)
    return SceneLighting(c, c, {}, [], 1.0)


def far_dummy():
    """A tiny object far outside the view (a scene needs a foreground)."""
    m = trimesh.creation.icosphere(1, radius=5.0)
    return make_object(m.vertices, m.faces, SurfaceMaterial(0.5), position=(50000.0, 50000.0))


def sphere(radius=150.0, position=(0.0, 0.0), material=None):
    m = trimesh.creation.icosphere(4, radius=radius)
    return make_object(m.vertices, m.faces, material or SurfaceMaterial(0.3, albedo=(0.6, 0.4, 0.2)),
                       position=position)


def test_lighting_is_non_negative():
    grid = np.random.default_rng(0).normal(size=(20000, 3))
    grid /= np.linalg.norm(grid, axis=1, keepdims=True)
    assert (sh_basis(grid) @ LIT).min() > 0


def test_white_furnace_lambertian_floor():
    """A Lambertian floor (albedo ρ, no specular lobe) under constant radiance L renders B = ρ L."""
    rho = 0.37
    floor = Floor(SurfaceMaterial(alpha=0.3, f0=0.0, albedo=(rho, rho, rho)))
    scene = Scene([far_dummy()], 0, floor, CAMERA, lighting(2.0 * CONST))
    b = PathTracer(scene, RenderSettings(16, 16, 8)).render(passes=("BG",))["B"]
    np.testing.assert_allclose(b, rho * 2.0, rtol=1e-5)


def test_lambertian_floor_under_sh_lighting_matches_floor_denominator():
    """Unoccluded Lambertian floor: B = ρ Σ c_i d_i (d = the analytic floor denominator), within MC noise."""
    rho = 0.45
    floor = Floor(SurfaceMaterial(alpha=0.3, f0=0.0, albedo=(rho, rho, rho)))
    scene = Scene([far_dummy()], 0, floor, CAMERA, lighting(LIT))
    b = PathTracer(scene, RenderSettings(24, 24, 32), seed=3).render(passes=("BG",))["B"]
    expected = rho * float(FLOOR_DENOMINATOR @ LIT)
    assert abs(b.mean() - expected) < 0.01 * expected
    # per pixel: 32 samples; the per-sample spread of ρ L(ω) is below 60 % of the mean here
    assert np.abs(b - expected).max() < 0.5 * expected


@pytest.mark.parametrize("alpha", [0.02, 0.2, 0.6, 1.0])
def test_material_directional_albedo_never_exceeds_one(alpha):
    """Sampled weights (f cos/pdf) have mean ≤ 1 for every view angle (energy is never gained),
    and agree with brute-force quadrature of the BRDF × cosine."""
    rng = np.random.default_rng(1)
    n = 40000
    for f0 in (0.04, 1.0):
        for cos_o in (0.05, 0.3, 0.7, 1.0):
            wo = np.tile(np.array([np.sqrt(1 - cos_o ** 2), 0.0, cos_o], np.float32), (n, 1))
            albedo = np.ones((n, 3), np.float32)
            _, w = sample_material(wo, albedo, np.full(n, alpha, np.float32), np.full(n, f0, np.float32),
                                   rng.random((n, 3), dtype=np.float32))
            est = float(w[:, 0].mean())
            sigma = float(w[:, 0].std()) / np.sqrt(n)
            assert est <= 1.0 + 4 * sigma + 1e-6
            # Quadrature in (cosθ, φ) of f(wi, wo) cosθ over the hemisphere.
            if alpha >= 0.2:
                m = 300
                ct = (np.arange(m) + 0.5) / m
                ph = (np.arange(2 * m) + 0.5) / (2 * m) * 2 * np.pi
                c, p = np.meshgrid(ct, ph, indexing="ij")
                s = np.sqrt(1 - c ** 2)
                wi = np.stack([s * np.cos(p), s * np.sin(p), c], -1).reshape(-1, 3)
                f = material_brdf(wi, np.broadcast_to(wo[0].astype(np.float64), wi.shape), np.ones(3), alpha, f0)
                quad = float((f[:, 0] * wi[:, 2]).sum() * (1.0 / m) * (2 * np.pi / (2 * m)))
                assert abs(est - quad) < 5 * sigma + 0.01


def test_white_sphere_furnace_has_no_gain():
    """A white sphere (albedo 1) under constant light L = 1, no floor: no pixel brighter than 1
    at any roughness; Lambertian only (f0 = 0) stays exactly 1."""
    for alpha, f0 in ((0.02, 1.0), (0.5, 0.04), (1.0, 1.0), (0.5, 0.0)):
        obj = sphere(material=SurfaceMaterial(alpha, f0=f0, albedo=(1.0, 1.0, 1.0)))
        scene = Scene([obj], 0, None, CAMERA, lighting(CONST))
        img = PathTracer(scene, RenderSettings(20, 20, 8, max_bounces=4)).render(passes=("ALL",))["I"]
        assert img.max() <= 1.0 + 1e-5
        if f0 == 0.0:
            np.testing.assert_allclose(img, 1.0, atol=1e-5)
        else:
            assert img.mean() > 0.9  # most of the light comes back


def _scene_with_objects(bg=True):
    rng = np.random.default_rng(4)
    v, f = star_shape_mesh(rng, subdivisions=3, size_mm=380.0)
    fg = make_object(v, f, SurfaceMaterial(0.3, albedo=(0.7, 0.3, 0.2)), position=(-60.0, -120.0))
    objs = [fg]
    if bg:
        v2, f2 = star_shape_mesh(rng, subdivisions=3, size_mm=300.0)
        objs.append(make_object(v2, f2, SurfaceMaterial(0.6, albedo=(0.2, 0.5, 0.6)), position=(260.0, 250.0)))
    floor = Floor(SurfaceMaterial(alpha=0.15, albedo=(0.45, 0.45, 0.45)))
    return Scene(objs, 0, floor, CAMERA, lighting(LIT))


def test_per_basis_layers_are_linear_in_the_lighting():
    """Σ c_i layer^i equals the FG pass rendered directly under c with the same random numbers."""
    scene = _scene_with_objects()
    settings = RenderSettings(24, 24, 8)
    basis = PathTracer(scene, settings, seed=7).render(passes=("FG",), basis=True)
    direct = PathTracer(scene, settings, seed=7).render(passes=("FG",), basis=False)
    c = np.asarray(scene.lighting.sh, np.float32)
    for name in ("C", "Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd"):
        combined = np.tensordot(c, basis[name], axes=(0, 0))
        scale = max(float(np.abs(direct[name]).max()), 1e-3)
        np.testing.assert_allclose(combined, direct[name], atol=1e-5 * scale * 10, err_msg=name)
    assert float(np.abs(direct["Rspec"]).max()) > 0  # the check is not vacuous
    np.testing.assert_array_equal(basis["A"], direct["A"])


def test_eq2_consistency_on_floor_pixels():
    """I ≈ B(1 − S) + R on floor pixels (paper Eq. 2): exact in expectation when only the
    foreground changes the floor's light; with a background object, small residuals remain
    (light the background object sends to the floor is not in S)."""
    for bg, tol in ((False, 1e-4), (True, 0.005)):
        scene = _scene_with_objects(bg)
        out = PathTracer(scene, RenderSettings(32, 32, 32), seed=2).render(passes=("BG", "FG", "ALL"))
        floor = (out["A"][..., 0] == 0)
        # floor pixels of the ALL pass: not covered by the background object either
        if bg:
            only_bg = PathTracer(Scene(scene.objects[1:], 0, scene.floor, CAMERA, scene.lighting),
                                 RenderSettings(32, 32, 4)).render(passes=("FG",))["A"][..., 0]
            floor &= only_bg == 0
        assert out["S"][floor].max() > 0.3 and out["R"][floor].max() > 0.005  # shadow and reflection exist
        resid = out["I"] - (out["B"] * (1.0 - out["S"]) + out["R"])
        assert float(np.abs(resid[floor]).mean()) < tol * float(out["I"][floor].mean()) + 1e-7


def test_diffuse_denominator_estimates_the_analytic_integral():
    """Sdiff,d^i averaged over the image ≈ d_i = ∫ Y_i cos/π (SPEC section 1)."""
    scene = _scene_with_objects(bg=False)
    out = PathTracer(scene, RenderSettings(24, 24, 16), seed=5).render(passes=("FG",))
    per_pixel = out["Sdiffd"][..., 0].reshape(9, -1)   # pixels are independent estimates
    mean = per_pixel.mean(axis=1)
    sigma = per_pixel.std(axis=1) / np.sqrt(per_pixel.shape[1])
    assert np.all(np.abs(mean - FLOOR_DENOMINATOR) < 4 * sigma + 1e-6)
    # the numerator is the blocked part: 0 ≤ Σc·Sn ≤ Σc·Sd on every pixel
    c = np.asarray(scene.lighting.sh, np.float32)
    num = np.tensordot(c, out["Sdiffn"], axes=(0, 0))
    den = np.tensordot(c, out["Sdiffd"], axes=(0, 0))
    assert num.min() >= -1e-6 and (num <= den + 1e-5).all() and num.max() > 0.2 * den.max()


def test_alpha_matches_the_analytic_sphere_projection():
    """A of a sphere equals its coverage computed by analytic ray–sphere tests on dense sub-pixel rays."""
    r, centre_xy = 200.0, (30.0, 40.0)
    obj = sphere(r, centre_xy)
    scene = Scene([obj], 0, Floor(SurfaceMaterial(0.5)), CAMERA, lighting(CONST))
    res = 24
    a = PathTracer(scene, RenderSettings(res, res, 64), seed=1).render(passes=("FG",))["A"][..., 0]
    # Independent coverage: 16x16 sub-pixel grid per pixel, analytic intersection.
    pose = CAMERA.pose()
    f = 0.5 * res / np.tan(np.radians(CAMERA.fov_y_deg) / 2)
    k = 16
    sub = (np.arange(k) + 0.5) / k
    rows, cols = np.meshgrid(np.arange(res), np.arange(res), indexing="ij")
    sy, sx = np.meshgrid(sub, sub, indexing="ij")
    py = (rows[..., None, None] + sy).reshape(res, res, -1)
    px = (cols[..., None, None] + sx).reshape(res, res, -1)
    d = np.stack([(px - res / 2) / f, -(py - res / 2) / f, -np.ones_like(px)], -1) @ pose[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    centre = np.array([centre_xy[0], centre_xy[1], r])
    oc = pose[:3, 3] - centre
    b = np.einsum("...k,k->...", d, oc)
    disc = b * b - (oc @ oc - r * r)
    cover = (disc > 0).mean(axis=-1)
    assert np.abs(a - cover).mean() < 0.01
    assert np.abs(a - cover).max() < 0.2   # the icosphere's facets and 64 jittered samples
    assert ((a > 0.5) == (cover > 0.5)).mean() > 0.99

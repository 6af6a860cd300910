"""Floor bounce of the PRT colour layer (renderer.prt.floor_bounce_transfer,
renderer.prt_cache, renderer.realtime) against references independent of it:
the closed form of a floating sphere's bottom point over an infinite floor,
brute-force Monte Carlo ray casting (own random directions, own floor-shadow
rays, open3d's ``cast_rays`` distances instead of occlusion tests), and a
Mitsuba 3 path tracing of a bundled object on a Lambertian floor
(tools/mitsuba_object_check.py)."""
from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from renderer import prt, prt_cache
from renderer.errors import InputError
from renderer.objects import load_object
from renderer.sh import FLOOR_DENOMINATOR, SH_COUNT, sh_basis
from resources import RESOURCES_DIR

Y0 = 0.5 / math.sqrt(math.pi)
ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------- analytic ----

def _floating_sphere_bounce(r: float, centre_z: float) -> float:
    """Exact ``T^b_0`` of the bottom point of a sphere (radius r, centre height H) floating over the floor.

    The floor point at distance D from the centre sees the sphere with the
    view factor ``F = (r/D)² cosθ_c = r² H / D³`` (whole sphere above its
    horizon), so under constant lighting it sends ``Y0 (1 − F)`` per unit
    albedo and coefficient.  The bottom point (normal −z, height
    ``h = H − r``) sees the whole floor, the floor point at radius ρ with
    weight ``2 h² ρ dρ / (ρ² + h²)²``:

    ``T^b_0 = Y0 (1 − h² r² H ∫_0^∞ du / ((u + h²)² (u + H²)^{3/2}))``

    and with ``k² = H² − h²`` the integral is
    ``(3/2 H h² ln((H − k)/(H + k)) + k (3H² − 2k²)) / (H h² k⁵)``.
    """
    h = centre_z - r
    k = math.sqrt(centre_z ** 2 - h ** 2)
    integral = (1.5 * centre_z * h * h * math.log((centre_z - k) / (centre_z + k))
                + k * (3 * centre_z ** 2 - 2 * k * k)) / (centre_z * h * h * k ** 5)
    return Y0 * (1.0 - h * h * r * r * centre_z * integral)


def test_closed_form_of_the_floating_sphere_is_a_quadrature():
    from scipy.integrate import quad
    r, big_h = 20.0, 60.0
    h = big_h - r
    q = quad(lambda u: 1.0 / ((u + h * h) ** 2 * (u + big_h ** 2) ** 1.5), 0, math.inf, epsrel=1e-12, epsabs=0)[0]
    assert _floating_sphere_bounce(r, big_h) == pytest.approx(Y0 * (1 - h * h * r * r * big_h * q), rel=1e-9)


def _floating_sphere(r: float, centre_z: float):
    m = trimesh.creation.icosphere(subdivisions=3, radius=r)
    v = (m.vertices + [0, 0, centre_z]).astype(np.float32)
    # A probe point at the sphere's bottom pole (no face uses it), facing down.
    v = np.concatenate([v, [[0.0, 0.0, centre_z - r]]]).astype(np.float32)
    n = np.concatenate([m.vertices / r, [[0.0, 0.0, -1.0]]]).astype(np.float32)
    return v, np.asarray(m.faces, np.int32), n


def test_bottom_of_a_floating_sphere_matches_the_closed_form():
    """Constant lighting: the bottom point of a sphere floating 40 mm over the
    floor sees the whole floor, darkened by the sphere's own shadow."""
    r, big_h = 20.0, 60.0
    v, f, n = _floating_sphere(r, big_h)
    field = prt.shadow_field(v, f)
    bounce = prt.floor_bounce_transfer(v, f, n, field=field, samples=1024)
    assert bounce.shape == (len(v), SH_COUNT) and bounce.dtype == np.float32
    got = bounce[-1]
    want = _floating_sphere_bounce(r, big_h)
    shadow_part = Y0 - want
    assert shadow_part > 0.05 * Y0                   # the shadow matters here ...
    # ... and is right to 2 % of itself (measured 0.6 %: the inscribed
    # polyhedron's shadow is a little smaller than the sphere's).
    assert (Y0 - got[0]) / shadow_part == pytest.approx(1.0, abs=0.02)
    # Symmetric about the vertical: only the zonal coefficients (m = 0) survive.
    assert np.abs(got[[1, 3, 4, 5, 7, 8]]).max() < 2e-3
    # Without the shadow every ray lands on lit floor: T^b = d exactly.
    empty = prt.ShadowField(np.zeros((4, 4, SH_COUNT)), np.array([-1.0, -1.0]), 1.0)
    flat = prt.floor_bounce_transfer(v, f, n, field=empty, samples=64)
    np.testing.assert_allclose(flat[-1], FLOOR_DENOMINATOR, rtol=1e-5, atol=1e-7)
    # The direct transfer is unchanged by computing the bounce: the same rays.
    t = prt.vertex_transfer(v, f, n, samples=1024)
    t2, b2 = prt._vertex_transfer(prt._make_scene(v, f), v, prt._unit_normals(n, len(v)), 1024,
                                  np.random.default_rng(0), prt._epsilon(v), field)
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_array_equal(bounce, b2)


# ----------------------------------------------------------- brute force ----

def _cosine_directions(rng, normal: np.ndarray, count: int) -> np.ndarray:
    """Cosine-distributed unit directions (count, 3) about ``normal`` (Malley's method, own frame)."""
    u1, u2 = rng.random(count), rng.random(count)
    r, phi = np.sqrt(u1), 2 * math.pi * u2
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)], 1)
    a = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    t = np.cross(normal, a)
    t /= np.linalg.norm(t)
    b = np.cross(normal, t)
    return local @ np.stack([t, b, normal])


def _brute_bounce(v, f, vertex, normal, rng, rays=60000, floor_rays=32):
    """``T^b`` (9,) of one point and its standard error (9,), by plain Monte Carlo.

    Cosine-weighted rays from the point; ``cast_rays`` gives the distance to
    the mesh, a ray reaches the floor if that is longer than the distance to
    z = 0.  At each floor point N is estimated with ``floor_rays`` own
    cosine-weighted rays (an unbiased nested estimate).
    """
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)), o3d.core.Tensor(np.asarray(f, np.uint32)))
    eps = 1e-3
    d = _cosine_directions(rng, normal, rays)
    origin = vertex + eps * normal
    t_mesh = scene.cast_rays(o3d.core.Tensor(np.concatenate(
        [np.broadcast_to(origin, d.shape), d], 1).astype(np.float32)))["t_hit"].numpy()
    with np.errstate(divide="ignore"):
        t_floor = np.where(d[:, 2] < 0, vertex[2] / -d[:, 2], np.inf)
    floor = (d[:, 2] < 0) & (t_mesh > t_floor)
    p = vertex[None, :2] + t_floor[floor, None] * d[floor, :2]
    up = _cosine_directions(rng, np.array([0, 0, 1.0]), floor_rays * len(p))
    org = np.concatenate([np.repeat(p, floor_rays, 0), np.full((len(up), 1), eps)], 1)
    hit = scene.test_occlusions(o3d.core.Tensor(np.concatenate([org, up], 1).astype(np.float32))).numpy()
    n_hat = (sh_basis(up) * hit[:, None]).reshape(len(p), floor_rays, SH_COUNT).mean(1)
    contrib = np.zeros((rays, SH_COUNT))
    contrib[floor] = FLOOR_DENOMINATOR[None, :] - n_hat
    return contrib.mean(0), contrib.std(0) / math.sqrt(rays)


@pytest.mark.slow
def test_bounce_matches_brute_force_on_the_teapot():
    """Three vertices of the bundled teapot that see the floor next to the
    teapot's shadow (the belly's lower sides, facing down and out, and the
    underside of the handle): the precomputed bounce (the default path of
    the disk cache, 256 rays per vertex) within the two estimates' noise."""
    mesh = load_object(RESOURCES_DIR / "objects" / "teapot.ply")
    v, f = mesh.vertices, mesh.faces
    data = prt_cache.precompute(v, f, use_cache=False)
    n = data.normals
    rng = np.random.default_rng(5)
    low = np.nonzero((v[:, 2] > 5) & (v[:, 2] < 25) & (n[:, 2] < -0.4))[0]
    picks = [low[np.argmin(v[low, 0])], low[np.argmax(v[low, 1])], low[np.argmin(v[low, 1])]]
    assert v[picks[0], 0] < -60                      # the handle
    for i in picks:
        ref, se = _brute_bounce(v, f, v[i].astype(np.float64), n[i].astype(np.float64), rng)
        got = data.bounce[i]
        assert ref[0] > 0.05, (i, ref)
        # 4 standard errors of the reference, plus 1 % of T^b_0 for the 256-ray
        # estimate and the field's interpolation.
        np.testing.assert_allclose(got, ref, atol=0.01 * ref[0] + 4 * se.max(), err_msg=f"vertex {i}")


# ----------------------------------------------------------------- cache ----

def test_cache_keeps_the_bounce_and_rejects_a_file_without_it(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2, radius=30)
    v = (m.vertices + [0, 0, 30]).astype(np.float32)
    f = np.asarray(m.faces, np.int32)
    kw = dict(vertex_samples=32, floor_samples=64, grid_size=16, cache_dir=tmp_path)
    first = prt_cache.precompute(v, f, **kw)
    assert first.bounce.shape == (len(v), SH_COUNT) and first.bounce.dtype == np.float32
    assert first.bounce[:, 0].max() > 0.05
    second = prt_cache.precompute(v, f, **kw)
    assert second.from_cache
    np.testing.assert_array_equal(second.bounce, first.bounce)
    # A file of the previous layout (no bounce) under this key is recomputed.
    path = tmp_path / f"{first.key}.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "bounce"}
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    stats = {}
    third = prt_cache.precompute(v, f, stats=stats, **kw)
    assert not stats["cache_hit"]
    np.testing.assert_array_equal(third.bounce, first.bounce)
    assert prt.PRT_VERSION >= 3


def test_bad_bounce_inputs():
    v, f, n = _floating_sphere(20.0, 60.0)
    with pytest.raises(InputError, match="field"):
        prt.floor_bounce_transfer(v, f, n, field=np.zeros((4, 4, 9)))


# --------------------------------------------------------------- realtime ----

@pytest.mark.gl
def test_colour_layer_adds_the_bounce_linearly(tmp_path):
    """C = albedo (T + ρ T^b)·c: ρ = 0 is the direct light, and the layers
    at two albedos are linear in ρ; the mirror layers do not change."""
    from renderer import realtime
    from renderer.camera import PhotoCamera
    from renderer.placement import Placement

    obj = realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "sphere.ply"), cache_dir=tmp_path,
                                  vertex_samples=32, floor_samples=128, grid_size=24)
    cam = PhotoCamera(fov_y_deg=40.0, height_mm=350.0, pitch_deg=30.0)
    c = np.array([2.0, 0.3, 1.2, -0.2, 0.1, 0.0, 0.3, 0.1, 0.0])
    with realtime.LayerRenderer() as gl:
        layers = {rho: gl.render(obj, Placement(yaw_deg=20.0), cam, c, 160, 120, bounce_albedo=rho)
                  for rho in (0.0, 0.5, 1.0)}
        with pytest.raises(InputError, match="bounce_albedo"):
            gl.render(obj, Placement(), cam, c, 160, 120, bounce_albedo=1.5)
    inside = layers[0.0].alpha[..., 0] == 1
    assert inside.sum() > 500
    direct, half, full = (layers[r].colour[inside] for r in (0.0, 0.5, 1.0))
    np.testing.assert_allclose(half, 0.5 * (direct + full), atol=1e-5)
    assert half.mean() > 1.1 * direct.mean()
    assert layers[0.5].metadata()["bounce_albedo"] == 0.5
    for name in ("rspec", "rglossy", "sspecB"):
        np.testing.assert_array_equal(getattr(layers[0.5], name), getattr(layers[0.0], name))
    # Without a bounce array the object cannot be prepared.
    bad = dataclasses.replace(obj.prt, bounce=obj.prt.bounce[:-1])
    with pytest.raises(InputError, match="bounce"):
        realtime.PreparedObject.from_parts(obj.mesh, bad)


# ---------------------------------------------------------------- Mitsuba ----

def _check_module():
    path = ROOT / "tools" / "mitsuba_object_check.py"
    spec = importlib.util.spec_from_file_location("mitsuba_object_check", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_envmap_orientation_in_mitsuba():
    """The equirect map written for Mitsuba has our radiance in our (Z-up) directions."""
    pytest.importorskip("mitsuba")
    check = _check_module()
    c = np.array([3.0, 0.2, 0.5, 0.6, 0.0, 0.0, 0.0, 0.0, 0.0])     # brighter towards +x, +z, +y
    dirs = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
                     [0.6, -0.48, 0.64]])
    got = check.envmap_radiance(c, dirs)
    want = sh_basis(dirs) @ c
    np.testing.assert_allclose(got, want, rtol=0.01, atol=0.01 * c[0] * Y0)


@pytest.mark.gl
@pytest.mark.slow
def test_colour_matches_mitsuba_on_a_diffuse_floor(tmp_path):
    """Mean luminance of the object's pixels: our colour layer against Mitsuba's
    path tracing (max depth 3: direct light and one bounce) of the sphere and
    the teapot on a Lambertian floor of albedo 0.5 under a soft sky."""
    pytest.importorskip("mitsuba")
    check = _check_module()
    for name in ("sphere", "teapot"):
        r = check.compare(name, floors=("diffuse",), spp=64, cache_dir=tmp_path)
        row = r["floors"]["diffuse"]
        assert r["mask_iou"] > 0.97, (name, r["mask_iou"])
        assert abs(row["ours"] / row["mitsuba"] - 1) < 0.10, (name, row)
        # Before the bounce the colour was clearly too dark.
        assert row["ours_direct"] / row["mitsuba"] < 0.9, (name, row)


@pytest.mark.gl
def test_prt_render_node_floor_albedo_scales_the_bounce():
    """The PRT Render node's ``floor_albedo``: 0 removes the bounce, and the
    colour layer is linear in it (the default graph's teapot on the demo)."""
    from pathlib import Path
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    graph = load_graph(Path(RESOURCES_DIR) / "graphs" / "default.json")
    assert graph.node("render").params["floor_albedo"] == 0.5
    means = []
    for rho in (0.0, 0.25, 0.5):
        graph.set_param("render", "floor_albedo", rho)
        out = Evaluator(graph).evaluate([("render", "colour"), ("render", "alpha")])
        a = out[("render", "alpha")][..., 0] > 0.99
        means.append(float(out[("render", "colour")][a].mean()))
    assert means[2] > 1.05 * means[0]
    assert means[1] - means[0] == pytest.approx(0.5 * (means[2] - means[0]), rel=0.02)

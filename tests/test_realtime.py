"""Real-time layers (renderer/realtime.py, realtime_view.py, glossy.py).

References are independent of the module: open3d ray casting of camera rays
and of their mirror reflections for silhouettes, gl_float rendering a whole
frame with a pyrender PerspectiveCamera for the sub-rectangle path, floor
points by a ray-plane intersection written here, a second PRT precomputation
of a pre-rotated mesh, the analytic transfer of an unoccluded upward vertex,
the GGX slope CDF, and impulse responses measured numerically.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import math

import cv2
import numpy as np
import pyrender
import pytest
import trimesh

import renderer  # noqa: F401  (EGL before pyrender)
from renderer import gl_float, glossy, prt, realtime
from renderer.camera import PhotoCamera
from renderer.compositing import relight
from renderer.errors import InputError
from renderer.layer_stack import read_layer_stack, write_layer_stack
from renderer.objects import Mesh, load_object
from renderer.placement import Placement
from renderer.realtime_view import area_weights, net_size
from renderer.sh import FLOOR_DENOMINATOR, SH_COUNT
from resources import RESOURCES_DIR

W, H = 640, 360
CAM = PhotoCamera(fov_y_deg=47.0, height_mm=500.0, pitch_deg=32.0)
PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}
#: An asymmetric lighting: a key light from (+x, -y, up) over a sky.
LIGHT = np.array([2.0, -0.6, 1.5, 0.9, 0.35, -0.3, 0.4, 0.5, 0.25])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("prt")


@pytest.fixture(scope="module")
def star(cache):
    return realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "star.ply"), cache_dir=cache,
                                   **PRT_FAST)


@pytest.fixture(scope="module")
def gl():
    with realtime.LayerRenderer() as r:
        yield r


PLACED = Placement(x_mm=40.0, y_mm=-30.0, yaw_deg=35.0, scale=1.6)


def _world_mesh(obj, placement):
    return placement.object_to_world_points(obj.mesh.vertices), obj.mesh.faces


def _scene(vertices, faces):
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    return scene


def _hits(scene, origins, dirs) -> np.ndarray:
    """Distance to the first hit along each ray (inf for none)."""
    import open3d as o3d
    rays = np.concatenate([np.broadcast_to(origins, dirs.shape), dirs], axis=-1).reshape(-1, 6)
    t = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    return t.reshape(dirs.shape[:-1])


def _rays(camera, w, h, nw, nh, sub=1):
    """Camera rays through an nw x nh grid covering a w x h photo, from the pose
    and the vertical FOV (not the camera's own ray helpers): (nh, nw, 3) through
    the pixel centres, or (nh, nw, sub², 3) through a sub x sub grid of
    stratum centres per pixel."""
    pose = camera.pose()
    f = 0.5 * h / math.tan(math.radians(camera.fov_y_deg) / 2)
    offsets = (np.arange(sub) + 0.5) / sub
    u = (np.arange(nw)[:, None] + offsets[None, :]).reshape(-1) * w / nw
    v = (np.arange(nh)[:, None] + offsets[None, :]).reshape(-1) * h / nh
    uu, vv = np.meshgrid(u, v, indexing="xy")
    local = np.stack([(uu - w / 2) / f, -(vv - h / 2) / f, -np.ones_like(uu)], axis=-1)
    d = local @ pose[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    if sub > 1:
        d = d.reshape(nh, sub, nw, sub, 3).transpose(0, 2, 1, 3, 4).reshape(nh, nw, sub * sub, 3)
    return pose[:3, 3], d


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


# ------------------------------------------------------------- grids ----

def test_net_size_keeps_the_aspect_with_a_short_side_of_128():
    assert net_size(1280, 720) == (228, 128)
    assert net_size(720, 1280) == (128, 228)
    assert net_size(128, 128) == (128, 128)
    assert net_size(301, 256) == (151, 128)       # 150.5 rounds up
    assert net_size(100, 50) == (256, 128)
    with pytest.raises(InputError):
        net_size(0, 10)


def test_area_weights_average_exactly():
    wts = area_weights(3, 7)
    x = np.arange(7, dtype=float)
    # Output pixel 0 covers [0, 7/3): pixels 0, 1 and 1/3 of pixel 2; pixel 1
    # covers [7/3, 14/3): 2/3 of pixel 2, pixel 3, 2/3 of pixel 4; and so on.
    np.testing.assert_allclose(wts @ x, [(0 + 1 + 2 / 3) / (7 / 3), (2 * 2 / 3 + 3 + 4 * 2 / 3) / (7 / 3),
                                         (4 / 3 + 5 + 6) / (7 / 3)], rtol=1e-6)


# ------------------------------------------------------- silhouettes ----

@pytest.fixture(scope="module")
def placed_layers(gl, star):
    return gl.render(star, PLACED, CAM, LIGHT, W, H)


@pytest.mark.gl
def test_alpha_silhouette_matches_ray_casting(placed_layers, star):
    eye, d = _rays(CAM, W, H, W, H)
    t = _hits(_scene(*_world_mesh(star, PLACED)), eye, d)
    hit = np.isfinite(t)
    assert hit.sum() > 3000
    assert _iou(placed_layers.alpha[..., 0] > 0.5, hit) >= 0.98


def _mirror_hits(scene, eye, d):
    """Per ray: does it meet the floor before the object, and then, reflected, the object."""
    t_obj = _hits(scene, eye, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[..., 2] < 0, -eye[2] / d[..., 2], np.inf)
    floor_first = np.isfinite(t_floor) & (t_floor < t_obj)
    floor_pts = eye + np.where(floor_first, t_floor, 0.0)[..., None] * d
    refl = d * np.array([1.0, 1.0, -1.0])
    t_refl = _hits(scene, floor_pts + 1e-3 * refl, refl)
    return floor_first & np.isfinite(t_refl), np.isfinite(t_obj) & ~floor_first


@pytest.mark.gl
def test_mirror_silhouette_and_occlusion_match_reflected_rays(placed_layers, star):
    """Mirror coverage > 0.5 against the fraction > 0.5 of 4 x 4 camera rays per
    network pixel that hit the floor first and, reflected, the object."""
    L = placed_layers
    scene = _scene(*_world_mesh(star, PLACED))
    eye, d = _rays(CAM, W, H, L.net_width, L.net_height, sub=4)
    mirror_rays, object_rays = _mirror_hits(scene, eye, d)
    fraction = mirror_rays.mean(axis=-1)
    mirror = fraction > 0.5
    assert mirror.sum() > 300
    got = L.mirror_coverage[..., 0] > 0.5
    assert _iou(got, mirror) >= 0.98
    # Coverage itself (4 samples) follows the 16-ray fraction: off by at most
    # one sample where the object does not cover the pixel, 0.015 on average.
    cov = L.mirror_coverage[..., 0]
    near = (cov > 0) | (fraction > 0)
    clear = near & ~object_rays.any(axis=-1)
    assert np.abs(cov - fraction)[clear].max() <= 0.25 + 1e-6
    assert np.abs(cov - fraction)[near].mean() < 0.03
    # Where every ray of a network pixel and of its 4 neighbours sees the
    # object itself (so no sub-pixel sliver of floor is left) the mirror image
    # is hidden: no reflection at all.
    full = object_rays.all(axis=-1)
    inner = full & np.roll(full, 1, 0) & np.roll(full, -1, 0) & np.roll(full, 1, 1) & np.roll(full, -1, 1)
    assert inner.sum() > 200
    assert np.all(L.rspec[inner] == 0.0) and np.all(L.sspecB[inner] == 0.0)
    assert np.all(L.rglossy[inner] == 0.0) and np.all(L.sglossyB[inner] == 0.0)
    # ... and the mirror image reaches right up to the object: pixels just
    # below fully hidden ones show it.
    assert np.any(got & np.roll(inner, 2, 0))


@pytest.mark.gl
def test_sub_rectangle_equals_a_full_frame_render(placed_layers, star):
    """The colour and alpha of the screen-rectangle path equal a whole-frame
    render of the world-space mesh with a pyrender PerspectiveCamera."""
    v, f = _world_mesh(star, PLACED)
    c_obj = prt.object_frame_lighting(LIGHT, PLACED.yaw_deg)
    transfer = star.prt.transfer + realtime.BOUNCE_ALBEDO * star.prt.bounce     # direct light + floor bounce
    values = star.mesh.albedo * (transfer @ c_obj)[:, None]
    mesh = trimesh.Trimesh(v, f, process=False)
    cam = pyrender.PerspectiveCamera(yfov=math.radians(CAM.fov_y_deg), znear=10.0, zfar=1e5)
    if realtime.SUPERSAMPLING == "ordered":
        prem, cov = gl_float.render_vertex_data(mesh, CAM.pose(), cam, values, 2 * W, 2 * H, samples=1)
        prem = prem.reshape(H, 2, W, 2, 3).mean(axis=(1, 3))
        cov = cov.reshape(H, 2, W, 2).mean(axis=(1, 3))
    else:
        prem, cov = gl_float.render_vertex_data(mesh, CAM.pose(), cam, values, W, H, samples=4)
    L = placed_layers
    np.testing.assert_array_equal(L.alpha[..., 0], cov)
    scale = float(np.abs(values).max())
    np.testing.assert_allclose(L.colour * L.alpha, prem, atol=3e-5 * scale)


class _InlineHelper:
    """An executor that runs each job at once, on the calling thread."""

    def submit(self, fn, *args):
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:   # noqa: BLE001 - handed over as the thread pool would
            future.set_exception(exc)
        return future

    def shutdown(self, wait=True):
        pass


@pytest.mark.gl
def test_the_helper_thread_changes_no_number(gl, star, placed_layers, monkeypatch):
    """The glossy blur and the full-size colour layers run beside the GL draws;
    the same frame made on one thread is the same to the bit."""
    monkeypatch.setattr(realtime.LayerRenderer, "_helper", lambda self: _InlineHelper())
    inline = gl.render(star, PLACED, CAM, LIGHT, W, H)
    for name in ("colour", "alpha", "rspec", "sspecB", "rglossy", "sglossyB", "mirror_coverage",
                 "refl_glossy_input", "shadow_inputs"):
        np.testing.assert_array_equal(getattr(inline, name), getattr(placed_layers, name), err_msg=name)
    assert placed_layers.timings["glossy"] > 0 and "helper_wait" in placed_layers.timings


@pytest.mark.gl
def test_a_failed_frame_leaves_the_renderer_working(star, monkeypatch):
    """An error in a GL draw while the helper works on the floor shadows, and one in the
    helper's own job: each error comes through, the helper finishes, and the next frame
    renders as before."""
    def broken(*args, **kwargs):
        raise RuntimeError("the draw failed")
    with realtime.LayerRenderer() as r:
        good = r.render(star, PLACED, CAM, LIGHT, W, H)
        with monkeypatch.context() as m:      # the colour draw, after the helper got the floor shadows
            draw = r._draw
            m.setattr(r, "_draw", lambda which, *a, **k: broken() if which == "full" else draw(which, *a, **k))
            with pytest.raises(RuntimeError, match="draw failed"):
                r.render(star, PLACED, CAM, LIGHT, W, H)
        with monkeypatch.context() as m:
            m.setattr(realtime, "floor_shadow_sum", broken)
            with pytest.raises(RuntimeError, match="draw failed"):
                r.render(star, PLACED, CAM, LIGHT, W, H)
        again = r.render(star, PLACED, CAM, LIGHT, W, H)
    for name in ("colour", "rglossy", "shadow_inputs"):
        np.testing.assert_array_equal(getattr(again, name), getattr(good, name), err_msg=name)


# --------------------------------------------------------- linearity ----

LAYERS = ("colour", "rspec", "rglossy", "sspecB", "sglossyB", "sdiffn")
BASIS_OF = {"colour": "C", "rspec": "Rspec", "rglossy": "Rglossy", "sspecB": "SspecB",
            "sglossyB": "SglossyB", "sdiffn": "Sdiffn"}


@pytest.fixture(scope="module")
def basis_layers(gl, star):
    return gl.render(star, PLACED, CAM, LIGHT, W, H, per_basis=True)


def _tol(a):
    return 3e-5 * float(np.abs(a).max()) + 1e-7


@pytest.mark.gl
def test_combined_layers_are_sums_over_the_basis(placed_layers, basis_layers):
    direct, b = placed_layers, basis_layers.basis
    for name in LAYERS:
        got = relight(b[BASIS_OF[name]], LIGHT.astype(np.float32))
        want = getattr(direct, name)
        assert np.abs(want).max() > 0, name
        np.testing.assert_allclose(got, want, atol=_tol(want), err_msg=name)
    den = float(FLOOR_DENOMINATOR @ LIGHT)
    np.testing.assert_allclose(relight(b["Sdiffd"], LIGHT), den, rtol=1e-6)
    # The direct frame looks the field up in a compiled loop (renderer.shadow_kernels, float32
    # products), the per-basis one with numpy.
    want = b["Sdiffn"][..., 0].transpose(1, 2, 0) * LIGHT / den
    np.testing.assert_allclose(direct.shadow_inputs, want, atol=_tol(want))
    np.testing.assert_allclose(direct.raw_shadow, direct.sdiffn / direct.sdiffd, atol=1e-6)
    np.testing.assert_allclose(direct.refl_spec_input, direct.rspec - direct.sspecB, atol=1e-7)
    np.testing.assert_allclose(direct.refl_glossy_input, direct.rglossy - direct.sglossyB, atol=1e-7)
    assert b["C"].shape == (9, H, W, 3) and b["Rglossy"].shape == (9, 128, 228, 3)
    assert b["Sdiffn"].shape == (9, 128, 228, 1)


@pytest.mark.parametrize("i", range(SH_COUNT))
@pytest.mark.gl
def test_basis_slice_is_the_render_under_that_basis_lighting(gl, star, basis_layers, i):
    """render(Y_0 + Y_i) − render(Y_0) is slice i (Y_0 alone for i = 0): a
    lighting of one basis function gives the floor no light unless i ∈ {0, 2, 6}."""
    e = np.eye(SH_COUNT)
    both = gl.render(star, PLACED, CAM, e[0] + (e[i] if i else 0.0), W, H)
    base = gl.render(star, PLACED, CAM, e[0], W, H) if i else None
    for name in LAYERS:
        want = getattr(both, name) - (getattr(base, name) if i else 0.0)
        got = basis_layers.basis[BASIS_OF[name]][i]
        np.testing.assert_allclose(got, want, atol=2 * _tol(getattr(both, name)), err_msg=name)


# ------------------------------------------------------------ shadow ----

@pytest.mark.gl
def test_raw_shadow_equals_the_shadow_field_at_the_floor_points(placed_layers, star):
    L = placed_layers
    eye, d = _rays(CAM, W, H, L.net_width, L.net_height)
    rows, cols = np.nonzero(L.raw_shadow[..., 0] > 0.05)
    assert len(rows) > 100
    sel = np.random.default_rng(0).choice(len(rows), 60, replace=False)
    rows, cols = rows[sel], cols[sel]
    dd = d[rows, cols]
    pts = eye + (-eye[2] / dd[:, 2])[:, None] * dd
    a = math.radians(PLACED.yaw_deg)
    rel = (pts[:, :2] - [PLACED.x_mm, PLACED.y_mm]) / PLACED.scale
    obj_xy = np.stack([math.cos(a) * rel[:, 0] + math.sin(a) * rel[:, 1],
                       -math.sin(a) * rel[:, 0] + math.cos(a) * rel[:, 1]], axis=-1)
    want = star.prt.shadow.shadow(prt.object_frame_lighting(LIGHT, PLACED.yaw_deg), obj_xy)
    np.testing.assert_allclose(L.raw_shadow[rows, cols, 0], want, atol=2e-5)


@pytest.mark.gl
def test_yawed_object_matches_a_precomputed_rotated_mesh(gl, star, cache):
    """Shadow and colour of the star placed with a yaw equal those of the star
    rotated in its own frame and precomputed again (different floor grid and
    ray samples: equal within Monte Carlo noise); the opposite yaw does not."""
    yaw = 60.0
    m = star.mesh
    rot = Placement(yaw_deg=yaw).rotation()
    turned = Mesh(m.vertices @ rot.T, m.faces, m.albedo, name="turned")
    fine = dict(PRT_FAST, grid_size=96)     # the two grids differ: keep their cells small
    obj = realtime.prepare_object(m, cache_dir=cache, **fine)
    turned_obj = realtime.prepare_object(turned, cache_dir=cache, **fine)
    ref = gl.render(turned_obj, Placement(-20.0, 10.0, 0.0, 1.5), CAM, LIGHT, W, H)
    got = gl.render(obj, Placement(-20.0, 10.0, yaw, 1.5), CAM, LIGHT, W, H)
    wrong = gl.render(obj, Placement(-20.0, 10.0, -yaw, 1.5), CAM, LIGHT, W, H)
    # Floor the camera sees (the object covers none of the network pixel).
    seen = ref.to_layer_dict("net")["A"][..., 0] == 0
    s = (ref.raw_shadow[..., 0] > 0.05) & seen
    assert s.sum() > 200
    err = np.abs(got.raw_shadow - ref.raw_shadow)[s]
    assert err.mean() < 0.01 and err.max() < 0.06
    assert np.abs(wrong.raw_shadow - ref.raw_shadow)[s].mean() > 3 * err.mean()
    both = (ref.alpha[..., 0] == 1) & (got.alpha[..., 0] == 1)
    assert both.sum() > 2000
    cerr = np.abs(got.colour - ref.colour)[both].mean() / np.abs(ref.colour[both]).mean()
    assert cerr < 0.03


# ------------------------------------------------------------ colour ----

@pytest.fixture(scope="module")
def sphere(cache):
    return realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "sphere.ply"), cache_dir=cache,
                                   **PRT_FAST)


@pytest.mark.gl
def test_colour_at_the_top_of_a_sphere(gl, sphere):
    """With the smooth analytic transfer of an unshadowed Lambertian sphere,
    ``T_i(n) = A_l Y_i(n)``, the pixel showing the top vertex has that
    vertex's colour ``albedo · Σ c_i T_i``; values beyond [0, 1] survive."""
    from renderer.sh import COSINE_LOBE, SH_BAND, sh_basis
    n = sphere.prt.normals.astype(np.float64)
    analytic = (sh_basis(n) * COSINE_LOBE[SH_BAND]).astype(np.float32)
    smooth = realtime.PreparedObject.from_parts(sphere.mesh, dataclasses.replace(sphere.prt, transfer=analytic))
    v = sphere.mesh.vertices
    top = int(np.argmax(v[:, 2]))
    # The MC transfer of the unoccluded top vertex is the floor's.
    np.testing.assert_allclose(sphere.prt.transfer[top], FLOOR_DENOMINATOR, atol=0.03)
    zonal = np.array([8.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    L = gl.render(smooth, Placement(), CAM, zonal, W, H, bounce_albedo=0.0)   # the direct light alone
    (col, row), = CAM.world_to_pixel(v[top:top + 1].astype(float), W, H)[0]
    got = L.colour[int(row), int(col)]
    want = sphere.mesh.albedo[top] * (analytic[top] @ zonal)
    np.testing.assert_allclose(got, want, rtol=1e-3)
    assert got.min() > 1.0                       # over 1: float, not clamped
    # A negative lobe towards +x drives the +x side below 0.
    side = np.array([2.0, 0.0, 0.5, -4.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    L = gl.render(smooth, Placement(), CAM, side, W, H, bounce_albedo=0.0)
    inside = L.alpha[..., 0] == 1
    assert L.colour[inside].min() < -0.3
    right = int(np.argmax(v[:, 0]))
    assert sphere.mesh.albedo[right, 0] * (analytic[right] @ side) < -0.3


# ------------------------------------------------------------ glossy ----

def test_ggx_mixture_follows_the_ggx_slope_cdf():
    for r in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        ggx = r * r / (1 + r * r)
        mix = sum(w * (1 - math.exp(-r * r / (2 * s * s))) for w, s in glossy.GGX_GAUSSIAN_MIXTURE)
        assert abs(mix - ggx) < 0.025, r
    assert abs(sum(w for w, _ in glossy.GGX_GAUSSIAN_MIXTURE) - 1) < 1e-12


def _impulse_variance(out: np.ndarray, axis: int):
    prof = out.sum(axis=1 - axis)[..., 0] if axis == 1 else out.sum(axis=1)[..., 0]
    x = np.arange(prof.size)
    s = prof.sum()
    m = (prof * x).sum() / s
    return s, (prof * (x - m) ** 2).sum() / s


@pytest.mark.parametrize("axis", [0, 1])
def test_pyramid_levels_have_their_stated_variance(axis):
    n = 512
    for k in range(1, glossy.PYRAMID_LEVELS + 1):
        vs = []
        for pos in range(200, 200 + (1 << k)):       # every sub-sample phase
            img = np.zeros((1, n, 1) if axis == 1 else (n, 1, 1), np.float32)
            img[(0, pos) if axis == 1 else (pos, 0)] = 1.0
            s, v = _impulse_variance(glossy.axis_levels(img, axis, k)[k], axis)
            assert abs(s - 1) < 1e-5
            vs.append(v)
        assert abs(np.mean(vs) - glossy.LEVEL_VARIANCES[k]) < 1e-3 * glossy.LEVEL_VARIANCES[k]


@pytest.mark.parametrize("sigma", [0.7, 3.0, 9.0])
def test_variable_blur_gives_the_wanted_variance(sigma):
    n = 400
    img = np.zeros((n, 3, 1), np.float32)
    img[200, 1] = 1.0
    out = glossy.variable_blur_axis(img, np.full((n, 3), sigma), axis=0)
    s, v = _impulse_variance(out[:, 1:2], 0)
    assert abs(s - 1) < 1e-5
    assert abs(v - sigma ** 2) < 0.08 * sigma ** 2 + 0.1


@pytest.mark.parametrize("axis", [0, 1])
def test_the_compiled_variable_blur_mixes_the_pyramid_levels_of_axis_levels(axis):
    """variable_blur_axis (one compiled pass, each level sampled at the pixel) against the
    levels of axis_levels (OpenCV's filter and enlargement, whole levels) mixed per pixel:
    the same numbers to float rounding, odd sizes and σ = 0 pixels included."""
    rng = np.random.default_rng(8 + axis)
    for shape in ((37, 53, 3), (128, 228, 4), (1, 40, 1), (40, 1, 2), (9, 70, 1)):
        img = rng.random(shape, dtype=np.float32)
        sigma = rng.uniform(0.0, 45.0, shape[:2])
        sigma[rng.random(shape[:2]) < 0.3] = 0.0
        var = np.clip(sigma.astype(np.float32) ** 2, 0.0, np.float32(glossy.LEVEL_VARIANCES[-1]))
        lv = glossy.LEVEL_VARIANCES.astype(np.float32)
        k = np.searchsorted(lv[1:glossy.PYRAMID_LEVELS], var, side="right")
        f = ((var - lv[k]) / (lv[k + 1] - lv[k]))[..., None]
        levels = np.stack(glossy.axis_levels(img, axis, int(k.max()) + 1))
        rows, cols = np.indices(shape[:2])
        want = levels[k, rows, cols] + f * (levels[k + 1, rows, cols] - levels[k, rows, cols])
        got = glossy.variable_blur_axis(img, sigma, axis)
        assert got.shape == img.shape and got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_variable_blur_at_a_level_sigma_is_that_level():
    img = np.zeros((200, 3, 1), np.float32)
    img[100, 1] = 1.0
    for k in (1, 3):
        out = glossy.variable_blur_axis(img, np.full((200, 3), glossy.level_sigma(k)), axis=0)
        np.testing.assert_allclose(out, glossy.axis_levels(img, 0, k)[k], atol=1e-7)


def test_glossy_blur_keeps_energy_and_constants():
    rng = np.random.default_rng(2)
    kx = rng.uniform(0, 30, (60, 80))
    ky = rng.uniform(0, 60, (60, 80))
    const = np.full((60, 80, 2), 0.7, np.float32)
    np.testing.assert_allclose(glossy.glossy_blur(const, kx, ky), 0.7, rtol=1e-5)
    img = np.zeros((60, 80, 1), np.float32)
    img[30, 40] = 1.0
    out = glossy.glossy_blur(img, np.full((60, 80), 8.0), np.full((60, 80), 8.0))
    assert abs(out.sum() - 1.0) < 0.02 and out.max() < 0.2


def test_horizontal_pass_on_the_image_rows_only_changes_nothing():
    # The image is zero outside rows 20..31: the first (horizontal) pass is
    # run on those rows only, and must give what a pass over every row gives.
    rng = np.random.default_rng(5)
    img = np.zeros((60, 80, 3), np.float32)
    img[20:31, 30:50] = rng.uniform(0.0, 1.0, (11, 20, 3))
    sx, sy = rng.uniform(0.0, 12.0, (60, 80)), rng.uniform(0.0, 25.0, (60, 80))
    for half in (False, True):
        rows_only = glossy._blur_component(img, sx, sy, half, rows=(20, 31))
        every_row = glossy._blur_component(img, sx, sy, half, rows=(0, 60))
        np.testing.assert_array_equal(rows_only, every_row)
        assert rows_only[:20].any() and rows_only[31:].any()   # the vertical pass spreads it


def test_lobe_scales_analytic():
    cam = np.array([0.0, -1000.0, 1000.0])
    x = np.array([[[0.0, -500.0, 0.0]]])
    ray = (x - cam) / np.linalg.norm(x - cam)
    kx, ky = glossy.lobe_scales(x, np.array([[True]]), cam, ray, np.array([0.0, 0.0, 50.0]), 100.0, 120.0)
    # ω_r = (0, 1, 2)/√5 meets the plane y = 0 after t = 500 √5; D = 2 t.
    cos_view = 2 / math.sqrt(5)
    np.testing.assert_allclose(kx[0, 0], 2 * 100.0 * cos_view * 0.5, rtol=1e-9)
    np.testing.assert_allclose(ky[0, 0], 2 * 120.0 * 0.5, rtol=1e-9)
    # Behind the billboard: no spread.
    x2 = np.array([[[0.0, 300.0, 0.0]]])
    ray2 = (x2 - cam) / np.linalg.norm(x2 - cam)
    kx2, ky2 = glossy.lobe_scales(x2, np.array([[True]]), cam, ray2, np.array([0.0, 0.0, 50.0]), 100.0, 120.0)
    assert kx2[0, 0] == 0 and ky2[0, 0] == 0


@pytest.mark.gl
def test_glossy_layers_spread_the_mirror_energy(placed_layers):
    L = placed_layers
    rs, rg = L.rspec.sum(), L.rglossy.sum()
    assert 0.5 * rs < rg < 1.05 * rs         # energy kept, minus what falls on the object
    assert (L.rglossy[..., 0] > 1e-4).sum() > 1.5 * (L.rspec[..., 0] > 1e-4).sum()


# ------------------------------------------------------------ errors ----

@pytest.mark.parametrize("camera, placement, c, message", [
    (PhotoCamera(pitch_deg=-40.0), Placement(), LIGHT, "the floor is not visible"),
    (CAM, Placement(y_mm=-5000.0), LIGHT, "behind the camera"),
    (CAM, Placement(x_mm=5000.0), LIGHT, "entirely outside the photo"),
    (CAM, Placement(), np.zeros(9), "no light"),
    (CAM, Placement(), -LIGHT, "no light"),
    (CAM, Placement(), np.ones(4), "lighting"),
    (CAM, Placement(scale=0.0), LIGHT, "placement.scale"),
    (PhotoCamera(fov_y_deg=0.0), Placement(), LIGHT, "camera.fov_y_deg"),
])
@pytest.mark.gl
def test_bad_input_raises_input_error(gl, star, camera, placement, c, message):
    with pytest.raises(InputError, match=message):
        gl.render(star, placement, camera, c, W, H)


# ------------------------------------------------------------ export ----

@pytest.mark.gl
def test_layer_dict_names_sizes_and_round_trip(basis_layers, tmp_path):
    L = basis_layers
    full = L.to_layer_dict("full")
    names = {"A", "C", "Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd"}
    names |= {f"{n}_sh{i}" for n in names - {"A"} for i in range(9)}
    assert set(full) == names
    assert all(a.shape[:2] == (H, W) for a in full.values())
    assert full["C_sh3"].shape == (H, W, 3) and full["Sdiffn_sh0"].shape == (H, W, 1)
    net = L.to_layer_dict("net")
    assert all(a.shape[:2] == (128, 228) for a in net.values())
    # Area averages of the alpha and of the premultiplied colour.
    np.testing.assert_allclose(net["A"].sum() * (W / 228) * (H / 128), L.alpha.sum(), rtol=1e-4)
    path = tmp_path / "layers.exr"
    small = {k: v for k, v in net.items() if "_sh" not in k or k.endswith("_sh2")}
    write_layer_stack(path, small, L.metadata(), half=True)
    back = read_layer_stack(path)
    np.testing.assert_allclose(back.layer("Rspec"), small["Rspec"], rtol=1e-6)
    assert back.metadata["placement"] == PLACED.to_dict()


@pytest.mark.gl
def test_raw_composite_blends_upsampled_layers(placed_layers):
    L = placed_layers
    bg = np.full((H, W, 3), 0.3, np.float32)
    out = realtime.raw_composite(bg, L)
    far = (L.alpha[..., 0] == 0) & (realtime.upsample(L.raw_shadow, W, H)[..., 0] == 0) & \
          (realtime.upsample(L.rspec, W, H).max(axis=-1) == 0)
    assert far.sum() > 10000
    np.testing.assert_array_equal(out[far], np.float32(0.3))
    # Inside the object: its colour, plus the reflection as far as bilinear
    # upsampling carries it over the object's edge (Eq. 1 adds R everywhere).
    inside = L.alpha[..., 0] == 1
    r_up = cv2.resize(L.rspec, (W, H), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(out[inside], (L.colour + r_up)[inside], rtol=1e-6, atol=1e-7)
    with pytest.raises(InputError, match="background"):
        realtime.raw_composite(bg[:10], L)


@pytest.mark.gl
def test_the_network_grid_colour_is_the_area_mean_of_the_premultiplied_colour_over_that_of_alpha(placed_layers,
                                                                                              basis_layers):
    """``to_layer_dict("net")``'s A and C (and a per-basis C slice, whose alpha box is the same) against
    the definition over the whole frame: A the area mean of alpha, C that of colour × alpha
    divided by it (0 where it is 0); the product is taken in alpha's box only."""
    import cv2
    for layers, names in ((placed_layers, ("C",)), (basis_layers, ("C_sh0", "C_sh3"))):
        net = layers.to_layer_dict("net")
        size = (layers.net_width, layers.net_height)
        a = cv2.resize(layers.alpha, size, interpolation=cv2.INTER_AREA)[..., None]
        np.testing.assert_array_equal(net["A"], a)
        for name in names:
            full = layers.colour if name == "C" else layers.basis["C"][int(name[-1])]
            c = cv2.resize(np.ascontiguousarray(full * layers.alpha), size, interpolation=cv2.INTER_AREA)
            want = np.where(a > 0, c / np.where(a > 0, a, 1.0), 0.0)
            assert np.abs(want).max() > 0
            np.testing.assert_array_equal(net[name], want.astype(np.float32), err_msg=name)

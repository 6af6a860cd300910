"""PRT precomputation (renderer.prt, renderer.prt_cache) against independent
integrators: brute-force ray casting of a fine latitude-longitude grid of
directions, subdivided on the object's silhouette (floor), midpoint
quadrature over the sphere (vertex transfer), analytic cosine-lobe values,
and a second bilinear interpolator."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import trimesh
from scipy.interpolate import RegularGridInterpolator

from renderer import prt, prt_cache
from renderer.errors import InputError
from renderer.sh import COSINE_LOBE, FLOOR_DENOMINATOR, SH_BAND, sh_basis


# ------------------------------------------------------------- helpers ----

def _on_floor(v: np.ndarray) -> np.ndarray:
    v = np.array(v, dtype=np.float64)
    v[:, 2] -= v[:, 2].min()
    return v.astype(np.float32)


def _ring_with_post() -> tuple[np.ndarray, np.ndarray]:
    """A standing ring (hole, thin footprint) with a post on one side: no symmetry."""
    ring = trimesh.creation.torus(major_radius=30, minor_radius=10, major_sections=48, minor_sections=16)
    ring.vertices = ring.vertices[:, [0, 2, 1]]
    ring.faces = ring.faces[:, [0, 2, 1]]
    ring.vertices[:, 2] -= ring.vertices[:, 2].min()
    post = trimesh.creation.box(extents=(12, 12, 50))
    post.apply_translation((-55, 15, 25))
    mesh = trimesh.util.concatenate([ring, post])
    return _on_floor(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)


def _lat_long(n_theta: int, n_phi: int, theta_max: float = math.pi):
    """Midpoint-rule directions (M, 3) and solid-angle weights (M,) for θ in [0, theta_max]."""
    dt, dp = theta_max / n_theta, 2 * math.pi / n_phi
    t = (np.arange(n_theta) + 0.5) * dt
    p = (np.arange(n_phi) + 0.5) * dp
    tt, pp = np.meshgrid(t, p, indexing="ij")
    d = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1).reshape(-1, 3)
    return d, (np.sin(tt) * dt * dp).reshape(-1)


def _brute_floor(vertices, faces, points_xy, n_theta=96, n_phi=384, sub=8) -> np.ndarray:
    """N_i(x) by ray casting every direction of a latitude-longitude grid of the upper hemisphere.

    Cells whose hit differs from one of their 8 neighbours' (the object's
    silhouette) are cast again on a ``sub`` x ``sub`` grid of their own, so
    edges are resolved as by a 768 x 3072 grid; the others count whole.
    Midpoint weights ``sinθ cosθ dθ dφ / π``; origin 1e-3 mm above the floor.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    dt, dp = 0.5 * math.pi / n_theta, 2 * math.pi / n_phi
    frac = (np.arange(sub) + 0.5) / sub
    t_sub = (np.arange(n_theta)[:, None] + frac) * dt             # (T, sub) polar angles per cell row
    p_sub = (np.arange(n_phi)[:, None] + frac) * dp               # (P, sub) azimuths per cell column
    st, ct, cp, sp = np.sin(t_sub), np.cos(t_sub), np.cos(p_sub), np.sin(p_sub)
    w_sub = st * ct * (dt / sub) * (dp / sub) / math.pi
    # Each cell's whole weighted basis, summed over its sub-grid.
    cell_y = np.stack([np.einsum("a,apbk->pk", w_sub[i], sh_basis(np.stack(
        [st[i][:, None, None] * cp[None], st[i][:, None, None] * sp[None],
         np.broadcast_to(ct[i][:, None, None], (sub, n_phi, sub))], -1))) for i in range(n_theta)])
    cell_y = cell_y.reshape(-1, 9)
    tc, pc = (np.arange(n_theta) + 0.5) * dt, (np.arange(n_phi) + 0.5) * dp
    d = np.stack([np.outer(np.sin(tc), np.cos(pc)), np.outer(np.sin(tc), np.sin(pc)),
                  np.repeat(np.cos(tc)[:, None], n_phi, 1)], -1).reshape(-1, 3)

    def cast(origin, dirs):
        rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], 1).astype(np.float32)
        return scene.test_occlusions(o3d.core.Tensor(rays)).numpy()

    out = []
    for x, y in np.asarray(points_xy, np.float64).reshape(-1, 2):
        origin = np.array([x, y, 1e-3])
        hit = cast(origin, d).reshape(n_theta, n_phi)
        ring = np.pad(hit, ((1, 1), (0, 0)), mode="edge")
        ring = np.concatenate([ring[:, -1:], ring, ring[:, :1]], axis=1)      # azimuth wraps
        edge = np.zeros_like(hit)
        for a in range(3):
            for b in range(3):
                edge |= ring[a:a + n_theta, b:b + n_phi] != hit
        acc = (hit & ~edge).reshape(-1).astype(np.float64) @ cell_y
        ci, cj = np.nonzero(edge)
        dd = np.stack([st[ci][:, :, None] * cp[cj][:, None, :], st[ci][:, :, None] * sp[cj][:, None, :],
                       np.broadcast_to(ct[ci][:, :, None], (len(ci), sub, sub))], -1).reshape(-1, 3)
        hh = cast(origin, dd)
        ww = np.broadcast_to(w_sub[ci][:, :, None], (len(ci), sub, sub)).reshape(-1)
        out.append(acc + ww[hh] @ sh_basis(dd[hh]))
    return np.array(out)


def _positive_lightings(rng, count=3) -> list[np.ndarray]:
    """Ambient plus two or three smooth low lobes (projected clamped cosines), checked positive."""
    dirs, _ = _lat_long(90, 180)
    out = []
    while len(out) < count:
        c = np.zeros(9)
        c[0] = rng.uniform(0.2, 0.5) / 0.282095
        for _ in range(rng.integers(2, 4)):
            el, az = math.radians(rng.uniform(10, 60)), rng.uniform(0, 2 * math.pi)
            d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
            c += rng.uniform(1.0, 5.0) * COSINE_LOBE[SH_BAND] * sh_basis(d)
        if (sh_basis(dirs) @ c).min() > 0:
            out.append(c)
    return out


def _s_diff(numerators: np.ndarray, c: np.ndarray) -> np.ndarray:
    return numerators @ c / (FLOOR_DENOMINATOR @ c)


def _relative_errors(est, ref, lightings, threshold=0.05):
    errs, deep = [], 0
    for c in lightings:
        se, sr = _s_diff(est, c), _s_diff(ref, c)
        m = sr > threshold
        deep += int(m.sum())
        errs.append(np.abs(se[m] - sr[m]) / sr[m])
    return np.concatenate(errs), deep


# The post of the test object stands on the floor on this square (mm).
_POST_BASE = np.array([[-61.0, 9.0], [-49.0, 21.0]])


def _on_post_base(p: np.ndarray) -> np.ndarray:
    """Floor inside the post's solid base: covered in every direction, seen by no camera."""
    return np.all((p >= _POST_BASE[0]) & (p <= _POST_BASE[1]), axis=-1)


def _near_post_edge(p: np.ndarray, r: float) -> np.ndarray:
    """Within r mm of the foot of one of the post's four vertical edges."""
    corners = np.array([[x, y] for x in _POST_BASE[:, 0] for y in _POST_BASE[:, 1]])
    return np.min(np.linalg.norm(p[:, None] - corners[None], axis=-1), axis=1) < r


@pytest.fixture(scope="module")
def ring():
    return _ring_with_post()


@pytest.fixture(scope="module")
def ring_field(ring):
    """The default shadow field of the test object."""
    v, f = ring
    return prt.shadow_field(v, f)


@pytest.fixture(scope="module")
def lightings():
    return _positive_lightings(np.random.default_rng(11))


# -------------------------------------------------------- floor shadow ----

def test_floor_numerators_match_brute_force(ring, lightings):
    """Ray-cast numerators at the points themselves (no field): S_diff within
    2 % where the shadow is deeper than 0.05."""
    v, f = ring
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform(-70, 70, (12, 2)), rng.uniform(-200, 200, (8, 2))])
    est = prt.floor_shadow_coefficients(v, f, pts)
    ref = _brute_floor(v, f, pts)
    errs, deep = _relative_errors(est, ref, lightings)
    assert deep >= 15, "the points should include enough deep shadow to test"
    assert errs.max() <= 0.02, f"max relative error {errs.max():.4f}"
    # Faint shadows: small in absolute terms.
    for c in lightings:
        assert np.abs(_s_diff(est, c) - _s_diff(ref, c)).max() < 0.004


def _near_outlines(rng, count: int, width: float) -> np.ndarray:
    """Random floor points within ``width`` mm (per axis) of the post's base
    outline or of the ring's footprint outline (|x| = 40, |y| = 10)."""
    boxes = np.array([_POST_BASE, [[-40.0, -10.0], [40.0, 10.0]]])
    box = boxes[rng.integers(0, 2, count)]                      # (n, lo/hi, x/y)
    p = rng.uniform(box[:, 0], box[:, 1])
    side = rng.integers(0, 4, count)                            # onto x = lo, x = hi, y = lo or y = hi
    rows = np.arange(count)
    p[rows, side // 2] = box[rows, side % 2, side // 2]
    return p + rng.uniform(-width, width, (count, 2))


def _against_post_faces(rng, count: int, gap: float) -> np.ndarray:
    """Random floor points up to ``gap`` mm outside a face of the post (off its corners)."""
    (x0, y0), (x1, y1) = _POST_BASE
    side = rng.integers(0, 4, count)
    along_x, along_y = rng.uniform(x0, x1, count), rng.uniform(y0, y1, count)
    out = rng.uniform(0.01, gap, count)
    x = np.choose(side, [x0 - out, x1 + out, along_x, along_x])
    y = np.choose(side, [along_y, along_y, y0 - out, y1 + out])
    return np.stack([x, y], axis=-1)


@pytest.mark.slow
def test_shadow_field_matches_brute_force_everywhere(ring, ring_field, lightings):
    """The issue's criterion on the default field: S_diff within 2 % where it
    exceeds 0.05 under 3 lightings, at random floor points uniform over the
    whole extent, uniform over the footprint grown by half the object's
    height, within 3 mm of the post's base and the ring's outline, and up
    to 0.3 mm from the post's faces; fainter shadows within 0.001 (2 % of
    0.05).  Not held to it: floor
    inside the post's solid base (no camera sees it) and within 0.7 mm
    (3 finest cells) of the foot of the post's vertical edges, where the
    shadow's limit depends on the direction of approach (see ShadowField)."""
    v, f = ring
    rng = np.random.default_rng(21)
    extent = ring_field.cell_mm * (ring_field.shape[0] - 1)
    sets = {"extent": ring_field.origin_xy + rng.uniform(0.0, extent, (90, 2)),
            "near": rng.uniform(v[:, :2].min(0) - 40.0, v[:, :2].max(0) + 40.0, (120, 2)),
            "band": _near_outlines(rng, 80, 3.0),
            "wall": _against_post_faces(rng, 60, 0.3)}
    sizes = {"extent": 80, "near": 110, "band": 50, "wall": 30}
    report = []
    for name, p in sets.items():
        p = p[~_on_post_base(p) & ~_near_post_edge(p, 0.7)][:sizes[name]]
        est, ref = ring_field.sample(p), _brute_floor(v, f, p)
        errs, deep = _relative_errors(est, ref, lightings)
        report.append(f"{name}: {deep} deep, max {errs.max():.4f}, rms {np.sqrt(np.mean(errs ** 2)):.4f}")
        assert deep >= {"extent": 5, "near": 150, "band": 100, "wall": 60}[name], report
        assert errs.max() <= 0.02, report
        for c in lightings:
            faint = _s_diff(ref, c) <= 0.05
            assert np.all(np.abs(_s_diff(est, c) - _s_diff(ref, c))[faint] < 0.001), report


def test_shadow_field_refines_where_the_shadow_changes_fast(ring, ring_field):
    v, f = ring
    assert ring_field.coeffs.shape == (prt.DEFAULT_GRID_SIZE,) * 2 + (9,)
    assert ring_field.coeffs.dtype == np.float32
    np.testing.assert_allclose(v[:, :2].min(0), [-61, -10], atol=0.01)
    np.testing.assert_allclose(v[:, :2].max(0), [40, 21], atol=0.01)
    levels = ring_field.levels
    assert len(levels) == prt.DEFAULT_REFINE_LEVELS
    outer_lo, outer_hi = ring_field.origin_xy, ring_field.node_positions()[-1, -1]
    for i, level in enumerate(levels):
        cell = ring_field.cell_mm / 2 ** (i + 1)
        assert math.isclose(level.cell_mm, cell, rel_tol=1e-12) and level.coeffs.dtype == np.float32
        # On the coarse lattice, inside the previous level's rectangle.
        steps = (level.origin_xy - ring_field.origin_xy) / cell
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        lo = level.origin_xy
        hi = lo + level.cell_mm * (np.array(level.coeffs.shape[1::-1]) - 1)
        assert np.all(lo >= outer_lo - 1e-9) and np.all(hi <= outer_hi + 1e-9)
        outer_lo, outer_hi = lo, hi
    # The finest level holds the outline of the post's base (a wall rising
    # from the floor), the finer ones the ring's contact with the floor, and
    # none the floor far out.
    outline = np.array([[-61.2, 15.0], [-48.8, 15.0], [-55.0, 8.8], [-55.0, 21.2]])
    assert np.all(levels[-1].contains(outline))
    assert levels[-2].contains(np.array([0.0, 0.0])) and not levels[-1].contains(np.array([0.0, 0.0]))
    assert not np.any(levels[0].contains(np.array([[150.0, 0.0], [0.0, 150.0], [-200.0, -100.0]])))


def test_enclosed_floor_takes_the_visible_field_extrapolated():
    """Nodes inside a solid base next to visible floor get the visible field
    extended: exact for a field linear in x and y; the rest is untouched."""
    gy, gx = 12, 14
    jj, kk = np.mgrid[0:gy, 0:gx]
    coef = np.random.default_rng(6).normal(size=(3, 9))
    linear = (coef[0] + jj[..., None] * coef[1] + kk[..., None] * coef[2]).astype(np.float32)
    enclosed = (jj >= 4) & (jj <= 8) & (kk >= 3) & (kk <= 9)
    values = np.where(enclosed[..., None], np.float32(7.0), linear)
    filled = prt._fill_enclosed(values, enclosed)
    rim = enclosed & ~((jj >= 5) & (jj <= 7) & (kk >= 4) & (kk <= 8))
    np.testing.assert_allclose(filled[rim], linear[rim], atol=1e-4)
    np.testing.assert_array_equal(filled[~enclosed], values[~enclosed])
    np.testing.assert_array_equal(filled[enclosed & ~rim], 7.0)


def test_shadow_field_sample_is_bilinear_and_zero_outside():
    rng = np.random.default_rng(0)
    coeffs = rng.normal(size=(7, 5, 9)).astype(np.float32)
    field = prt.ShadowField(coeffs, np.array([-10.0, 4.0]), 2.5)
    # A second interpolator over the grid padded with one ring of zeros.
    xs = -10.0 + 2.5 * np.arange(-1, 6)
    ys = 4.0 + 2.5 * np.arange(-1, 8)
    padded = np.pad(coeffs, ((1, 1), (1, 1), (0, 0)))
    interp = RegularGridInterpolator((ys, xs), padded, method="linear")
    pts = np.stack([rng.uniform(xs[0], xs[-1], 200), rng.uniform(ys[0], ys[-1], 200)], -1)
    np.testing.assert_allclose(field.sample(pts), interp(pts[:, ::-1]), atol=1e-5)
    np.testing.assert_array_equal(field.sample(field.node_positions()), coeffs)
    far = np.array([[100.0, 0.0], [-10.0, -3.0], [0.0, 40.0]])
    assert np.all(field.sample(far) == 0)
    assert field.sample(pts.reshape(20, 10, 2)).shape == (20, 10, 9)


def test_shadow_levels_are_bilinear_and_hand_over_continuously():
    """A point is looked up bilinearly in the finest level holding it (a
    second interpolator per level); a level whose border nodes are the
    coarser interpolant joins it without a step."""
    rng = np.random.default_rng(12)
    coarse = prt.ShadowField(rng.normal(size=(9, 11, 9)).astype(np.float32), np.array([0.0, 0.0]), 4.0)

    def level_over(parent, lo_node, shape, cell):
        origin = np.asarray(lo_node, float) * cell
        xs, ys = origin[0] + cell * np.arange(shape[1]), origin[1] + cell * np.arange(shape[0])
        nodes = np.stack(np.meshgrid(xs, ys, indexing="xy"), -1)
        c = parent.sample(nodes)
        c[1:-1, 1:-1] += rng.normal(size=(shape[0] - 2, shape[1] - 2, 9)).astype(np.float32)
        return prt.ShadowLevel(c, origin, cell), (ys, xs)

    one, axes1 = level_over(coarse, (4, 2), (9, 13), 2.0)
    two, axes2 = level_over(prt.ShadowField(coarse.coeffs, coarse.origin_xy, 4.0, (one,)), (12, 8), (7, 9), 1.0)
    field = prt.ShadowField(coarse.coeffs, coarse.origin_xy, 4.0, (one, two))
    pts = rng.uniform([-2.0, -2.0], [42.0, 34.0], (3000, 2))
    got = field.sample(pts)
    in2, in1 = two.contains(pts), one.contains(pts) & ~two.contains(pts)
    assert in2.sum() > 50 and in1.sum() > 200 and (~in1 & ~in2).sum() > 500
    np.testing.assert_allclose(got[in2], RegularGridInterpolator(axes2, two.coeffs)(pts[in2][:, ::-1]), atol=1e-5)
    np.testing.assert_allclose(got[in1], RegularGridInterpolator(axes1, one.coeffs)(pts[in1][:, ::-1]), atol=1e-5)
    np.testing.assert_allclose(got[~in1 & ~in2], coarse.sample(pts[~in1 & ~in2]), atol=1e-6)
    # Across each level's border: no step.
    for level in (one, two):
        lo = level.origin_xy
        hi = lo + level.cell_mm * (np.array(level.coeffs.shape[1::-1]) - 1)
        t = rng.uniform(0, 1, 40)
        border = np.concatenate([np.stack([lo[0] + t * (hi[0] - lo[0]), np.full(40, lo[1])], -1),
                                 np.stack([np.full(40, hi[0]), lo[1] + t * (hi[1] - lo[1])], -1)])
        outward = np.where(border[:, 1:] == lo[1], [0.0, -1.0], [1.0, 0.0])
        np.testing.assert_allclose(field.sample(border - 1e-6 * outward), field.sample(border + 1e-6 * outward),
                                   atol=1e-4)


def test_shadow_is_eq11_and_linear_in_lighting(ring, lightings):
    v, f = ring
    field = prt.shadow_field(v, f, grid_size=24, samples=64)
    pts = np.random.default_rng(2).uniform(-100, 100, (50, 2))
    c1, c2 = lightings[0], lightings[1]
    num = field.sample(pts)
    np.testing.assert_allclose(field.shadow(c1, pts), num @ c1 / (FLOOR_DENOMINATOR @ c1), rtol=1e-5)

    def numerator(c):
        return field.shadow(c, pts) * (FLOOR_DENOMINATOR @ c)

    a, b = 0.7, -0.3
    np.testing.assert_allclose(numerator(a * c1 + b * c2), a * numerator(c1) + b * numerator(c2),
                               rtol=1e-4, atol=1e-6)
    with pytest.raises(InputError, match="c:"):
        field.shadow(-c1, pts)


# ----------------------------------------------------------------- yaw ----

def test_object_frame_lighting_rotates_radiance():
    rng = np.random.default_rng(4)
    c_world = rng.normal(size=9)
    yaw = 35.0
    d_obj = rng.normal(size=(100, 3))
    d_obj /= np.linalg.norm(d_obj, axis=1, keepdims=True)
    a = math.radians(yaw)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    c_obj = prt.object_frame_lighting(c_world, yaw)
    # An object yawed by +yaw sees at its direction ω_o the world radiance from R_z(yaw) ω_o.
    np.testing.assert_allclose(sh_basis(d_obj) @ c_obj, sh_basis(d_obj @ rz.T) @ c_world, atol=1e-5)
    # World light from +X reaches an object yawed by +90° from its own -Y.
    c_x = sh_basis(np.array([1.0, 0.0, 0.0]))
    obj = prt.object_frame_lighting(c_x, 90.0)
    assert np.argmax(sh_basis(np.array([[0, -1.0, 0], [1.0, 0, 0], [0, 1.0, 0]])) @ obj) == 0
    np.testing.assert_allclose(prt.object_frame_lighting(c_obj, -yaw), c_world, atol=1e-12)


def test_yawed_object_shadow_matches_rotated_mesh(ring, lightings):
    v, f = ring
    yaw, position = 35.0, np.array([30.0, -20.0])
    a = math.radians(yaw)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    v_world = (v.astype(np.float64) @ rz.T + [position[0], position[1], 0]).astype(np.float32)
    p_world = position + np.random.default_rng(8).uniform(-80, 80, (24, 2))
    direct = prt.floor_shadow_coefficients(v_world, f, p_world, seed=1)
    via_obj = prt.floor_shadow_coefficients(v, f, prt.world_to_object_xy(p_world, position, yaw), seed=2)
    deep = 0
    for c in lightings:
        s_direct = _s_diff(direct, c)
        s_obj = _s_diff(via_obj, prt.object_frame_lighting(c, yaw))
        m = s_direct > 0.05
        deep += int(m.sum())
        # Two independent 1 %-class estimates.
        np.testing.assert_allclose(s_obj[m], s_direct[m], rtol=0.03)
    assert deep >= 10


def test_world_to_object_xy_inverts_placement():
    rng = np.random.default_rng(9)
    p_obj = rng.normal(size=(10, 2)) * 50
    yaw, pos, scale = -120.0, np.array([5.0, 7.0]), 1.5
    a = math.radians(yaw)
    p_world = scale * p_obj @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]).T + pos
    np.testing.assert_allclose(prt.world_to_object_xy(p_world, pos, yaw, scale), p_obj, atol=1e-9)


# ------------------------------------------------------ vertex transfer ----

@pytest.fixture(scope="module")
def sphere():
    r = 20.0
    m = trimesh.creation.icosphere(subdivisions=3, radius=r)
    v = (m.vertices + [0, 0, r]).astype(np.float32)
    radial = (m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)).astype(np.float32)
    return v, np.asarray(m.faces, np.int32), radial


def _floor_only_transfer(normals: np.ndarray) -> np.ndarray:
    """∫_{n·ω>0, ω_z>0} Y_i(ω)(n·ω)/π dω by midpoint quadrature over the whole sphere."""
    d, w = _lat_long(600, 1200)
    y = sh_basis(d) * (w * (d[:, 2] > 0) / math.pi)[:, None]
    return np.stack([np.maximum(d @ n, 0.0) @ y for n in normals.astype(np.float64)])


def test_sphere_transfer_matches_quadrature_and_converges(sphere):
    v, f, radial = sphere
    pick = np.random.default_rng(1).choice(len(v), 40, replace=False)
    ref = _floor_only_transfer(radial[pick])
    errs = {}
    for samples in (16, 256):
        t = prt.vertex_transfer(v, f, radial, samples=samples, seed=7)
        assert t.shape == (len(v), 9) and t.dtype == np.float32
        errs[samples] = np.sqrt(np.mean((t[pick] - ref) ** 2))
        if samples == 256:
            assert np.abs(t[pick] - ref).max() < 0.012
    assert errs[256] < 0.25 * errs[16], errs


def test_top_vertex_is_cosine_lobe_of_basis(sphere):
    v, f, radial = sphere
    top = int(np.argmax(v[:, 2]))
    normals = radial.copy()
    normals[top] = [0, 0, 1]
    t = prt.vertex_transfer(v, f, normals)[top]
    analytic = COSINE_LOBE[SH_BAND] * sh_basis(np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(t, analytic, atol=6e-3)


def test_self_shadowing_is_seen():
    """A vertex at the inner corner of an L is shadowed by the wall; its twin in the open is not."""
    floor_slab = trimesh.creation.box(extents=(100, 100, 2))
    floor_slab.apply_translation((0, 0, 1))
    wall = trimesh.creation.box(extents=(2, 100, 60))
    wall.apply_translation((-49, 0, 30))
    mesh = trimesh.util.concatenate([floor_slab, wall])
    v = _on_floor(mesh.vertices)
    f = np.asarray(mesh.faces, np.int32)
    probe_v = np.concatenate([v, [[-47.0, 0, 2.0], [40.0, 0, 2.0]]]).astype(np.float32)
    n = np.concatenate([prt.vertex_normals(v, f), [[0, 0, 1.0], [0, 0, 1.0]]])
    t = prt.vertex_transfer(probe_v, f, n, samples=512)
    corner, open_ = t[-2], t[-1]
    # Open: unoccluded hemisphere (the wall at 87 mm subtends some sky too).
    assert open_[0] < 0.282095 + 1e-3 and open_[0] > 0.2
    # At the foot of the wall half the hemisphere is blocked.
    assert 0.35 < corner[0] / 0.282095 < 0.65
    # The open side is +X, so the transfer leans to +X (Y_3 ∝ x).
    assert corner[3] > 0.05


def test_vertex_normals_of_sphere_are_radial(sphere):
    v, f, radial = sphere
    n = prt.vertex_normals(v, f)
    assert n.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.degrees(np.arccos(np.clip(np.sum(n * radial, 1), -1, 1))).max() < 2.0


def test_bad_inputs_are_input_errors(sphere):
    v, f, _ = sphere
    with pytest.raises(InputError, match="vertices"):
        prt.vertex_transfer(v[:, :2], f)
    with pytest.raises(InputError, match="faces"):
        prt.vertex_transfer(v, f + len(v))
    with pytest.raises(InputError, match="floor"):
        prt.vertex_transfer(v - [0, 0, 10], f)
    with pytest.raises(InputError, match="normals"):
        prt.vertex_transfer(v, f, np.zeros_like(v))
    with pytest.raises(InputError, match="samples"):
        prt.shadow_field(v, f, samples=0)
    with pytest.raises(InputError, match="refine_tol"):
        prt.shadow_field(v, f, refine_tol=0.0)
    with pytest.raises(InputError, match="refine_levels"):
        prt.shadow_field(v, f, refine_levels=-1)


# ---------------------------------------------------------------- cache ----

def _cache_mesh():
    m = trimesh.creation.icosphere(subdivisions=3, radius=30)
    return _on_floor(m.vertices), np.asarray(m.faces, np.int32)


def test_cache_hit_computes_nothing_and_is_identical(tmp_path, monkeypatch):
    v, f = _cache_mesh()
    kw = dict(vertex_samples=64, floor_samples=256, grid_size=40, cache_dir=tmp_path)
    s1, s2 = {}, {}
    t0 = time.perf_counter()
    first = prt_cache.precompute(v, f, stats=s1, **kw)
    cold = time.perf_counter() - t0

    def no_compute(*args, **kwargs):
        raise AssertionError("a cache hit must not compute the transfer again")

    with monkeypatch.context() as m:      # the hit is checked by what runs, not by the clock
        m.setattr(prt, "compute", no_compute)
        t0 = time.perf_counter()
        second = prt_cache.precompute(v, f, stats=s2, **kw)
        warm = time.perf_counter() - t0
    print(f"PRT cache: computed in {cold:.3f} s, read back in {warm:.3f} s")    # a figure, not a check
    assert not s1["cache_hit"] and s2["cache_hit"] and second.from_cache and not first.from_cache
    assert len(list(tmp_path.glob("*.npz"))) == 1
    assert not list(tmp_path.glob(".*")), "no temporary files left"
    np.testing.assert_array_equal(first.transfer, second.transfer)
    np.testing.assert_array_equal(first.normals, second.normals)
    np.testing.assert_array_equal(first.shadow.coeffs, second.shadow.coeffs)
    np.testing.assert_array_equal(first.shadow.origin_xy, second.shadow.origin_xy)
    assert first.shadow.cell_mm == second.shadow.cell_mm and first.key == second.key
    assert len(first.shadow.levels) >= 1 and len(second.shadow.levels) == len(first.shadow.levels)
    for a, b in zip(first.shadow.levels, second.shadow.levels):
        np.testing.assert_array_equal(a.coeffs, b.coeffs)
        np.testing.assert_array_equal(a.origin_xy, b.origin_xy)
        assert a.cell_mm == b.cell_mm
    probe = np.random.default_rng(1).uniform(-40, 40, (500, 2))
    np.testing.assert_array_equal(first.shadow.sample(probe), second.shadow.sample(probe))
    # Other parameters or another mesh: another entry.
    third = prt_cache.precompute(v, f, stats=(s3 := {}), **{**kw, "grid_size": 32})
    assert not s3["cache_hit"] and third.shadow.coeffs.shape == (32, 32, 9)
    moved = v.copy()
    moved[0, 0] += 0.5
    assert prt_cache.cache_key(moved, f, None, first.params) != first.key


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign", "level"])
def test_corrupt_cache_file_is_recomputed(tmp_path, damage):
    v, f = _cache_mesh()
    kw = dict(vertex_samples=32, floor_samples=64, grid_size=16, cache_dir=tmp_path)
    first = prt_cache.precompute(v, f, **kw)
    path = tmp_path / f"{first.key}.npz"
    raw = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not a zip file at all" * 10)
    elif damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "foreign":  # a valid npz of the wrong shape under this key
        np.savez(path, transfer=np.zeros((3, 9)))
    else:  # complete but for a refinement level of the wrong cell size
        assert first.shadow.levels
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["level0_cell"] = arrays["level0_cell"] * 3
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
    stats = {}
    again = prt_cache.precompute(v, f, stats=stats, **kw)
    assert not stats["cache_hit"] and not again.from_cache
    np.testing.assert_array_equal(again.transfer, first.transfer)
    np.testing.assert_array_equal(again.shadow.coeffs, first.shadow.coeffs)
    assert [lv.cell_mm for lv in again.shadow.levels] == [lv.cell_mm for lv in first.shadow.levels]
    assert prt_cache.precompute(v, f, **kw).from_cache, "the rewritten file is valid"


def test_default_cache_dir_follows_env(tmp_path, monkeypatch):
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path))
    assert prt_cache.default_cache_dir() == tmp_path / "prt"
    v, f = _cache_mesh()
    data = prt_cache.precompute(v, f, vertex_samples=16, floor_samples=32, grid_size=8)
    assert (tmp_path / "prt" / f"{data.key}.npz").is_file()
    monkeypatch.delenv("NEUCOMP_CACHE_DIR")
    assert prt_cache.default_cache_dir() == prt_cache.Path.home() / ".cache" / "neucomp" / "prt"


def test_bench_precompute_reports_figures():
    out = prt_cache.bench_precompute(faces=1280)
    assert out["faces"] == 1280 and out["vertices"] == 642
    assert out["vertex_rays"] == 642 * prt.DEFAULT_VERTEX_SAMPLES
    nodes = out["floor_nodes"]
    assert nodes[0] == prt.DEFAULT_GRID_SIZE ** 2 and len(nodes) <= 1 + prt.DEFAULT_REFINE_LEVELS
    assert 0 < out["floor_rays"] <= sum(nodes) * prt.DEFAULT_FLOOR_SAMPLES
    assert out["hit_s"] >= 0 and out["cold_s"] > 0 and out["mrays_per_s"] > 0     # figures, not a race

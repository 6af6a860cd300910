"""Tests of renderer/sh.py against independent math: SciPy's complex spherical
harmonics, numerical quadrature, the OpenGL cube-map selection table and
Blender's equirectangular formulas written out here, and properties that any
correct implementation must have."""
from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy import integrate, special
from scipy.spatial.transform import Rotation

from renderer import sh
from renderer.errors import InputError

RNG_SEED = 20240611
SQRT2 = np.sqrt(2.0)


def _random_dirs(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _complex_sh(l, m, polar, azimuth):
    if hasattr(special, "sph_harm_y"):
        return special.sph_harm_y(l, m, polar, azimuth)
    return special.sph_harm(m, l, azimuth, polar)  # SciPy < 1.15


def _real_sh_scipy(l, m, dirs):
    """Real SH from SciPy's complex ones (which carry the Condon–Shortley
    phase): the (−1)^m factor cancels it, giving Y_{1,1} = +c·x."""
    polar = np.arccos(np.clip(dirs[..., 2], -1.0, 1.0))
    azimuth = np.mod(np.arctan2(dirs[..., 1], dirs[..., 0]), 2.0 * np.pi)
    y = _complex_sh(l, abs(m), polar, azimuth)
    if m == 0:
        return y.real
    sign = (-1.0) ** abs(m)
    return SQRT2 * sign * (y.real if m > 0 else y.imag)


def _gauss_sphere(n_mu=48, n_phi=96):
    """Gauss–Legendre in z times uniform azimuth: exact for polynomials in
    (x, y, z) of degree < min(2 n_mu, n_phi)."""
    mu, w = leggauss(n_mu)
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    mu, phi = np.meshgrid(mu, phi, indexing="ij")
    r = np.sqrt(1.0 - mu * mu)
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), mu], axis=-1).reshape(-1, 3)
    weights = np.repeat(w, n_phi) * (2.0 * np.pi / n_phi)
    return dirs, weights


def _dense_equirect_dirs(h=512, w=1024):
    """An independent dense grid: pixel centres built from plain spherical
    angles (not via the module)."""
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(w) + 0.5) / w * 2.0 * np.pi
    theta, phi = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     np.cos(theta)], axis=-1).reshape(-1, 3)


# The default GL → world frame, written by hand: world = (gx, −gz, gy).
GL_TO_WORLD_HAND = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)


# --------------------------------------------------------------------------
# Basis


def test_basis_matches_scipy_real_sh():
    dirs = _random_dirs(500, RNG_SEED)
    ours = sh.sh_basis(dirs)
    for l in range(3):
        for m in range(-l, l + 1):
            ref = _real_sh_scipy(l, m, dirs)
            np.testing.assert_allclose(ours[:, l * (l + 1) + m], ref, atol=2e-6,
                                       err_msg=f"l={l} m={m}")


def test_basis_orthonormal_on_equirect_grid():
    h, w = 512, 1024
    dirs = sh.equirect_directions(h, w).reshape(-1, 3)
    wts = sh.equirect_solid_angles(h, w).reshape(-1)
    basis = sh.sh_basis(dirs)
    gram = basis.T @ (basis * wts[:, None])
    np.testing.assert_allclose(gram, np.eye(9), atol=2e-5)


def test_floor_denominator_by_quadrature():
    # Upper hemisphere: Gauss–Legendre in z ∈ [0, 1], exact for these polynomials.
    mu, w = leggauss(16)
    mu, w = 0.5 * (mu + 1.0), 0.5 * w
    n_phi = 32
    phi = (np.arange(n_phi) + 0.5) * 2.0 * np.pi / n_phi
    mu_g, phi_g = np.meshgrid(mu, phi, indexing="ij")
    r = np.sqrt(1.0 - mu_g ** 2)
    dirs = np.stack([r * np.cos(phi_g), r * np.sin(phi_g), mu_g], axis=-1)
    weight = (w[:, None] * (2.0 * np.pi / n_phi)) * mu_g / np.pi
    d = np.einsum("ijk,ij->k", sh.sh_basis(dirs), weight)
    np.testing.assert_allclose(d, sh.FLOOR_DENOMINATOR, atol=2e-6)
    # And against the exact constants: d0 = 1/(2√π), d2 = √(3/4π)·2/3, d6 = √(5/16π)/2.
    exact = np.zeros(9)
    exact[0] = 0.5 / np.sqrt(np.pi)
    exact[2] = np.sqrt(3.0 / (4.0 * np.pi)) * 2.0 / 3.0
    exact[6] = np.sqrt(5.0 / (16.0 * np.pi)) / 2.0
    np.testing.assert_allclose(sh.FLOOR_DENOMINATOR, exact, atol=2e-6)


def test_fibonacci_sphere_unit_and_balanced():
    p = sh.fibonacci_sphere(4000)
    assert p.shape == (4000, 3) and p.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-12)
    # Equal-weight quadrature integrates the non-constant basis functions to ~0.
    np.testing.assert_allclose(sh.sh_basis(p)[:, 1:].mean(axis=0), 0.0, atol=2e-3)
    with pytest.raises(ValueError):
        sh.fibonacci_sphere(0)


# --------------------------------------------------------------------------
# Equirectangular


def test_equirect_directions_convention():
    d = sh.equirect_directions(3, 5)
    assert d.shape == (3, 5, 3) and d.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(d[1, 2], [1.0, 0.0, 0.0], atol=1e-12)  # centre looks along +X
    assert np.all(d[0, :, 2] > 0.8) and np.all(d[2, :, 2] < -0.8)  # row 0 is the zenith side
    assert d[1, 3, 1] < 0 and d[1, 1, 1] > 0  # u increasing turns towards −Y
    assert d[1, 0, 0] < 0 and d[1, 4, 0] < 0  # the edges look backwards (−X)


def test_equirect_directions_match_blender_inverse():
    # Blender's direction_to_equirectangular: u = (atan2(y, x) − π)/(−2π),
    # v = (acos(z) − π/2)/(−π) + 1/2 measured from the bottom.
    h, w = 37, 74
    d = sh.equirect_directions(h, w)
    u = (np.arctan2(d[..., 1], d[..., 0]) - np.pi) / (-2.0 * np.pi)
    v = (np.arccos(np.clip(d[..., 2], -1, 1)) - np.pi / 2) / (-np.pi) + 0.5
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    np.testing.assert_allclose(np.mod(u, 1.0), (cols + 0.5) / w, atol=1e-12)
    np.testing.assert_allclose(1.0 - v, (rows + 0.5) / h, atol=1e-12)


def test_equirect_solid_angles():
    h, w = 16, 32
    sa = sh.equirect_solid_angles(h, w)
    assert sa.shape == (h, w)
    assert sa.sum() == pytest.approx(4.0 * np.pi, rel=1e-12)
    for row in (0, 5, 15):
        top = np.pi / 2 - row * np.pi / h
        val, _ = integrate.quad(np.cos, top - np.pi / h, top)
        assert sa[row, 3] == pytest.approx(val * 2.0 * np.pi / w, rel=1e-10)


def _band_limited_coeffs(seed, channels=None):
    rng = np.random.default_rng(seed)
    shape = (9,) if channels is None else (9, channels)
    return rng.normal(size=shape)


def test_project_equirect_recovers_band_limited():
    c = _band_limited_coeffs(RNG_SEED, channels=3)
    dirs = sh.equirect_directions(256, 512)
    img = (sh.sh_basis(dirs) @ c).astype(np.float32)
    np.testing.assert_allclose(sh.project_equirect(img), c, atol=2e-4)
    mono = sh.project_equirect(img[..., 1])
    assert mono.shape == (9,)
    np.testing.assert_allclose(mono, c[:, 1], atol=2e-4)


def test_project_equirect_constant():
    radiance = 2.5
    c = sh.project_equirect(np.full((64, 128), radiance))
    # ∫ L Y0 dΩ = L · 0.282095 · 4π (= L·√(4π) with the exact Y0 = 1/√(4π)).
    assert c[0] == pytest.approx(radiance * 0.282095 * 4.0 * np.pi, rel=1e-9)
    assert c[0] == pytest.approx(radiance * np.sqrt(4.0 * np.pi), rel=1e-5)
    np.testing.assert_allclose(c[1:], 0.0, atol=1e-3 * radiance)


def test_project_equirect_rejects_bad_input():
    img = np.ones((8, 16))
    img[3, 4] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        sh.project_equirect(img)
    with pytest.raises(ValueError):
        sh.project_equirect(np.ones(16))


# --------------------------------------------------------------------------
# Cube maps


def _khronos_select(r):
    """Forward OpenGL cube-map selection (spec table): GL direction → (face, s, t)."""
    ax = int(np.argmax(np.abs(r)))
    rx, ry, rz = r
    if ax == 0:
        face, sc, tc, ma = ("+X", -rz, -ry, rx) if rx > 0 else ("-X", rz, -ry, rx)
    elif ax == 1:
        face, sc, tc, ma = ("+Y", rx, rz, ry) if ry > 0 else ("-Y", rx, -rz, ry)
    else:
        face, sc, tc, ma = ("+Z", rx, -ry, rz) if rz > 0 else ("-Z", -rx, -ry, rz)
    return face, 0.5 * (sc / abs(ma) + 1.0), 0.5 * (tc / abs(ma) + 1.0)


def test_gl_to_world_default_is_right_handed_as_specified():
    m = sh.GL_TO_WORLD
    np.testing.assert_array_equal(m, GL_TO_WORLD_HAND)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(m @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_allclose(m @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(m @ [0, 0, -1], [0, 1, 0])


def test_cubemap_texels_follow_khronos_table():
    n = 7
    dirs = sh.cubemap_directions(n)
    assert set(dirs) == set(sh.CUBE_FACES)
    rng = np.random.default_rng(RNG_SEED)
    for face, d in dirs.items():
        assert d.shape == (n, n, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
        for row, col in rng.integers(0, n, size=(10, 2)):
            gl = GL_TO_WORLD_HAND.T @ d[row, col]
            got_face, s, t = _khronos_select(gl)
            assert got_face == face
            assert s == pytest.approx((col + 0.5) / n)
            assert t == pytest.approx((row + 0.5) / n)


def test_cubemap_specific_texels():
    d = sh.cubemap_directions(3)
    np.testing.assert_allclose(d["+X"][1, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d["+Y"][1, 1], [0, 0, 1], atol=1e-12)   # GL up = world up
    np.testing.assert_allclose(d["-Z"][1, 1], [0, 1, 0], atol=1e-12)   # GL forward = world +Y
    np.testing.assert_allclose(d["+Z"][1, 1], [0, -1, 0], atol=1e-12)
    # N = 2, +X face, texel (0, 0): sc = tc = −1/2, GL (1, 1/2, 1/2) → world (1, −1/2, 1/2).
    corner = sh.cubemap_directions(2)["+X"][0, 0]
    np.testing.assert_allclose(corner, np.array([1, -0.5, 0.5]) / np.sqrt(1.5), atol=1e-12)
    # Identity frame: the GL directions themselves.
    np.testing.assert_allclose(sh.cubemap_directions(3, np.eye(3))["-Z"][1, 1], [0, 0, -1])


def test_cubemap_solid_angles():
    n = 6
    sa = sh.cubemap_solid_angles(n)
    assert sa.shape == (n, n)
    assert 6.0 * sa.sum() == pytest.approx(4.0 * np.pi, rel=1e-12)
    edges = 2.0 * np.arange(n + 1) / n - 1.0
    for i, j in [(0, 0), (2, 3), (5, 1)]:
        val, _ = integrate.dblquad(lambda b, a: (1.0 + a * a + b * b) ** -1.5,
                                   edges[i], edges[i + 1], edges[j], edges[j + 1],
                                   epsabs=1e-13, epsrel=1e-11)
        assert sa[i, j] == pytest.approx(val, rel=1e-9)


def _hand_faces(n, fn):
    """Render fn(world dirs) into cube faces using the inverse of the Khronos
    table and the hand-written default frame."""
    centres = 2.0 * (np.arange(n) + 0.5) / n - 1.0
    tc, sc = np.meshgrid(centres, centres, indexing="ij")
    one = np.ones_like(sc)
    gl = {"+X": (one, -tc, -sc), "-X": (-one, -tc, sc), "+Y": (sc, one, tc),
          "-Y": (sc, -one, -tc), "+Z": (sc, -tc, one), "-Z": (-sc, -tc, -one)}
    faces = {}
    for name, comps in gl.items():
        g = np.stack(comps, axis=-1)
        g /= np.linalg.norm(g, axis=-1, keepdims=True)
        world = np.stack([g[..., 0], -g[..., 2], g[..., 1]], axis=-1)
        faces[name] = fn(world)
    return faces


def test_project_cubemap_recovers_band_limited():
    c = _band_limited_coeffs(RNG_SEED + 1, channels=3)
    faces = _hand_faces(96, lambda d: sh.sh_basis(d) @ c)
    np.testing.assert_allclose(sh.project_cubemap(faces), c, atol=2e-4)
    mono = sh.project_cubemap({k: v[..., 0] for k, v in faces.items()})
    assert mono.shape == (9,)
    np.testing.assert_allclose(mono, c[:, 0], atol=2e-4)
    # Same faces read in the GL frame itself (identity): the lighting seen is
    # L(M ω), i.e. L rotated by Mᵀ.
    c_gl = sh.project_cubemap(faces, gl_to_world=np.eye(3))
    np.testing.assert_allclose(c_gl, sh.rotate_sh(c, GL_TO_WORLD_HAND.T), atol=2e-4)


def test_project_cubemap_constant_and_bad_input():
    faces = {k: np.full((16, 16), 3.0) for k in sh.CUBE_FACES}
    c = sh.project_cubemap(faces)
    assert c[0] == pytest.approx(3.0 * 0.282095 * 4.0 * np.pi, rel=1e-9)
    np.testing.assert_allclose(c[1:], 0.0, atol=1e-9)  # the cube is symmetric
    with pytest.raises(ValueError, match="keys"):
        sh.project_cubemap({k: v for k, v in faces.items() if k != "-Y"})
    with pytest.raises(ValueError, match="same shape"):
        sh.project_cubemap({**faces, "+Z": np.ones((8, 8))})
    with pytest.raises(ValueError, match="orthogonal"):
        sh.project_cubemap(faces, gl_to_world=2.0 * np.eye(3))
    bad = {**faces, "-X": faces["-X"].copy()}
    bad["-X"][0, 0] = np.inf
    with pytest.raises(InputError, match="-X"):
        sh.project_cubemap(bad)


# --------------------------------------------------------------------------
# Rotation


def _rotations(k, seed):
    return Rotation.random(k, random_state=seed).as_matrix()


def test_rotation_invariance_of_radiance():
    rng = np.random.default_rng(RNG_SEED)
    dirs = _random_dirs(200, RNG_SEED + 2)
    for r in _rotations(10, RNG_SEED):
        c = rng.normal(size=(9, 3))
        lhs = sh.eval_radiance(sh.rotate_sh(c, r), dirs @ r.T)
        np.testing.assert_allclose(lhs, sh.eval_radiance(c, dirs), atol=1e-10)
        # Orthogonal only to the 6-digit accuracy of the SPEC's basis constants.
        m = sh.sh_rotation_matrix(r)
        np.testing.assert_allclose(m.T @ m, np.eye(9), atol=1e-5)


def test_rotation_composition():
    r1, r2 = _rotations(2, RNG_SEED + 3)
    np.testing.assert_allclose(sh.sh_rotation_matrix(r1 @ r2),
                               sh.sh_rotation_matrix(r1) @ sh.sh_rotation_matrix(r2),
                               atol=1e-10)
    np.testing.assert_allclose(sh.sh_rotation_matrix(np.eye(3)), np.eye(9), atol=1e-12)


def test_rotation_analytic_cases():
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    x_lobe = np.eye(9)[3]
    np.testing.assert_allclose(sh.rotate_sh(x_lobe, rz90), np.eye(9)[1], atol=1e-12)
    # +90° about X sends +Z to −Y: a z-lobe becomes a −y-lobe.
    rx90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(sh.rotate_sh(np.eye(9)[2], rx90), -np.eye(9)[1], atol=1e-12)
    # 90° about Z turns x² − y² into y² − x² and xy into −xy.
    np.testing.assert_allclose(sh.rotate_sh(np.eye(9)[8], rz90), -np.eye(9)[8], atol=1e-12)
    np.testing.assert_allclose(sh.rotate_sh(np.eye(9)[4], rz90), -np.eye(9)[4], atol=1e-12)


@pytest.mark.parametrize("bad", [np.diag([1.0, 1.0, -1.0]), 2.0 * np.eye(3), np.eye(2),
                                 np.full((3, 3), np.nan),
                                 np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]])])
def test_rotation_rejects_non_rotations(bad):
    with pytest.raises(ValueError):
        sh.sh_rotation_matrix(bad)


# --------------------------------------------------------------------------
# Evaluation


def test_eval_radiance_shapes():
    c = _band_limited_coeffs(5, channels=3)
    d = _random_dirs(12, 6).reshape(3, 4, 3)
    assert sh.eval_radiance(c, d).shape == (3, 4, 3)
    assert sh.eval_radiance(c[:, 0], d).shape == (3, 4)
    with pytest.raises(ValueError):
        sh.eval_radiance(np.ones(8), d)


def test_irradiance_vs_brute_force():
    c = np.array([1.0, 0.3, 0.5, -0.2, 0.1, -0.15, 0.2, 0.05, -0.1])
    h, w = 600, 1200
    dirs = sh.equirect_directions(h, w).reshape(-1, 3)
    wts = sh.equirect_solid_angles(h, w).reshape(-1)
    radiance = sh.sh_basis(dirs) @ c
    normals = np.vstack([[0, 0, 1.0], [1.0, 0, 0], _random_dirs(5, RNG_SEED + 4)])
    brute = np.array([(radiance * np.maximum(0.0, dirs @ n) * wts).sum() / np.pi
                      for n in normals])
    np.testing.assert_allclose(sh.eval_irradiance(c, normals), brute, atol=1e-4)
    rgb = np.stack([c, 2 * c, -c], axis=1)
    np.testing.assert_allclose(sh.eval_irradiance(rgb, normals),
                               brute[:, None] * [1.0, 2.0, -1.0], atol=3e-4)


def test_convolve_cosine_bands():
    c = np.arange(1.0, 10.0)
    expected = c * np.array([1, 2 / 3, 2 / 3, 2 / 3, 1 / 4, 1 / 4, 1 / 4, 1 / 4, 1 / 4])
    np.testing.assert_allclose(sh.convolve_cosine(c), expected)
    np.testing.assert_allclose(sh.convolve_cosine(np.stack([c, c], 1)), np.stack([expected] * 2, 1))


# --------------------------------------------------------------------------
# Luminance


def test_luminance():
    grey = _band_limited_coeffs(7)
    np.testing.assert_allclose(sh.luminance(np.stack([grey] * 3, axis=1)), grey, atol=1e-12)
    red = np.zeros((9, 3))
    red[:, 0] = grey
    np.testing.assert_allclose(sh.luminance(red), 0.2126 * grey)
    np.testing.assert_allclose(sh.RGB_TO_LUMA, [0.2126, 0.7152, 0.0722])
    with pytest.raises(ValueError):
        sh.luminance(grey)


# --------------------------------------------------------------------------
# Windowing


@pytest.fixture(scope="module")
def dense_basis():
    return sh.sh_basis(_dense_equirect_dirs())


def _sun_lighting():
    s = np.array([0.3, -0.5, 0.8])
    s /= np.linalg.norm(s)
    d = sh.equirect_directions(128, 256)
    img = 0.1 + 500.0 * np.exp((d @ s - 1.0) / 0.005)
    return sh.project_equirect(img)


def test_window_family():
    np.testing.assert_allclose(sh.window_factors(0.0), [1, 1, 1])
    np.testing.assert_allclose(sh.window_factors(0.5), [1, 0.5, 0], atol=1e-15)
    np.testing.assert_allclose(sh.window_factors(1.0), [1, 0, 0], atol=1e-15)
    f = sh.window_factors(np.linspace(0, 1, 101))
    assert np.all(f[:, 0] == 1.0)
    assert np.all(np.diff(f, axis=0) <= 0.0)
    with pytest.raises(ValueError):
        sh.window_factors(1.5)


def test_sun_lighting_gets_windowed(dense_basis):
    c = _sun_lighting()
    assert (dense_basis @ c).min() < -0.2 * c[0] * 0.282095  # rings well below zero
    cw, info = sh.window_lighting(c)
    assert info.min_before < 0.0 and info.min_after >= 0.0
    assert 0.0 < info.strength < 1.0
    assert info.factors[0] == 1.0 and np.all(info.factors[1:] < 1.0)
    np.testing.assert_allclose(cw, c * info.factors[sh.SH_BAND])
    mean = c[0] * 0.282095
    assert (dense_basis @ cw).min() >= -1e-3 * mean
    # The weakest: a slightly weaker window fails on the module's grid ...
    grid = sh.fibonacci_sphere(sh.WINDOW_GRID_SIZE)
    weaker = sh.apply_window(c, sh.window_factors(info.strength - 1e-6))
    assert (sh.sh_basis(grid) @ weaker).min() < 0.0
    # ... and a 3 % weaker one is clearly negative on the independent dense grid.
    weaker = sh.apply_window(c, sh.window_factors(0.97 * info.strength))
    assert (dense_basis @ weaker).min() < -1e-3 * mean
    record = info.as_dict()
    assert record["strength"] == info.strength and len(record["factors"]) == 3


def test_window_random_lightings(dense_basis):
    rng = np.random.default_rng(RNG_SEED + 5)
    grid_basis = sh.sh_basis(sh.fibonacci_sphere(sh.WINDOW_GRID_SIZE))
    windowed = 0
    for _ in range(20):
        c = rng.normal(size=9) * 0.4
        c[0] = abs(c[0]) + 0.2
        cw, info = sh.window_lighting(c)
        mean = c[0] * 0.282095
        assert (dense_basis @ cw).min() >= -2e-3 * mean
        assert (grid_basis @ cw).min() >= 0.0
        if info.strength > 0.0:
            windowed += 1
            weaker = sh.apply_window(c, sh.window_factors(info.strength * (1 - 1e-7)))
            assert (grid_basis @ weaker).min() < 0.0
    assert windowed >= 10


def test_window_leaves_non_negative_lighting(dense_basis):
    c = np.array([1.0, 0.1, -0.2, 0.1, 0.05, 0.0, 0.02, 0.0, 0.03])
    assert (dense_basis @ c).min() > 0.0
    cw, info = sh.window_lighting(c)
    np.testing.assert_array_equal(cw, c)
    np.testing.assert_array_equal(info.factors, [1.0, 1.0, 1.0])
    assert info.strength == 0.0 and info.min_before == info.min_after > 0.0


def test_window_custom_grid():
    c = _sun_lighting()
    grid = _random_dirs(20000, RNG_SEED + 6)
    cw, info = sh.window_lighting(c, grid=grid)
    assert (sh.sh_basis(grid) @ cw).min() >= 0.0
    assert info.strength > 0.0


@pytest.mark.parametrize("c0", [0.0, -1.0])
def test_window_rejects_non_positive_mean(c0):
    c = np.zeros(9)
    c[0], c[2] = c0, 0.5
    with pytest.raises(InputError, match="positive mean"):
        sh.window_lighting(c)


def test_window_rejects_rgb_and_nan():
    with pytest.raises(ValueError):
        sh.window_lighting(np.ones((9, 3)))
    c = np.ones(9)
    c[4] = np.nan
    with pytest.raises(InputError):
        sh.window_lighting(c)

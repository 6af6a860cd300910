"""Scene randomisation (paper 3.5), light sources, KTX reading, wood texture."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from datagen import ktx, lighting
from datagen import scene as scene_mod
from datagen.scene import random_scene
from datagen.wood import bake_object_texture, random_wood, wood_albedo
from renderer.errors import InputError
from renderer.sh import (
    equirect_directions,
    fibonacci_sphere,
    project_equirect,
    sh_basis,
)


@pytest.fixture(scope="module")
def sources():
    # Two synthetic sources: the scene tests do not need the real maps.
    return [lighting.LightSource("test/a", "equirect", "-", (1.0, 0.3, 0.5, 0.1, 0, 0, 0.1, 0, 0)),
            lighting.LightSource("test/b", "equirect", "-", (2.0, -0.5, 0.9, 0.4, 0.3, 0, -0.4, 0.2, 0.1))]


def test_random_scenes_follow_the_paper(sources):
    grid = fibonacci_sphere(4096)
    for seed in range(6):
        sc = random_scene(np.random.default_rng(seed), sources, seed=seed)
        assert 2 <= len(sc.objects) <= 4
        eye = np.array(sc.camera.eye)
        for (lo, hi), v in zip(scene_mod.CAMERA_BOX_MM, eye):
            assert lo <= v <= hi
        assert 46.0 <= sc.camera.fov_y_deg <= 48.0
        pose = sc.camera.pose()
        fwd = -pose[:3, 2]
        # looks at the origin with zero roll: the optical axis passes through 0, camera x is horizontal
        assert np.linalg.norm(np.cross(fwd, -eye / np.linalg.norm(eye))) < 1e-9
        assert abs(pose[2, 0]) < 1e-12
        boxes = [o.bbox for o in sc.objects]
        for k, (lo, hi) in enumerate(boxes):
            assert abs(lo[2]) < 1e-3                               # stands on the floor
            assert scene_mod.SIZE_RANGE_MM[0] - 1e-3 <= np.max(hi - lo) <= scene_mod.SIZE_RANGE_MM[1] + 1e-3
            for lo2, hi2 in boxes[k + 1:]:                          # no overlapping bounding boxes
                assert hi[0] <= lo2[0] or hi2[0] <= lo[0] or hi[1] <= lo2[1] or hi2[1] <= lo[1]
        dist = [np.linalg.norm(0.5 * (lo + hi) - eye) for lo, hi in boxes]
        assert sc.foreground == int(np.argmin(dist))
        f = sc.floor
        assert 0.3 <= f.material.albedo[0] <= 0.5 and len(set(f.material.albedo)) == 1
        assert 0 <= len(f.patches) <= 3
        for o in sc.objects + [p for p in f.patches]:
            m = o.material
            assert m.wood is not None and m.texture is not None
            assert 0.0 < m.alpha <= 1.0
        # windowed lighting is non-negative on a dense grid
        assert (sh_basis(grid) @ sc.lighting.sh).min() >= -1e-9
        assert 1 <= len(sc.lighting.components) <= 3


def test_same_seed_same_scene(sources):
    a = random_scene(np.random.default_rng(99), sources, seed=99)
    b = random_scene(np.random.default_rng(99), sources, seed=99)
    assert a.as_dict() == b.as_dict()
    for oa, ob in zip(a.objects, b.objects):
        np.testing.assert_array_equal(oa.vertices, ob.vertices)
    c = random_scene(np.random.default_rng(100), sources, seed=100)
    assert c.as_dict() != a.as_dict()


def test_cap_sh_matches_numerical_projection():
    d = np.array([0.3, -0.5, 0.8])
    d /= np.linalg.norm(d)
    half = math.radians(25.0)
    h, w = 400, 800
    dirs = equirect_directions(h, w)
    img = (dirs @ d > math.cos(half)).astype(np.float64) * 3.0
    np.testing.assert_allclose(lighting.cap_sh(d, half, 3.0), project_equirect(img), atol=2e-3)


def test_random_lighting_is_a_normalised_windowed_combination(sources):
    rng = np.random.default_rng(5)
    for _ in range(20):
        L = lighting.random_lighting(rng, sources)
        weights = [c["weight"] for c in L.components]
        assert abs(sum(weights) - 1.0) < 1e-9
        irr = float(lighting.FLOOR_DENOMINATOR @ L.sh_unwindowed)
        lo, hi = lighting.EXPOSURE_RANGE
        # every component has unit floor irradiance before its tilt (≤ 20°), so the sum is about the exposure
        assert 0.5 * lo < irr < 1.5 * hi
        f = np.array(L.window["factors"])
        np.testing.assert_allclose(L.sh, L.sh_unwindowed * f[[0, 1, 1, 1, 2, 2, 2, 2, 2]], rtol=1e-12)


def _ktx_bytes(faces_u32: list[np.ndarray]) -> bytes:
    n = faces_u32[0].shape[0]
    header = ktx.KTX1_IDENTIFIER + struct.pack("<13I", 0x04030201, 0x8C3B, 1, 0x1907, 0x8C3A, 0x1907,
                                               n, n, 0, 0, 6, 1, 0)
    body = b"".join(struct.pack("<I", n * n * 4) + f.astype("<u4").tobytes() for f in faces_u32[:1])
    body += b"".join(f.astype("<u4").tobytes() for f in faces_u32[1:])
    return header + body


def test_ktx_r11g11b10f_decoding(tmp_path):
    # Hand-encoded texels: 1.0 (exp 15, mantissa 0), 0.5 (exp 14), 3.0 (exp 16, mantissa 1/2).
    one11, half11, three11 = 15 << 6, 14 << 6, (16 << 6) | 32
    one10, two10 = 15 << 5, 16 << 5
    texel = one11 | (half11 << 11) | (one10 << 22)
    texel2 = three11 | (one11 << 11) | (two10 << 22)
    faces = [np.full((2, 2), texel if k % 2 == 0 else texel2, np.uint32) for k in range(6)]
    p = tmp_path / "cube.ktx"
    p.write_bytes(_ktx_bytes(faces))
    out = ktx.read_ktx_cubemap(p)
    np.testing.assert_array_equal(out["+X"][0, 0], [1.0, 0.5, 1.0])
    np.testing.assert_array_equal(out["-X"][1, 1], [3.0, 1.0, 2.0])
    p.write_bytes(_ktx_bytes(faces)[:120])
    with pytest.raises(InputError, match="truncated"):
        ktx.read_ktx_cubemap(p)
    p.write_bytes(b"not a ktx file at all" * 10)
    with pytest.raises(InputError, match="not a KTX"):
        ktx.read_ktx_cubemap(p)


def test_open3d_skyboxes_decode_with_the_sky_up():
    boxes = lighting.open3d_skyboxes()
    if not boxes:
        pytest.skip("open3d ships no sky boxes here")
    assert len(boxes) == 9
    faces = ktx.read_ktx_cubemap(boxes[0])
    # GL +Y (world up) brighter than GL −Y (the ground) in a daylight sky box
    assert np.median(faces["+Y"]) > np.median(faces["-Y"])


def test_hdri_folder_errors(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no readable environment maps"):
        lighting.load_sources([empty], builtin=False, use_cache=False)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.exr").write_bytes(b"\x76\x2f\x31\x01garbage")
    with pytest.raises(InputError, match="broken.exr"):
        lighting.load_sources([bad], builtin=False, use_cache=False)
    with pytest.raises(InputError, match="not a folder"):
        lighting.load_sources([tmp_path / "missing"], builtin=False, use_cache=False)


def test_hdri_folder_projection_and_cache(tmp_path, monkeypatch):
    from renderer.image_io import write_image
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    folder = tmp_path / "maps"
    folder.mkdir()
    dirs = equirect_directions(32, 64)
    img = np.repeat((1.0 + dirs[..., 2:3] ** 2).astype(np.float32), 3, axis=2)
    write_image(folder / "sky.exr", img)
    srcs = lighting.load_sources([folder], builtin=False)
    assert [s.name for s in srcs] == [f"hdri/{folder.name}/sky"]
    np.testing.assert_allclose(srcs[0].sh, project_equirect(img[..., 0]), rtol=1e-5, atol=1e-6)
    assert len(list((tmp_path / "cache" / "sh").glob("*.json"))) == 1
    # second call is served from the cache (the file is not read again)
    monkeypatch.setattr(lighting, "_project_file", lambda *a: (_ for _ in ()).throw(AssertionError("re-read")))
    assert lighting.load_sources([folder], builtin=False)[0].sh == srcs[0].sh


def test_wood_texture_is_saturated_solid_and_bakes_faithfully():
    rng = np.random.default_rng(3)
    params = random_wood(rng)
    for col in (params.colour_a, params.colour_b):
        c = np.array(col)
        assert c.max() > 0 and (c.max() - c.min()) / c.max() > 0.5   # saturated
    pts = rng.uniform(-0.5, 0.5, size=(2000, 3))
    direct = wood_albedo(pts, params)
    assert direct.min() >= 0 and direct.max() < 1
    grid = bake_object_texture(params, np.array([-0.5] * 3) * 300, np.array([0.5] * 3) * 300)
    looked_up = grid.lookup(pts * 300)
    # trilinear lookup of the baked grid agrees with direct evaluation in most points
    err = np.abs(looked_up - direct).max(axis=1)
    assert np.median(err) < 0.03


def test_texture_grid_lookup_is_trilinear_interpolation():
    """The packed-corner lookup equals scipy's regular-grid linear interpolation (3-D and 2-D)."""
    from scipy.interpolate import RegularGridInterpolator

    from datagen.wood import TextureGrid
    rng = np.random.default_rng(0)
    for shape in ((5, 6, 7), (5, 6, 1)):
        v = rng.random(shape + (3,)).astype(np.float32)
        lower, step = np.array([-10.0, 5.0, 0.0], np.float32), np.array([2.0, 3.0, 1.5], np.float32)
        grid = TextureGrid(v, lower, step)
        hi = lower + step * (np.array(shape) - 1)
        pts = rng.uniform(lower, hi, size=(500, 3))
        axes = [lower[k] + step[k] * np.arange(shape[k]) for k in range(3) if shape[k] > 1]
        q = pts[:, :len(axes)]
        ref = np.stack([RegularGridInterpolator(axes, v[..., k].reshape([len(a) for a in axes]))(q)
                        for k in range(3)], -1)
        np.testing.assert_allclose(grid.lookup(pts), ref, atol=1e-5)
        # outside the grid: clamped to the nearest face
        np.testing.assert_allclose(grid.lookup((lower - 100.0)[None]), v[0, 0, 0][None], atol=1e-6)

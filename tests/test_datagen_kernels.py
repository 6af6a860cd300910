"""The path tracer's compiled kernels (``datagen/kernels.py``, ``surface_kernels.py``) against the
numpy reference forms of the same work, on the same random numbers: the
material of ``datagen.brdf``, the textures of ``datagen.wood`` and, for a
whole scattering step, the numpy form the tracer used up to generator 1.0
(written out below).  The kernels compute in float64 and the numpy forms in
float32, so they agree to float32 rounding, not bit for bit; a lobe choice
whose uniform lies within rounding of the Fresnel weight may go either way."""
from __future__ import annotations

import math

import numpy as np
import pytest

from datagen import brdf, kernels, surface_kernels
from datagen.geometry import FLOOR, OBJECT, SURFACE_EPSILON_MM
from datagen.lighting import load_sources
from datagen.rows import norm3
from datagen.scene import random_scene
from datagen.tracer import PathTracer, RenderSettings
from datagen.wood import bake_object_texture, bake_patch_texture, random_wood

RNG = np.random.default_rng(11)
F32 = np.float32


def views(m: int) -> np.ndarray:
    v = RNG.standard_normal((m, 3)).astype(F32)
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.maximum(v[:, 2], 1e-3)
    v[:50] = (0.0, 0.0, 1.0)                # normal incidence: the degenerate tangent
    return v


def worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64)))) if len(a) else 0.0


def agree(a: np.ndarray, b: np.ndarray, top: float) -> None:
    """a and b agree to float32 rounding: per row, the median error is an ulp or two, 99.9 % are
    within 3e-5, and none is off by more than ``top`` (where the sampling is ill-conditioned:
    grazing views of low-α lobes, whose float32 and float64 forms differ from each other as much)."""
    err = np.abs(a.astype(np.float64) - b.astype(np.float64)).reshape(len(a), -1).max(axis=1)
    assert np.median(err) < 3e-7 and np.quantile(err, 0.999) < 3e-5 and err.max() < top, (
        np.median(err), np.quantile(err, 0.999), err.max())


@pytest.mark.parametrize("alpha", [0.02, 0.1, 0.6, 1.0])
def test_visible_normal_sampling_is_the_numpy_form(alpha):
    m = 100_000
    wo, u = views(m), RNG.random((m, 3), dtype=F32)
    wi, w = surface_kernels.sample_ggx_vndf(wo, alpha, u, kernels.azimuth_trig(u))
    wi_ref, w_ref = brdf.sample_ggx_vndf(wo, F32(alpha), u[:, 1], u[:, 2])
    assert wi.dtype == w.dtype == F32
    agree(wi, wi_ref, top=2e-3)
    agree(w, w_ref, top=0.05)


def test_material_sampling_is_the_numpy_form():
    m = 200_000
    wo = views(m)
    albedo = RNG.random((m, 3), dtype=F32)
    alpha = RNG.uniform(0.02, 1.0, m).astype(F32)
    f0 = np.where(RNG.random(m) < 0.3, 0.0, RNG.uniform(0.02, 0.9, m)).astype(F32)
    u = RNG.random((m, 3), dtype=F32)
    wi, w = surface_kernels.sample_material(wo, albedo, alpha, f0, u, kernels.azimuth_trig(u))
    wi_ref, w_ref = brdf.sample_material(wo, albedo, alpha, f0, u)
    clear = np.abs(u[:, 0] - brdf.schlick(wo[:, 2], f0)) > 1e-5       # the lobe choice is not a coin toss
    assert clear.mean() > 0.999
    spec = u[:, 0] < brdf.schlick(wo[:, 2], f0)
    assert 0.05 < spec.mean() < 0.5                                  # both lobes are exercised
    agree(wi[clear], wi_ref[clear], top=2e-3)
    agree(w[clear], w_ref[clear], top=0.05)


def test_texture_lookup_is_trilinear_interpolation_of_the_grid():
    rng = np.random.default_rng(3)
    cube = bake_object_texture(random_wood(rng), np.array([-100.0, -80, 0]), np.array([120.0, 90, 150]), size=12)
    patch = bake_patch_texture(random_wood(rng), np.array([150.0, 90.0]), size=16)
    tables = surface_kernels.texture_tables([cube, patch])
    p3 = RNG.uniform(-140, 170, (50_000, 3)).astype(F32)              # inside the grid and beyond its faces
    p2 = np.zeros((50_000, 3), F32)
    p2[:, :2] = RNG.uniform(-200, 200, (50_000, 2))
    for k, (grid, p) in enumerate(((cube, p3), (patch, p2))):
        got, want = surface_kernels.texture_lookup(tables, k, p), grid.lookup(p)
        assert worst(got, want) < 1e-5, k
    # far beyond the grid the nearest face's value; no read outside the tables for any input
    far = np.array([[np.inf, 0, 0], [-np.inf, 0, 0], [3e38, -3e38, 3e38]], F32)
    assert worst(surface_kernels.texture_lookup(tables, 0, far), cube.lookup(far)) < 1e-5
    assert np.all(np.isnan(surface_kernels.texture_lookup(tables, 0, np.full((4, 3), np.nan, F32))))


def _patched_scene():
    """A training scene with textured and plain floor patches (the first such seed)."""
    sources = load_sources(builtin=False)
    for seed in range(200):
        scene = random_scene(np.random.default_rng(seed), sources, seed=seed)
        pts = scene.floor.patches
        if any(p.material.texture is not None for p in pts) and len(pts) >= 2:
            return scene
    raise AssertionError("no seed below 200 gives a scene with textured floor patches")


def _floor_material_ref(scene, p):
    """The floor material at points p (M, 3), numpy form of generator 1.0."""
    mat = scene.floor.material
    albedo = np.tile(np.asarray(mat.albedo, F32), (len(p), 1))
    alpha, f0 = np.full(len(p), mat.alpha, F32), np.full(len(p), mat.f0, F32)
    for patch in scene.floor.patches:
        ca, sa = math.cos(patch.angle), math.sin(patch.angle)
        dx, dy = p[:, 0] - F32(patch.centre[0]), p[:, 1] - F32(patch.centre[1])
        lu, lv = F32(ca) * dx + F32(sa) * dy, F32(ca) * dy - F32(sa) * dx
        inside = (np.abs(lu) < patch.half_size[0]) & (np.abs(lv) < patch.half_size[1])
        pm = patch.material
        if pm.texture is not None:
            local = np.stack([lu[inside], lv[inside], np.zeros(inside.sum(), F32)], -1)
            albedo[inside] = pm.texture.lookup(local)
        else:
            albedo[inside] = np.asarray(pm.albedo, F32)
        alpha[inside], f0[inside] = pm.alpha, pm.f0
    return albedo, alpha, f0


def test_floor_material_follows_the_patches():
    scene = _patched_scene()
    _, floor, patches, texs = surface_kernels.scene_tables(scene.objects, scene.floor)
    p = np.zeros((100_000, 3), F32)
    p[:, :2] = RNG.uniform(-700, 700, (len(p), 2))
    got, want = surface_kernels.floor_material(floor, patches, texs, p), _floor_material_ref(scene, p)
    for g, w in zip(got, want):
        assert worst(g, w) < 1e-5
    on_patch = want[1] != scene.floor.material.alpha
    assert 0.02 < on_patch.mean() < 0.98                              # points on and off the patches


def _scatter_ref(tracer, hits, rows, o, d, u):
    """Survivors (o, d, throughput) of scattering ``rows`` from a unit throughput: generator 1.0's numpy form."""
    scene, geom = tracer.scene, tracer.geom
    p = o[rows] + hits.t[rows][:, None] * d[rows]
    wo = -d[rows]
    floor = hits.kind[rows] == FLOOR
    out_o, out_d, out_w = np.zeros_like(p), np.zeros_like(p), np.zeros_like(p)
    alive = np.zeros(len(rows), bool)
    # floor: the local frame is the world frame
    pf = p[floor].copy()
    pf[:, 2] = 0.0
    wof = wo[floor].copy()
    wof[:, 2] = np.maximum(wof[:, 2], 1e-4)
    wi, w = brdf.sample_material(wof, *_floor_material_ref(scene, pf), u[floor])
    out_o[floor], out_d[floor], out_w[floor], alive[floor] = pf, wi, w, wi[:, 2] > 0
    # objects: interpolated normals, two-sided, tangent frames
    ob = ~floor
    r = rows[ob]
    f = geom.faces[hits.face[r]]
    uv = hits.uv[r]
    nv = geom.normals
    n = (1 - uv[:, :1] - uv[:, 1:]) * nv[f[:, 0]] + uv[:, :1] * nv[f[:, 1]] + uv[:, 1:] * nv[f[:, 2]]
    length = norm3(n)[:, None]
    ng = hits.ng[r].copy()
    ns = np.where(length > 1e-6, n / np.maximum(length, 1e-6), ng).astype(F32)
    wob = wo[ob]
    flip = np.einsum("ij,ij->i", ng, wob) < 0
    ng[flip], ns[flip] = -ng[flip], -ns[flip]
    bad = np.einsum("ij,ij->i", ns, wob) <= 1e-4
    ns[bad] = ng[bad]
    albedo = np.zeros((len(r), 3), F32)
    for k, obj in enumerate(scene.objects):
        sel = hits.obj[r] == k
        tex = obj.material.texture
        albedo[sel] = tex.lookup(p[ob][sel]) if tex is not None else obj.material.albedo
    alpha = np.array([o_.material.alpha for o_ in scene.objects], F32)[hits.obj[r]]
    f0 = np.array([o_.material.f0 for o_ in scene.objects], F32)[hits.obj[r]]
    t, b = brdf.tangent_frames(ns)
    wo_l = brdf.to_local(wob, t, b, ns)
    wo_l[:, 2] = np.maximum(wo_l[:, 2], 1e-4)
    wi_l, w = brdf.sample_material(wo_l, albedo, alpha, f0, u[ob])
    wi = brdf.to_world(wi_l, t, b, ns)
    out_o[ob] = p[ob] + F32(SURFACE_EPSILON_MM) * ng
    out_d[ob], out_w[ob] = wi, w
    alive[ob] = (np.einsum("ij,ij->i", ng, wi) > 0) & (w.max(axis=1) > 0)
    keep = np.concatenate([np.flatnonzero(alive & floor), np.flatnonzero(alive & ~floor)])   # floor first
    return out_o[keep], out_d[keep], out_w[keep], keep


def test_a_scattering_step_is_generator_1_0s():
    scene = _patched_scene()
    tracer = PathTracer(scene, RenderSettings(96, 96, 8), seed=1)
    _, o, d = tracer._camera(0)
    o = np.ascontiguousarray(o)
    hits = tracer._intersect("all", o, d, True)
    rows = np.flatnonzero(hits.kind != 0)
    assert (hits.kind[rows] == OBJECT).mean() > 0.05 and (hits.kind[rows] == FLOOR).mean() > 0.3
    u = RNG.random((len(rows), 3), dtype=F32)
    got = tracer._scatter(hits, rows, o, d, u, thr=np.ones((len(rows), 3), F32))
    want = _scatter_ref(tracer, hits, rows, o, d, u)
    # survivors in generator 1.0's order: floor scatterings first, then object ones, each in row order
    kinds = hits.kind[rows[got[3]]]
    assert np.all(np.diff(kinds) >= 0) and kinds[0] == FLOOR and kinds[-1] == OBJECT
    for k in (FLOOR, OBJECT):
        assert np.all(np.diff(got[3][kinds == k]) > 0)
    # the same survivors, give or take a lobe choice or a grazing direction decided within rounding
    got = tuple(x[np.argsort(got[3])] for x in got)
    want = tuple(x[np.argsort(want[3])] for x in want)
    same = np.intersect1d(got[3], want[3])
    assert len(same) > 0.999 * max(len(got[3]), len(want[3]))
    pos_got, pos_want = np.searchsorted(got[3], same), np.searchsorted(want[3], same)
    scale = (1000.0, 1.0, 1.0)          # origins (mm), directions, throughputs
    err = np.max([np.abs(got[k][pos_got].astype(np.float64) - want[k][pos_want]).max(axis=1) / scale[k]
                  for k in range(3)], axis=0)
    assert np.median(err) < 3e-7 and np.quantile(err, 0.999) < 3e-5
    assert np.mean(err > 1e-3) < 1e-3       # lobe choices within rounding of the Fresnel weight


def test_per_pixel_sums_use_the_renderers_sh_basis():
    # the kernels compile renderer.sh's formulas: a stale compiled copy would show here
    from renderer.sh import sh_basis_planar
    pixels, m = 50, 4000
    d = views(m)
    d[:, 2] *= np.where(RNG.random(m) < 0.5, -1, 1).astype(F32)
    thr = RNG.random((m, 3), dtype=F32)
    w = RNG.random(m, dtype=F32)
    y = sh_basis_planar(d).T.astype(np.float64)                       # (M, 9)
    tag = RNG.integers(0, 3 * pixels, m)
    sel = np.sort(RNG.choice(m, m // 2, replace=False))
    poly = np.zeros(9, F32)
    slot = np.zeros((pixels, 9))
    kernels.bin_light(slot, tag % pixels, sel, d, w, True, poly)
    want = np.zeros((pixels, 9))
    np.add.at(want, tag[sel] % pixels, w[sel, None] * y[sel])
    assert np.allclose(slot, want, rtol=1e-5, atol=1e-5)      # float32 reference basis
    slots = np.zeros((3, pixels, 27))
    kernels.bin_escaped(slots, sel, tag, pixels, d, thr, np.zeros(0, F32), True, poly, False)
    want = np.zeros((3, pixels, 27))
    np.add.at(want, (tag[sel] // pixels, tag[sel] % pixels),
              (y[sel, :, None] * thr[sel, None, :].astype(np.float64)).reshape(-1, 27))   # index 3 k + channel
    assert np.allclose(slots, want, rtol=1e-5, atol=1e-5)


def test_escaped_light_adds_reflection_paths_to_the_image_too():
    pixels, m = 20, 500
    d, thr = views(m), RNG.random((m, 3), dtype=F32)
    light = RNG.random(m, dtype=F32)
    tag = RNG.integers(0, 2 * pixels, m)              # category 1: camera -> floor -> foreground
    sel = np.arange(m)
    slots = np.zeros((2, pixels, 3))
    kernels.bin_escaped(slots, sel, tag, pixels, d, thr, light, False, np.zeros(9, F32), True)
    rad = thr.astype(np.float64) * light[:, None]
    image, reflection = np.zeros((pixels, 3)), np.zeros((pixels, 3))
    np.add.at(image, tag % pixels, rad)
    np.add.at(reflection, tag[tag >= pixels] - pixels, rad[tag >= pixels])
    assert np.allclose(slots[0], image) and np.allclose(slots[1], reflection)


def test_compiled_kernels_are_cached_under_the_hash_of_their_sources(monkeypatch, tmp_path):
    import os

    import numba

    from datagen import jit_cache
    if os.environ.get("NUMBA_CACHE_DIR"):
        pytest.skip("NUMBA_CACHE_DIR is set: the user's cache folder is used as it is")
    assert numba.config.CACHE_DIR.endswith(jit_cache.PREFIX + jit_cache.sources_digest())
    assert any(p.name == "sh.py" and p.parent.name == "renderer" for p in jit_cache.KERNEL_SOURCES)
    # an edit of any source names another folder
    copies = []
    for k, path in enumerate(jit_cache.KERNEL_SOURCES):
        copy = tmp_path / f"{k}.py"
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    monkeypatch.setattr(jit_cache, "KERNEL_SOURCES", tuple(copies))
    before = jit_cache.sources_digest()
    copies[2].write_text(copies[2].read_text().replace("0.282095", "0.282096"))
    assert jit_cache.sources_digest() != before


def test_every_cached_kernel_reads_and_writes_its_disk_cache_under_the_cross_process_lock():
    from numba.core.dispatcher import Dispatcher

    from datagen import jit_cache, kernels, surface_kernels
    from renderer import cone_kernels
    cached = [obj for mod in (kernels, surface_kernels, cone_kernels) for obj in vars(mod).values()
              if isinstance(obj, Dispatcher) and obj._cache.__class__.__name__ != "NullCache"]
    assert len(cached) >= 20
    assert all(type(d._cache) is jit_cache._locked_cache_class() for d in cached), \
        [d.py_func.__name__ for d in cached if type(d._cache) is not jit_cache._locked_cache_class()]


def test_the_cache_lock_is_exclusive_while_numba_saves_and_shared_while_it_loads(monkeypatch, tmp_path):
    """numba's index and data files are written under the exclusive lock, read under a shared one."""
    import fcntl
    import importlib.util
    import os

    import numba
    from numba.core import caching

    from datagen import jit_cache
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    source = tmp_path / "lockprobe_mod.py"
    source.write_text("from datagen.jit_cache import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    seen = []

    def lock_state(folder):
        fd = os.open(os.path.join(folder, jit_cache.LOCK_NAME), os.O_RDWR | os.O_CREAT)
        try:
            for name, flag in (("free", fcntl.LOCK_EX), ("shared", fcntl.LOCK_SH)):
                try:
                    fcntl.flock(fd, flag | fcntl.LOCK_NB)
                    fcntl.flock(fd, fcntl.LOCK_UN)
                    return name
                except BlockingIOError:
                    continue
            return "exclusive"
        finally:
            os.close(fd)

    real_save, real_load = caching.IndexDataCacheFile.save, caching.IndexDataCacheFile.load

    def save(self, key, data):
        seen.append(("save", lock_state(self._cache_path)))
        return real_save(self, key, data)

    def load(self, key):
        seen.append(("load", lock_state(self._cache_path)))
        return real_load(self, key)

    monkeypatch.setattr(caching.IndexDataCacheFile, "save", save)
    monkeypatch.setattr(caching.IndexDataCacheFile, "load", load)

    def fresh_module():
        spec = importlib.util.spec_from_file_location("lockprobe_mod", source)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    assert fresh_module().twice(21) == 42          # compiled and saved
    assert ("save", "exclusive") in seen and ("load", "shared") in seen
    seen.clear()
    again = fresh_module().twice
    assert again(4) == 8 and again.stats.cache_hits      # loaded from the disk cache, under the shared lock
    assert seen == [("load", "shared")]
    assert lock_state(again._cache.cache_path) == "free"

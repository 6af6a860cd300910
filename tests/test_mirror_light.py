"""The mirror image's floor light (renderer.prt.mirror_bounce_transfer, PRT Render's
``mirror_light`` and ``floor_bounce``): the reflection sign rule of the real SH, the mirror-bounce transfer of a
sphere standing on a mirror against brute-force Monte Carlo (own directions, analytic
sphere), and old graphs rendering as before."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from renderer import prt
from renderer.errors import InputError
from renderer.sh import SH_BAND, SH_COUNT, sh_basis

#: m of each index i = l(l+1)+m.
SH_M = np.array([0, -1, 0, 1, -2, -1, 0, 1, 2])


def test_reflection_sign_rule_of_the_real_sh():
    """``Y_lm(x, y, −z) = (−1)^(l+m) Y_lm(x, y, z)`` in renderer.sh's convention."""
    rng = np.random.default_rng(1)
    w = rng.normal(size=(500, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    sign = (-1.0) ** (SH_BAND + SH_M)
    np.testing.assert_allclose(sh_basis(w * [1.0, 1.0, -1.0]), sh_basis(w) * sign, atol=1e-12)
    assert list(sign) == [1, 1, -1, 1, 1, -1, 1, -1, 1]


def _sphere_hit(o: np.ndarray, d: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    """Does the ray o + t d (t > 0) meet the sphere: (K,) bool."""
    oc = o - centre
    b = np.einsum("kj,kj->k", oc, d)
    c = np.einsum("kj,kj->k", oc, oc) - r * r
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    return (disc > 0) & (-b + sq > 1e-6 * r)


def _brute_force(v: np.ndarray, n: np.ndarray, centre: np.ndarray, r: float, count: int, rng) -> np.ndarray:
    """``T^m`` (9,) of a point on the analytic sphere: own cosine-weighted directions."""
    u1, u2 = rng.random(count), rng.random(count)
    t = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    b = np.cross(n, t)
    st, ct, phi = np.sqrt(u1), np.sqrt(1.0 - u1), 2.0 * np.pi * u2
    d = (st * np.cos(phi))[:, None] * t + (st * np.sin(phi))[:, None] * b + ct[:, None] * n
    down = d[:, 2] < 0
    d = d[down]
    p = v + (v[2] / -d[:, 2])[:, None] * d                   # where it meets the floor z = 0
    refl = d * [1.0, 1.0, -1.0]
    free = ~_sphere_hit(p, refl, centre, r)
    return sh_basis(refl[free]).sum(axis=0) / count


def test_mirror_bounce_of_a_sphere_on_a_mirror_matches_brute_force():
    r = 40.0
    centre = np.array([0.0, 0.0, r])
    s = trimesh.creation.icosphere(2, radius=r)
    v = np.asarray(s.vertices) + centre
    normals = np.asarray(s.vertices) / r
    got = prt.mirror_bounce_transfer(v, s.faces, normals, samples=2048)
    assert got.shape == (len(v), SH_COUNT) and got.dtype == np.float32
    rng = np.random.default_rng(2)
    # A sky brighter overhead, from one side, and the floor's irradiance / pi of such a sky.
    c = np.array([1.0, 0.2, 0.6, -0.3, 0.05, 0.1, 0.2, -0.1, 0.05])
    picks = [int(np.argmin(np.abs(v[:, 2] - z) + 0.01 * np.abs(v[:, 0]))) for z in (3.0, 12.0, 25.0, 40.0, 55.0)]
    for i in picks:
        want = _brute_force(v[i], normals[i], centre, r, 120_000, rng)
        # the lattice estimate and the mesh's facets against the analytic sphere
        assert float(got[i] @ c) == pytest.approx(float(want @ c), abs=0.008), (i, v[i])
        np.testing.assert_allclose(got[i], want, atol=0.01)
    # Near the contact the reflected rays come back into the sphere; the equator sees the sky.
    bottom = int(np.argmin(v[:, 2]))
    assert abs(float(got[bottom, 0])) < 0.01
    equator = picks[3]
    assert float(got[equator, 0]) > 0.8 * 0.5 * 0.5 / math.sqrt(math.pi)
    # Only rays below the horizon: the top sees no floor.
    assert np.abs(got[int(np.argmax(v[:, 2]))]).max() < 1e-6


def test_prt_data_carries_the_mirror_bounce(tmp_path):
    from renderer import prt_cache
    s = trimesh.creation.icosphere(2, radius=30.0)
    v = np.asarray(s.vertices) + [0.0, 0.0, 30.0]
    kw = dict(cache_dir=tmp_path, vertex_samples=64, floor_samples=64, grid_size=12, refine_levels=1)
    first = prt_cache.precompute(v, s.faces, **kw)
    second = prt_cache.precompute(v, s.faces, **kw)
    assert second.from_cache and first.mirror.shape == (len(v), SH_COUNT)
    np.testing.assert_array_equal(second.mirror, first.mirror)
    assert prt.PRT_VERSION >= 4


def _render(graph, mode=None, bounce=None):
    from nodes.evaluate import Evaluator
    if mode is not None:
        graph.set_param("render", "mirror_light", mode)
    if bounce is not None:
        graph.set_param("render", "floor_bounce", bounce)
    out = Evaluator(graph).evaluate([("render", "rspec"), ("render", "rglossy"), ("render", "colour")])
    return [out[("render", k)] for k in ("rspec", "rglossy", "colour")]


def test_old_graphs_render_as_before_and_floor_light_brightens_the_mirror_image():
    from nodes.graph_file import dumps_graph, load_graph, loads_graph
    from renderer.realtime import LayerRenderer
    from resources import RESOURCES_DIR
    from pathlib import Path
    doc = json.loads(dumps_graph(load_graph(Path(RESOURCES_DIR) / "graphs" / "raw.json")))
    doc["nodes"]["render"]["version"] = 1
    doc["nodes"]["render"]["params"].pop("mirror_light", None)
    doc["nodes"]["render"]["params"].pop("floor_bounce", None)
    old = loads_graph(json.dumps(doc))
    assert old.node("render").params["mirror_light"] == "direct"
    assert old.node("render").params["floor_bounce"] == "lambertian"
    before = _render(old)
    direct = _render(old, "direct", "lambertian")
    floor = _render(old, "floor")
    mirror_bounce = _render(old, "direct", "mirror")
    for a, b in zip(before, direct):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(floor[2], before[2])            # the colour layer keeps its light
    seen = before[0][..., 0] > 0
    assert seen.sum() > 20
    assert floor[0][seen].mean() > 1.1 * before[0][seen].mean()
    assert floor[1].sum() > before[1].sum()
    # The colour layer's mirror bounce: only C changes, and it stays close to the Lambertian one.
    for a, b in zip(mirror_bounce[:2], before[:2]):
        np.testing.assert_array_equal(a, b)
    lit = before[2].sum(axis=-1) > 0
    assert not np.array_equal(mirror_bounce[2], before[2])
    assert mirror_bounce[2][lit].mean() == pytest.approx(before[2][lit].mean(), rel=0.2)
    from renderer.realtime_values import _check_floor_bounce, _check_mirror_light
    with pytest.raises(InputError, match="mirror_light"):
        _check_mirror_light("sky")
    with pytest.raises(InputError, match="floor_bounce"):
        _check_floor_bounce("glossy")
    assert LayerRenderer is not None


def test_mirror_rays_leave_the_transfer_and_bounce_unchanged():
    """Computing T^m casts extra rays but changes neither T nor T^b (PRT version 4 = version 3 there)."""
    s = trimesh.creation.icosphere(2, radius=30.0)
    v = np.asarray(s.vertices, np.float64) + [0.0, 0.0, 30.0]
    f = np.asarray(s.faces)
    field = prt.shadow_field(v, f, samples=64, grid_size=12, refine_levels=1)
    n = prt.vertex_normals(v, f)
    args = (prt._make_scene(v, f), v, n, 64)
    t1, b1 = prt._vertex_transfer(*args, np.random.default_rng(3), prt._epsilon(v), field)
    mirror = np.empty((len(v), SH_COUNT), np.float32)
    t2, b2 = prt._vertex_transfer(*args, np.random.default_rng(3), prt._epsilon(v), field, mirror=mirror)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(b1, b2)
    assert np.all(np.isfinite(mirror)) and mirror[:, 0].max() > 0.05

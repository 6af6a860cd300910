"""Several objects in one render (issue 16 item 2, :mod:`renderer.multi_object`).

Checked against independent truth: the analytic blocked cap of a sphere over
a plate, each object rendered alone (far apart they must not change each
other), the depth order of two objects on one camera ray, the precomputed
floor field against the ray-cast floor shadow of a raised object, and the
dataset's path tracer on multi-object scenes (tools/multi_object_check.py).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from renderer.camera import PhotoCamera
from renderer.errors import InputError
from renderer.multi_object import PlacedObject, check_scene, occlusion_transfer
from renderer.objects import Mesh
from renderer.placement import Placement
from renderer.realtime import LayerRenderer, prepare_object
from renderer.sh import SH_COUNT

pytestmark = [pytest.mark.gl]

ROOT = Path(__file__).resolve().parents[1]
Y0 = 0.28209479177387814
Y1 = 0.4886025119029199
LIGHT = np.array([1.0, 0.2, 0.6, 0.3, 0.05, 0.05, 0.1, 0.05, 0.02]) / Y0
CAMERA = PhotoCamera(fov_y_deg=50.0, height_mm=900.0, pitch_deg=30.0)
W, H = 256, 192


def _prepared(tm: trimesh.Trimesh, name: str, cache, albedo=(0.7, 0.7, 0.7), **prt):
    v = np.asarray(tm.vertices, np.float64)
    v = v - np.array([0.0, 0.0, v[:, 2].min()])
    mesh = Mesh(v, np.asarray(tm.faces), np.tile(albedo, (len(v), 1)), name=name)
    settings = dict(vertex_samples=128, floor_samples=512, grid_size=48)
    settings.update(prt)
    return prepare_object(mesh, cache_dir=cache, **settings)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("prt")


@pytest.fixture(scope="module")
def renderer():
    with LayerRenderer() as r:
        yield r


@pytest.fixture(scope="module")
def ball(cache):
    return _prepared(trimesh.creation.icosphere(subdivisions=3, radius=60.0), "ball", cache)


@pytest.fixture(scope="module")
def block(cache):
    return _prepared(trimesh.creation.box(extents=(100.0, 100.0, 160.0)), "block", cache)


def test_blocked_light_of_a_sphere_over_a_plate_is_the_analytic_cap(cache):
    # A plate on the floor, a sphere of radius R whose centre is D above the plate's centre.
    # (Their own PRT is not what is checked: a coarse one will do.)
    coarse = dict(vertex_samples=16, floor_samples=64, grid_size=16)
    plate_tm = trimesh.creation.box(extents=(300.0, 300.0, 10.0)).subdivide_to_size(12.0)
    plate = _prepared(plate_tm, "plate", cache, **coarse)
    sphere = _prepared(trimesh.creation.icosphere(subdivisions=4, radius=50.0), "sphere", cache, **coarse)
    R, D = 50.0, 150.0
    scene = (PlacedObject("plate", plate, Placement()),
             PlacedObject("sphere", sphere, Placement(z_mm=10.0 + D - R)))
    dt = occlusion_transfer(scene, 0, samples=400)
    v = np.asarray(plate.mesh.vertices)
    top = np.flatnonzero((np.abs(v[:, 2] - 10.0) < 1e-6) & (np.hypot(v[:, 0], v[:, 1]) < 13.0))
    assert len(top) >= 1
    sin2 = (R / D) ** 2
    cos_a = math.sqrt(1.0 - sin2)
    want0 = Y0 * sin2                                        # ∫cap Y_0 cosθ/π dω
    want2 = Y1 * 2.0 * (1.0 - cos_a ** 3) / 3.0              # ∫cap Y_1,0 cosθ/π dω (Y = Y1 z)
    got = dt[top].mean(axis=0)
    assert got[0] == pytest.approx(want0, rel=0.04)
    assert got[2] == pytest.approx(want2, rel=0.04)
    assert abs(got[1]) < 0.02 * want0 and abs(got[3]) < 0.02 * want0     # symmetric about the normal
    # The sphere is lit from below by nothing: no vertex loses light to the plate under it.
    assert occlusion_transfer(scene, 1) is None or np.abs(occlusion_transfer(scene, 1)).max() < 1e-3


def test_far_apart_objects_render_as_each_alone(renderer, ball, block):
    a = PlacedObject("ball", ball, Placement(x_mm=-700.0, y_mm=200.0))
    b = PlacedObject("block", block, Placement(x_mm=700.0, y_mm=200.0, yaw_deg=20.0))
    both = renderer.render_scene((a, b), CAMERA, LIGHT, W, H, short_side=H)
    alone = [renderer.render_scene((o,), CAMERA, LIGHT, W, H, short_side=H) for o in (a, b)]
    masks = both.mask_layers()
    for o, single in zip((a, b), alone):
        m = masks[f"mask_{o.name}"][..., 0]
        assert np.abs(m - single.alpha[..., 0]).max() < 0.26      # one supersample at most, at the edges
        assert np.abs(m - single.alpha[..., 0]).mean() < 1e-3
        inside = (m > 0.999) & (single.alpha[..., 0] > 0.999)
        assert inside.sum() > 50
        rel = np.abs(both.colour[inside] - single.colour[inside]) / single.colour[inside].mean()
        assert rel.mean() < 0.01
    # Their floor shadows add (no floor point sees both; clamped to 1 under a base); the mirror
    # images are the union.
    assert np.allclose(both.raw_shadow, np.minimum(alone[0].raw_shadow + alone[1].raw_shadow, 1.0), atol=1e-5)
    assert np.abs(both.mirror_coverage - np.maximum(alone[0].mirror_coverage, alone[1].mirror_coverage)).mean() < 2e-3
    assert np.allclose(masks["mask_ball"] + masks["mask_block"], both.alpha, atol=1e-5)
    ids = masks["id"][..., 0]
    assert set(np.unique(ids)) == {0.0, 1.0, 2.0}
    assert np.all(ids[masks["mask_ball"][..., 0] > 0.5] == 1.0)
    assert np.all(ids[both.alpha[..., 0] == 0.0] == 0.0)
    assert [o["name"] for o in both.metadata()["objects"]] == ["ball", "block"]


def test_the_nearer_object_hides_the_farther(renderer, ball, block):
    # The block stands right behind the ball on the camera's line of sight (+Y is away).
    cam = PhotoCamera(fov_y_deg=50.0, height_mm=300.0, pitch_deg=10.0)     # low: the block rises behind
    near = PlacedObject("ball", ball, Placement(y_mm=0.0))
    far = PlacedObject("block", block, Placement(y_mm=150.0))
    out = renderer.render_scene((far, near), cam, LIGHT, W, H, short_side=H)
    masks = out.mask_layers()
    m_near, m_far = masks["mask_ball"][..., 0], masks["mask_block"][..., 0]
    assert (m_near > 0.999).sum() > 100 and (m_far > 0.999).sum() > 40
    assert m_far[m_near > 0.999].max() == 0.0                 # hidden where the ball covers
    assert np.all(masks["id"][..., 0][m_near > 0.999] == 2.0)   # ids in scene order: block 1, ball 2
    assert np.allclose(m_near + m_far, out.alpha[..., 0], atol=1e-5)
    # Alone, the block covers pixels that the ball now hides.
    alone = renderer.render_scene((far,), cam, LIGHT, W, H, short_side=H)
    assert ((alone.alpha[..., 0] > 0.999) & (m_near > 0.999)).sum() > 50


def test_objects_shadow_each_other(renderer, ball, block):
    # The ball beside the block, on the side away from the light (+X, -Y lit): it loses light.
    light = np.zeros(SH_COUNT)
    light[0], light[3] = 1.0 / Y0, -1.4 / Y1                 # brighter towards -X
    b = PlacedObject("block", block, Placement(x_mm=-40.0))
    a = PlacedObject("ball", ball, Placement(x_mm=60.0 + 15.0))
    with_ = renderer.render_scene((b, a), CAMERA, light, W, H, short_side=H)
    without = renderer.render_scene((b, a), CAMERA, light, W, H, short_side=H, mutual_shadows=False)
    m = with_.mask_layers()["mask_ball"][..., 0] > 0.999
    assert m.sum() > 50
    assert with_.colour[m].mean() < 0.97 * without.colour[m].mean()
    assert np.array_equal(with_.alpha, without.alpha)


def test_objects_apart_on_screen_are_drawn_in_their_own_rectangles_as_in_one(renderer, ball, block, monkeypatch):
    """Three objects, two of them overlapping on screen and one apart: the colour draw makes two
    groups (renderer.realtime_view.disjoint_groups) and the frame equals the one drawn in their
    union rectangle (disjoint_groups forced to one group): colour, alpha and masks (a sample
    right on an edge may fall the other way: one supersample in a few pixels at most)."""
    from renderer import group_draws
    from renderer.realtime_view import disjoint_groups
    scene = (PlacedObject("ball", ball, Placement(x_mm=-500.0, y_mm=300.0)),
             PlacedObject("block", block, Placement(x_mm=300.0, y_mm=100.0, yaw_deg=20.0)),
             PlacedObject("ball2", ball, Placement(x_mm=420.0, y_mm=140.0)))
    groups = []

    def spy(rects):
        groups.append(disjoint_groups(rects))
        return groups[-1]
    monkeypatch.setattr(group_draws, "disjoint_groups", spy)
    apart = renderer.render_scene(scene, CAMERA, LIGHT, W, H, short_side=H)
    assert [g[0] for g in groups[-1]] == [[0], [1, 2]]
    monkeypatch.setattr(group_draws, "disjoint_groups", lambda rects: [([i for i, r in enumerate(rects) if r is not None],
                                                               (0, 0, W, H))])
    together = renderer.render_scene(scene, CAMERA, LIGHT, W, H, short_side=H)
    assert together.alpha.sum() > 500
    # the same pixels, up to float32 rounding of the projection (its origin is the rectangle's)
    np.testing.assert_allclose(apart.colour, together.colour, atol=1e-5)
    for a, b in ((apart.alpha, together.alpha), (apart.object_masks, together.object_masks)):
        assert np.abs(a - b).max() <= 0.25 and (np.abs(a - b) > 1e-6).sum() <= 4


def test_disjoint_groups_never_overlap_and_hold_every_rectangle_once():
    """disjoint_groups on random rectangles: every non-None index in exactly one group, each
    group's rectangle the bounds of its members, no two groups' rectangles overlapping, and
    rectangles that overlap in one group."""
    from renderer.realtime_view import disjoint_groups
    rng = np.random.default_rng(3)
    for _ in range(300):
        rects = []
        for _ in range(rng.integers(0, 9)):
            x0, y0 = rng.integers(0, 200, 2)
            rects.append(None if rng.random() < 0.15 else
                         (int(x0), int(y0), int(x0 + rng.integers(1, 60)), int(y0 + rng.integers(1, 60))))
        groups = disjoint_groups(rects)
        members = sorted(i for g, _ in groups for i in g)
        assert members == [i for i, r in enumerate(rects) if r is not None]
        for g, box in groups:
            rs = np.array([rects[i] for i in g])
            assert box == (rs[:, 0].min(), rs[:, 1].min(), rs[:, 2].max(), rs[:, 3].max())
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                ra, rb = groups[a][1], groups[b][1]
                assert not (ra[0] < rb[2] and rb[0] < ra[2] and ra[1] < rb[3] and rb[1] < ra[3])


def test_a_raised_object_casts_the_shadow_its_floor_field_gives(renderer, block):
    # Ray cast (z > 0, a hair above the floor) against the precomputed field (z = 0).
    on = renderer.render_scene((PlacedObject("block", block, Placement(y_mm=100.0)),), CAMERA, LIGHT, W, H,
                               short_side=H)
    up = renderer.render_scene((PlacedObject("block", block, Placement(y_mm=100.0, z_mm=1e-3)),), CAMERA, LIGHT,
                               W, H, short_side=H)
    floor = (on.alpha[..., 0] == 0.0) & (up.alpha[..., 0] == 0.0)
    s_on, s_up = on.raw_shadow[..., 0][floor], up.raw_shadow[..., 0][floor]
    assert s_on.max() > 0.3
    assert np.abs(s_on - s_up).mean() < 0.01
    # Raised 200 mm, the shadow is fainter and the mirror image moves down the photo.
    high = renderer.render_scene((PlacedObject("block", block, Placement(y_mm=100.0, z_mm=200.0)),), CAMERA,
                                 LIGHT, W, H, short_side=H)
    assert high.raw_shadow.max() < on.raw_shadow.max()
    rows = np.arange(H)[:, None]
    low_mirror = (rows * on.mirror_coverage[..., 0]).sum() / on.mirror_coverage.sum()
    high_mirror = (rows * high.mirror_coverage[..., 0]).sum() / high.mirror_coverage.sum()
    assert high_mirror > low_mirror + 5


def test_a_scene_is_checked(ball):
    a = PlacedObject("a", ball, Placement())
    with pytest.raises(InputError, match="no object"):
        check_scene(())
    with pytest.raises(InputError, match="'a' twice"):
        check_scene((a, a))
    with pytest.raises(InputError, match="below the floor"):
        check_scene((PlacedObject("b", ball, Placement(z_mm=-5.0)),))


def test_the_real_time_layers_agree_with_the_path_tracer(tmp_path, renderer):
    sys.path.insert(0, str(ROOT))
    from tools.multi_object_check import SEED0, build_case, compare
    row = compare(*build_case(SEED0, tmp_path, "close"), size=96, spp=64, renderer=renderer)
    print(row)
    assert row["objects"] >= 2
    assert row["A"] < 0.01
    assert row["S"] < 0.03 and row["S_max"] > 0.5
    assert row["m"] < 0.01
    assert row["C"] < 0.06 and abs(row["C_ratio"] - 1.0) < 0.05
    assert row["shaded_pixels"] > 20
    assert row["C_shaded"] < 0.8 * row["C_shaded_alone"]      # the mutual shadows bring it closer


@pytest.mark.slow
def test_several_objects_graph_runs_in_batch_replay(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(ROOT / "resources/graphs/several_objects.json"),
                           "-i", str(ROOT / "resources/demo/photo.png"), "-o", str(out), "--layers", "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    from renderer.layer_stack import read_layer_stack
    stack = read_layer_stack(out / "photo.exr")
    names = [o["name"] for o in stack.metadata["objects"]]
    assert names == ["teapot", "sphere", "mug"]
    for k, name in enumerate(names):
        m = stack.layers[f"mask_{name}"][..., 0]
        assert (m > 0.5).sum() > 200
        assert np.all(stack.layers["id"][..., 0][m > 0.99] == k + 1)
    assert stack.metadata["precision"] == "auto"       # the mattes half, the id layer float (exact indices)
    total = sum(stack.layers[f"mask_{n}"] for n in names)
    # the mattes and A each within half's 2**-11 of what was rendered (where they summed to 1e-5)
    alpha = stack.spec_layer("A")                      # 'matte' in the bundled graph's descriptive names
    assert np.all(np.abs(total - alpha) <= 2.0 ** -11 * (total + alpha) + 1e-5)
    graph = json.loads((ROOT / "resources/graphs/several_objects.json").read_text())
    assert graph["nodes"]["render"]["inputs"]["scene"] == ["mug", "scene"]


def test_the_compiled_cone_rays_are_the_numpy_cone_sampling():
    """renderer.cone_kernels.cone_rays against the numpy directions (_cone_directions), and the cone's
    properties: unit directions inside the cone, above the floor, weighted by their cosine."""
    from renderer.cone_kernels import cone_rays
    from renderer.multi_object import _cone_directions, _samples
    rng = np.random.default_rng(4)
    count, samples = 300, 25
    p = rng.normal(size=(count, 3)) * 100.0
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    axis = rng.normal(size=(count, 3))
    axis[:40] = [0.0, 0.0, 1.0]                        # the near-vertical branch of the frame
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    cos_max = rng.uniform(0.0, 0.99, count)
    u, cphi, sphi = _samples(count, samples, 16)
    origins, dirs, weight, vertex = cone_rays(p, n, axis, cos_max, u, cphi, sphi, 0.01)
    d = _cone_directions(axis, cos_max, u, cphi, sphi)
    cosine = np.einsum("psk,pk->ps", d, n)
    w = np.where((cosine > 0.0) & (d[..., 2] > 0.0), cosine, 0.0) * (2.0 * (1.0 - cos_max) / samples)[:, None]
    pi, si = np.nonzero(w > 0.0)
    assert len(pi) > 1000 and np.array_equal(vertex, pi)
    np.testing.assert_allclose(dirs, d[pi, si], atol=2e-7)
    np.testing.assert_allclose(weight, w[pi, si], rtol=1e-5, atol=1e-8)     # float32 directions: n·d near 0
    np.testing.assert_allclose(origins, p[pi] + 0.01 * n[pi], rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-6)
    assert np.all(np.einsum("rk,rk->r", dirs, axis[vertex]) >= cos_max[vertex] - 1e-6)
    assert np.all(dirs[:, 2] > 0) and np.all(np.einsum("rk,rk->r", dirs, n[vertex]) > 0)


def _numpy_pair_shadow(obj, placement, other, other_placement, samples=25, seed=16):
    """The mutual shadow of one pair as numpy computed it before renderer.pair_kernels: the reference,
    the cast vertices' sums (P, 9) float64 and ΔT (N, 9) float32 of every vertex, smoothed."""
    from renderer.cone_kernels import cone_rays
    from renderer.multi_object import (_cast_subset, _hits, _object_normals, _ring_average, _samples,
                                       bounding_sphere)
    from renderer.sh import sh_basis
    subset, nearest = _cast_subset(obj)
    p = placement.object_to_world_points(np.asarray(obj.mesh.vertices, np.float64)[subset])
    n = _object_normals(obj)[subset] @ placement.rotation().T
    eps = 1e-4 * max(1.0, float(np.abs(p).max()))
    centre, radius = bounding_sphere(other, other_placement)
    to_c = centre - p
    dist = np.linalg.norm(to_c, axis=1)
    inside = dist <= radius * 1.0001
    axis = np.where(inside[:, None], n, to_c / np.maximum(dist, 1e-9)[:, None])
    sin_max = np.where(inside, 1.0, np.clip(radius / np.maximum(dist, 1e-9), 0.0, 1.0))
    cos_max = np.where(inside, 0.0, np.sqrt(1.0 - sin_max ** 2))
    live = np.flatnonzero(np.einsum("ij,ij->i", n, axis) > -sin_max)
    u, cphi, sphi = _samples(len(p), samples, seed)
    origins, dirs, weight, ray_vertex = cone_rays(p[live], n[live], axis[live], cos_max[live], u[live],
                                                  cphi[live], sphi[live], eps)
    hit = _hits(other, other_placement, origins, dirs)
    self_blocked = _hits(obj, placement, origins[hit], dirs[hit])
    blocked = np.flatnonzero(hit)[~self_blocked]
    if not len(blocked):
        return None
    rows = live[ray_vertex[blocked]]
    contrib = sh_basis(dirs[blocked]) * weight[blocked][:, None]
    cast = np.stack([np.bincount(rows, weights=contrib[:, i], minlength=len(p)) for i in range(SH_COUNT)], axis=1)
    out = cast[nearest]
    for _ in range(2):
        out = _ring_average(obj) @ out
    return cast, out.astype(np.float32)


def test_the_compiled_pair_shadow_is_the_numpy_one(ball, block, cache):
    """renderer.multi_object._cast_pair (renderer.pair_kernels) gives the numpy version's ΔT bit for
    bit: a torus (concave: most of its vertices cast the self test) and a box, near and far, yawed;
    spread to every vertex and smoothed in one sparse product (renderer.pair_kernels.spread), the
    nearest cast vertex's value averaged over the 1-ring twice, to float32 rounding."""
    from renderer.multi_object import _cast_pair, _spreading
    from renderer.pair_kernels import spread
    torus = _prepared(trimesh.creation.torus(major_radius=60.0, minor_radius=22.0), "torus", cache)
    cases = [(torus, Placement(x_mm=-90.0, yaw_deg=30.0), block, Placement(x_mm=40.0, yaw_deg=-15.0)),
             (block, Placement(x_mm=40.0, yaw_deg=-15.0), torus, Placement(x_mm=-90.0, yaw_deg=30.0)),
             (ball, Placement(y_mm=130.0, scale=1.5), torus, Placement(x_mm=-20.0, yaw_deg=70.0, scale=0.8)),
             (torus, Placement(), ball, Placement(x_mm=900.0))]
    for obj, pl, other, other_pl in cases:
        want = _numpy_pair_shadow(obj, pl, other, other_pl)
        got = _cast_pair(obj, pl, other, other_pl, 25, 16)
        assert want is not None and got is not None
        assert np.array_equal(got, want[0])
        smoothed = spread(_spreading(obj), got)
        assert smoothed.dtype == np.float32 and smoothed.shape == want[1].shape
        np.testing.assert_allclose(smoothed, want[1], rtol=1e-6, atol=1e-7 * float(np.abs(want[1]).max()))


def test_a_vertex_below_its_own_mesh_cannot_see_itself(cache):
    """renderer.multi_object._self_heights: every vertex it calls safe sees no part of its own mesh
    along 400 random rays above its tangent plane (Embree, brute force); a torus has both kinds."""
    import open3d as o3d
    from renderer.multi_object import _cast_subset, _object_normals, _self_heights, raycaster
    torus = _prepared(trimesh.creation.torus(major_radius=60.0, minor_radius=22.0), "torus", cache)
    v = np.asarray(torus.mesh.vertices, np.float64)
    subset, _ = _cast_subset(torus)
    h = _self_heights(torus)
    eps = 1e-4 * max(1.0, float(np.abs(v).max()))
    safe = np.flatnonzero(h < 0.5 * eps)
    assert 0.2 * len(subset) < len(safe) < 0.8 * len(subset)       # the outer rim only
    rng = np.random.default_rng(3)
    n = _object_normals(torus)[subset[safe]]
    d = rng.normal(size=(len(safe), 400, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    d = np.where((np.einsum("pk,psk->ps", n, d) < 0.0)[..., None], -d, d)      # above the plane
    o = np.broadcast_to((v[subset[safe]] + eps * n)[:, None, :], d.shape)
    rays = np.concatenate([o.reshape(-1, 3), d.reshape(-1, 3)], axis=1).astype(np.float32)
    assert not raycaster(torus).test_occlusions(o3d.core.Tensor(rays)).numpy().any()
    unsafe = np.setdiff1d(np.arange(len(subset)), safe)
    inner = unsafe[np.argsort(h[unsafe])[-20:]]                      # the most enclosed: the hole's side
    n = _object_normals(torus)[subset[inner]]
    o = v[subset[inner]] + eps * n
    rays = np.concatenate([o, n], axis=1).astype(np.float32)       # straight out along the normal
    assert raycaster(torus).test_occlusions(o3d.core.Tensor(rays)).numpy().all()

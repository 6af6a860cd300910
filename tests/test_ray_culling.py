"""The mutual shadows' occluder test settles rays without Embree (renderer.pair_kernels.rays_to_cast):
a ray that misses the occluder's box misses it, one through the ball inside a closed occluder hits
it.  Checked against open3d's Embree on every ray, on solids and on an open mesh."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh

from renderer import pair_kernels as pk
from renderer.multi_object import _cull_volume, _occluded, raycaster
from renderer.objects import Mesh
from renderer.placement import Placement
from renderer.realtime import prepare_object


def _prepared(tm: trimesh.Trimesh, name: str, cache):
    v = np.asarray(tm.vertices, np.float64)
    v = v - np.array([0.0, 0.0, v[:, 2].min()])
    mesh = Mesh(v, np.asarray(tm.faces), np.tile((0.7, 0.7, 0.7), (len(v), 1)), name=name)
    return prepare_object(mesh, cache_dir=cache, vertex_samples=64, floor_samples=128, grid_size=24)


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    cache = tmp_path_factory.mktemp("prt")
    box = trimesh.creation.box(extents=(100.0, 60.0, 160.0))
    open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)      # one side missing
    return {"ball": _prepared(trimesh.creation.icosphere(subdivisions=3, radius=60.0), "ball", cache),
            "box": _prepared(box, "box", cache),
            "torus": _prepared(trimesh.creation.torus(major_radius=60.0, minor_radius=22.0), "torus", cache),
            "open box": _prepared(open_box, "open box", cache)}


def _rays_about(centre: np.ndarray, radius: float, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """World rays from a shell 1.5-4 radii about ``centre``, aimed at points within 1.5 radii of it."""
    rng = np.random.default_rng(seed)
    away = rng.normal(size=(count, 3))
    origins = centre + away / np.linalg.norm(away, axis=1, keepdims=True) * rng.uniform(1.5, 4.0, (count, 1)) * radius
    aims = centre + rng.uniform(-1.5, 1.5, (count, 3)) * radius
    dirs = aims - origins
    return origins, (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.parametrize("name", ["ball", "box", "torus", "open box"])
def test_the_rays_settled_without_embree_have_embrees_answer(shapes, name):
    obj = shapes[name]
    placement = Placement(x_mm=120.0, y_mm=-40.0, yaw_deg=35.0, scale=1.3)
    volume = _cull_volume(obj)
    centre = placement.object_to_world_points(0.5 * (volume[0] + volume[1]))
    origins, dirs = _rays_about(centre, 80.0 * placement.scale, 20_000, seed=len(name))
    w2o, rot = placement.world_to_object(), placement.rotation()
    embree = _occluded(obj, pk.rays_in_frame(origins, dirs, w2o, rot))
    rays, rows, hit = pk.rays_to_cast(origins, dirs, w2o, rot, volume)
    settled = np.ones(len(origins), bool)
    settled[rows] = False
    assert np.array_equal(rays, pk.rays_in_frame(origins, dirs, w2o, rot, rows=rows))   # Embree's floats
    assert np.array_equal(hit[settled], embree[settled])
    missed, through = settled & ~hit, settled & hit
    assert missed.mean() > 0.1                                   # the box settles misses on every shape
    if name == "open box":
        assert volume[3] == 0.0 and not through.any()            # not closed: no inner ball
    else:
        assert volume[3] > 0.0 and through.mean() > 0.02
    hit[rows] = _occluded(obj, rays)
    assert np.array_equal(hit, embree)


@pytest.mark.parametrize("name, least", [("ball", 0.85 * 60.0), ("box", 0.85 * 30.0), ("torus", 0.6 * 22.0)])
def test_the_inner_ball_lies_inside_the_solid(shapes, name, least):
    obj = shapes[name]
    _, _, centre, radius = _cull_volume(obj)
    assert radius >= least
    scene = raycaster(obj)
    rng = np.random.default_rng(1)
    inner = rng.normal(size=(4000, 3))
    inner = centre + inner / np.linalg.norm(inner, axis=1, keepdims=True) * radius * rng.uniform(0, 1, (4000, 1)) ** (1 / 3)
    points = o3d.core.Tensor(inner.astype(np.float32))
    assert np.all(scene.compute_occupancy(points, nsamples=5).numpy() > 0.5)
    assert float(scene.compute_distance(o3d.core.Tensor(centre[None].astype(np.float32))).numpy()[0]) >= radius

"""The decimated copy the network-grid layers draw (renderer/realtime_object.py).

References: ray-cast distances to the full mesh (open3d), data that are
linear in position (barycentric interpolation reproduces them exactly), and
the full mesh's own mirror layers.
"""
import numpy as np
import open3d as o3d
import pytest

import renderer  # noqa: F401  (sets PYOPENGL_PLATFORM before pyrender)
from renderer import realtime
from renderer.camera import PhotoCamera
from renderer.objects import load_object
from renderer.placement import Placement
from renderer.realtime_object import NET_FACE_BUDGET, NET_LOD_MIN_RATIO, NetworkLOD, network_lod
from resources import RESOURCES_DIR

PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}
LIGHT = np.array([2.0, -0.6, 1.5, 0.9, 0.35, -0.3, 0.4, 0.5, 0.25])


@pytest.fixture(scope="module")
def mug():
    return load_object(RESOURCES_DIR / "objects" / "mug.ply")


def test_copy_lies_on_the_mesh_and_interpolates_its_data(mug):
    v = mug.vertices.astype(np.float64)
    data = np.concatenate([v, v[:, :1] * 0.5 - v[:, 2:] * 2.0, np.ones((len(v), 5))], axis=1)  # (N, 9)
    lod = network_lod(v, mug.faces, data, np.full((len(v), 3), 0.25), NET_FACE_BUDGET)
    lv = lod.mirror_geometry.vertices.astype(np.float64) * np.array([1.0, 1.0, -1.0])
    assert len(lod.mirror_geometry.faces) <= NET_FACE_BUDGET < len(mug.faces) and lod.closed
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(mug.faces.astype(np.uint32)))
    assert scene.compute_distance(o3d.core.Tensor(lv.astype(np.float32))).numpy().max() < 1e-3
    expected = np.concatenate([lv, lv[:, :1] * 0.5 - lv[:, 2:] * 2.0, np.ones((len(lv), 5))], axis=1)
    np.testing.assert_allclose(lod.transfer, expected, atol=2e-3)
    np.testing.assert_allclose(lod.albedo, 0.25, atol=1e-6)


def test_small_meshes_draw_themselves(gl_star):
    star = gl_star
    assert len(star.mesh.faces) <= NET_LOD_MIN_RATIO * NET_FACE_BUDGET
    assert star.net.mirror_geometry is star.mirror_geometry and isinstance(star.net, NetworkLOD)


@pytest.fixture(scope="module")
def gl_star(tmp_path_factory):
    return realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "star.ply"),
                                   cache_dir=tmp_path_factory.mktemp("prt"), **PRT_FAST)


@pytest.mark.gl
def test_mirror_layers_of_the_copy_match_the_full_mesh(mug, tmp_path):
    obj = realtime.prepare_object(mug, cache_dir=tmp_path, **PRT_FAST)
    assert obj.net.mirror_geometry is not obj.mirror_geometry
    full = realtime.PreparedObject(obj.mesh, obj.prt, obj.trimesh, obj.closed, obj.geometry,
                                   obj.mirror_geometry, obj.box_corners,
                                   NetworkLOD(obj.mirror_geometry, obj.prt.transfer, obj.mesh.albedo, obj.closed))
    camera, placement = PhotoCamera(), Placement(x_mm=30.0, y_mm=-20.0, yaw_deg=50.0)
    with realtime.LayerRenderer() as r:
        a = r.render(obj, placement, camera, LIGHT, 640, 360)
        b = r.render(full, placement, camera, LIGHT, 640, 360)
    np.testing.assert_array_equal(a.colour, b.colour)           # full resolution: the full mesh
    assert abs(a.mirror_coverage.sum() / b.mirror_coverage.sum() - 1.0) < 0.01
    for name in ("rspec", "rglossy"):
        ta, tb = getattr(a, name).sum(), getattr(b, name).sum()
        assert tb > 0 and abs(ta / tb - 1.0) < 0.05, name

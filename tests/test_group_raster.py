"""Still groups' draws kept as sparse matrices (renderer/group_raster.py, renderer/group_draws.py).

Reference: llvmpipe's own draw of the same frame by a fresh renderer (which has
seen no earlier frame, so draws every group with GL), over a drag in which one
object of three moves and the other two stay put but are re-lit by its shadows.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from renderer import group_raster
from renderer.camera import PhotoCamera
from renderer.multi_object import PlacedObject
from renderer.objects import Mesh
from renderer.placement import Placement
from renderer.realtime import LayerRenderer, prepare_object
from renderer.realtime_object import _Geometry

pytestmark = [pytest.mark.gl]

LIGHT = np.array([3.5, 0.7, 2.1, 1.0, 0.2, 0.2, 0.35, 0.2, 0.07])
CAMERA = PhotoCamera(fov_y_deg=50.0, height_mm=900.0, pitch_deg=30.0)
W, H = 320, 240


def _prepared(tm: trimesh.Trimesh, name: str, cache, albedo):
    v = np.asarray(tm.vertices, np.float64)
    v = v - np.array([0.0, 0.0, v[:, 2].min()])
    rng = np.random.default_rng(len(v))
    colours = np.clip(np.asarray(albedo) + 0.2 * rng.standard_normal((len(v), 3)), 0.05, 1.0)  # varied vertex colours
    mesh = Mesh(v, np.asarray(tm.faces), colours, name=name)
    return prepare_object(mesh, cache_dir=cache, vertex_samples=64, floor_samples=256, grid_size=32)


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    cache = tmp_path_factory.mktemp("prt")
    ball = _prepared(trimesh.creation.icosphere(subdivisions=3, radius=60.0), "ball", cache, (0.8, 0.4, 0.3))
    block = _prepared(trimesh.creation.box(extents=(100.0, 100.0, 160.0)).subdivide_to_size(25.0), "block", cache,
                      (0.3, 0.6, 0.8))
    return ball, block


def _scene(ball, block, x: float):
    """The ball moves along x on the left; the block and a second ball overlap on the right."""
    return (PlacedObject("mover", ball, Placement(x_mm=x, y_mm=250.0)),
            PlacedObject("block", block, Placement(x_mm=260.0, y_mm=120.0, yaw_deg=20.0)),
            PlacedObject("ball2", ball, Placement(x_mm=330.0, y_mm=60.0)))


def _count_calls(monkeypatch, name: str) -> list:
    """A list that grows by one at each call of ``group_raster.<name>``."""
    made = []
    real = getattr(group_raster, name)

    def spy(*args):
        made.append(1)
        return real(*args)
    monkeypatch.setattr(group_raster, name, spy)
    return made


def test_a_drag_draws_the_still_group_from_its_raster_as_llvmpipe_does(objects, monkeypatch):
    ball, block = objects
    made = _count_calls(monkeypatch, "raster_weights")
    with LayerRenderer() as dragging:
        for k, x in enumerate((-420.0, -380.0, -330.0, -290.0)):
            scene = _scene(ball, block, x)
            got = dragging.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
            with LayerRenderer() as fresh:
                want = fresh.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
            # frame 0 draws both groups with GL; frame 1 makes the still group's rasters (its colour
            # and its mirror image); later frames reuse them
            assert len(made) == 2 * min(k, 1), k
            assert want.colour[..., 0].max() > 0.2 and want.alpha.sum() > 500
            scale = float(np.abs(want.colour).max())
            np.testing.assert_allclose(got.colour, want.colour, atol=4e-5 * scale, err_msg=str(k))
            np.testing.assert_array_equal(got.alpha, want.alpha)
            np.testing.assert_allclose(got.object_masks, want.object_masks, atol=1e-6)
            # the mirror image on the network grid, and what is made from it
            assert np.abs(want.rspec).max() > 0.05
            for name in ("rspec", "mirror_coverage", "rglossy", "refl_spec_input"):
                a, b = getattr(got, name), getattr(want, name)
                np.testing.assert_allclose(a, b, atol=4e-5 * float(np.abs(b).max()), err_msg=f"{name} {k}")
        # the still objects' light changed with the mover's shadows, and the raster followed it
        first = dragging.render_scene(_scene(ball, block, -420.0), CAMERA, LIGHT, W, H, short_side=120)
    assert len(made) == 2     # the mover back at its first place: the still group's rasters again, no new ones
    assert np.abs(first.colour - got.colour)[:, W // 2:].max() > 1e-4


def test_a_group_whose_members_all_moved_is_drawn_with_gl_again(objects):
    ball, block = objects
    with LayerRenderer() as r:
        scene = _scene(ball, block, -420.0)
        r.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
        r.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
        assert len(r._groups.rasters) == 4          # nothing moved: both groups' colour and mirror draws were kept
        moved = (scene[0], PlacedObject("block", block, Placement(x_mm=265.0, y_mm=120.0, yaw_deg=20.0)),
                 PlacedObject("ball2", ball, Placement(x_mm=335.0, y_mm=60.0)))
        got = r.render_scene(moved, CAMERA, LIGHT, W, H, short_side=120)
        assert len(r._groups.rasters) == 4          # and no new one
        with LayerRenderer() as fresh:
            want = fresh.render_scene(moved, CAMERA, LIGHT, W, H, short_side=120)
    np.testing.assert_allclose(got.colour, want.colour, atol=4e-5 * float(np.abs(want.colour).max()))
    np.testing.assert_array_equal(got.alpha, want.alpha)
    right = np.s_[:, W // 2:]       # the moved group, drawn by GL again: bit for bit
    assert got.alpha[right].sum() > 500
    np.testing.assert_array_equal(got.colour[right], want.colour[right])


def test_a_moving_object_beside_still_ones_wins_each_sample_by_depth(objects, monkeypatch):
    """The mover goes through the still pair, in front of and behind them: each frame equals a
    fresh renderer's joint draw (colour, alpha, masks and the mirror layers), and the still
    pair's samples come from their SampleRaster, made once for the colour and once for the
    mirror image."""
    ball, block = objects
    made = _count_calls(monkeypatch, "sample_raster")
    with LayerRenderer() as dragging:
        for k, y in enumerate((420.0, 200.0, 120.0, 40.0, -60.0)):      # behind, among, in front of them
            scene = (PlacedObject("mover", ball, Placement(x_mm=300.0, y_mm=y)),) + _scene(ball, block, 0.0)[1:]
            got = dragging.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
            with LayerRenderer() as fresh:
                want = fresh.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
            scale = float(np.abs(want.colour).max())
            np.testing.assert_allclose(got.colour, want.colour, atol=4e-5 * scale, err_msg=str(k))
            # a sample on which two surfaces meet at one depth may go either way
            assert (got.alpha != want.alpha).sum() <= 2, k
            np.testing.assert_allclose(got.object_masks, want.object_masks, atol=0.25)
            assert (np.abs(got.object_masks - want.object_masks) > 1e-5).sum() <= 6, k
            for name in ("rspec", "mirror_coverage", "refl_spec_input"):
                a, b = getattr(got, name), getattr(want, name)
                np.testing.assert_allclose(a, b, atol=4e-5 * float(np.abs(b).max()), err_msg=f"{name} {k}")
        assert len(made) == 2


def test_weights_of_one_triangle_interpolate_its_corners():
    """A triangle exploded and 'drawn' by hand at 2 x 2 samples a pixel: the weights give each
    pixel the mean of its samples' barycentric sums, the coverage the share of hit samples."""
    tri = _Geometry(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), np.array([[0, 1, 2]], np.int32))
    meshes, values, corners = group_raster.exploded([tri])
    assert values[0].tolist() == [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
    samples = np.zeros((2, 4, 3), np.float32)
    hit = np.zeros((2, 4), np.float32)
    # pixel 0: all four samples at the corners' barycentrics; pixel 1: one sample at the centroid
    for (y, x), b in zip(((0, 0), (0, 1), (1, 0), (1, 1)), ((1, 0), (0, 1), (0, 0), (0.5, 0.25))):
        samples[y, x] = (0.0, *b)
        hit[y, x] = 1.0
    samples[0, 2] = (0.0, 1 / 3, 1 / 3)
    hit[0, 2] = 1.0
    w = group_raster.raster_weights(samples, hit, corners, 3, 2)
    v = np.array([[1.0, 0.0], [0.0, 10.0], [100.0, 0.0]], np.float32)
    got = (w @ v).reshape(1, 2, 2)
    np.testing.assert_allclose(got[0, 0], ((1 + 0 + 0 + 0.5) * v[0] + (0 + 1 + 0 + 0.25) * v[1]
                                           + (0 + 0 + 1 + 0.25) * v[2]) / 4, rtol=1e-6)
    np.testing.assert_allclose(got[0, 1], v.mean(axis=0) / 4, rtol=1e-6)
    np.testing.assert_array_equal(group_raster.coverage_from_samples(hit, 2), [[1.0, 0.25]])
    raster = group_raster.GroupRaster(w, group_raster.coverage_from_samples(hit, 2), 3)
    with pytest.raises(ValueError, match="4 vertex values for a group of 3"):
        raster.draw([np.zeros((4, 2), np.float32)])


def test_a_large_group_is_drawn_with_gl(objects, monkeypatch):
    """A group whose rectangle has more pixels than GROUP_RASTER_MAX_PIXELS gets no raster (its
    matrix would be too large to keep), and is drawn as before."""
    from renderer import group_draws
    ball, block = objects
    monkeypatch.setattr(group_draws, "GROUP_RASTER_MAX_PIXELS", 100)
    with LayerRenderer() as r:
        scene = _scene(ball, block, -420.0)
        r.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
        again = r.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
        assert len(r._groups.rasters) == 0
    with LayerRenderer() as fresh:
        want = fresh.render_scene(scene, CAMERA, LIGHT, W, H, short_side=120)
    np.testing.assert_array_equal(again.colour, want.colour)

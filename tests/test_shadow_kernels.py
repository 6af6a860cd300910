"""The floor shadows' compiled lookup (renderer/shadow_kernels.py).

References: a field whose nodes are a linear function of position (bilinear
interpolation reproduces it exactly, on every level), the numpy lookup
:meth:`renderer.prt.ShadowField.sample` at the network pixels' floor points
on a synthetic field with random nodes and nested finer levels, the sum of
each field's own layers, and the layer renderer's per-basis frame (numpy).
"""
import numpy as np
import pytest

from renderer import prt, realtime
from renderer.camera import PhotoCamera
from renderer.objects import load_object
from renderer.placement import Placement
from renderer.prt import ShadowField, ShadowLevel
from renderer.realtime_view import make_view
from renderer.sh import FLOOR_DENOMINATOR, SH_COUNT
from renderer.shadow_kernels import floor_shadow_sum, packed_field
from resources import RESOURCES_DIR

LIGHT = np.array([2.0, -0.6, 1.5, 0.9, 0.35, -0.3, 0.4, 0.5, 0.25])
DEN = float(FLOOR_DENOMINATOR @ LIGHT)
PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}
CAMERA = PhotoCamera(fov_y_deg=50.0, height_mm=400.0, pitch_deg=28.0)


def _field(rng) -> ShadowField:
    """Random nodes on a 40 x 30 coarse grid of 10 mm cells, two nested finer levels."""
    coarse = rng.uniform(-0.2, 1.0, (30, 40, SH_COUNT)).astype(np.float32)
    fine1 = ShadowLevel(rng.uniform(-0.2, 1.0, (21, 25, SH_COUNT)), np.array([-40.0, -30.0]), 5.0)
    fine2 = ShadowLevel(rng.uniform(-0.2, 1.0, (17, 19, SH_COUNT)), np.array([-20.0, -15.0]), 2.5)
    return ShadowField(coarse, np.array([-200.0, -150.0]), 10.0, (fine1, fine2))


def _m(placement: Placement) -> np.ndarray:
    return prt.object_frame_lighting(np.eye(SH_COUNT), placement.yaw_deg).T


def _whole(view):
    return 0, 0, view.net_width, view.net_height


def test_a_linear_field_comes_back_exactly_on_every_level():
    """Nodes ``a + b x + c y`` (per coefficient) on the coarse grid and on two finer levels: the
    lookup is that linear function at each floor point inside the coarse grid, whichever level
    holds it, then turned into the world basis."""
    rng = np.random.default_rng(2)
    a, b, c = rng.uniform(-1, 1, SH_COUNT), rng.uniform(-1, 1, SH_COUNT) / 200, rng.uniform(-1, 1, SH_COUNT) / 200

    def nodes(origin, cell, ly, lx):
        x = origin[0] + cell * np.arange(lx)
        y = origin[1] + cell * np.arange(ly)
        return (a + b * x[None, :, None] + c * y[:, None, None]).astype(np.float32)

    levels = (ShadowLevel(nodes((-40.0, -30.0), 5.0, 21, 25), np.array([-40.0, -30.0]), 5.0),
              ShadowLevel(nodes((-20.0, -15.0), 2.5, 17, 19), np.array([-20.0, -15.0]), 2.5))
    field = ShadowField(nodes((-200.0, -150.0), 10.0, 30, 40), np.array([-200.0, -150.0]), 10.0, levels)
    placement = Placement(30.0, -20.0, 25.0, 1.4)
    view = make_view(CAMERA, 640, 360, 96)
    si, raw, num = floor_shadow_sum([(field, placement.world_to_object(), _m(placement), _whole(view))],
                                    view.floor_points, view.on_floor, LIGHT, DEN)
    pts = placement.world_to_object_points(view.floor_points)[..., :2]
    inside = view.on_floor & (pts[..., 0] >= -200) & (pts[..., 0] <= 190) & (pts[..., 1] >= -150) & (pts[..., 1] <= 140)
    fine = inside & (np.abs(pts[..., 0]) < 20) & (np.abs(pts[..., 1]) < 15)
    assert inside.sum() > 500 and fine.sum() > 5          # points on the coarse grid and on the finest level
    n_obj = a + b * pts[..., 0:1] + c * pts[..., 1:2]
    want = (n_obj @ _m(placement)) * (LIGHT / DEN)
    scale = np.abs(want[inside]).max()
    np.testing.assert_allclose(si[inside], want[inside], atol=2e-6 * scale)
    np.testing.assert_allclose(raw[inside, 0], want[inside].sum(axis=-1), atol=2e-5 * scale)
    np.testing.assert_allclose(num[inside, 0], (n_obj @ _m(placement) @ LIGHT)[inside], atol=2e-5 * scale * DEN)


@pytest.mark.parametrize("placement", [Placement(0.0, 0.0, 0.0), Placement(60.0, -40.0, 37.0, 1.7)])
def test_lookup_matches_numpy_at_the_floor_points(placement):
    field = _field(np.random.default_rng(4))
    view = make_view(CAMERA, 640, 360, 96)
    si, raw, num = floor_shadow_sum([(field, placement.world_to_object(), _m(placement), _whole(view))],
                                    view.floor_points, view.on_floor, LIGHT, DEN)
    pts = placement.world_to_object_points(view.floor_points)[..., :2]
    n_world = (field.sample(pts) * view.on_floor[..., None]).astype(np.float64) @ _m(placement)
    expected_si = n_world * (LIGHT / DEN)
    scale = np.abs(expected_si).max()
    assert np.abs(expected_si).sum(axis=-1).min() == 0.0 and scale > 0.1      # zeros and values both tested
    np.testing.assert_allclose(si, expected_si, atol=1e-6 * scale)
    np.testing.assert_allclose(raw[..., 0], expected_si.sum(axis=-1), atol=1e-5 * scale)
    np.testing.assert_allclose(num[..., 0], n_world @ LIGHT, atol=1e-5 * scale * DEN)
    assert np.all(si[~view.on_floor] == 0.0)                                  # above the horizon


def test_only_the_given_rectangle_is_looked_up():
    field = _field(np.random.default_rng(5))
    view = make_view(CAMERA, 640, 360, 96)
    p = Placement(0.0, 0.0, 0.0)
    full = floor_shadow_sum([(field, p.world_to_object(), _m(p), _whole(view))], view.floor_points,
                            view.on_floor, LIGHT, DEN)
    rect = (30, 40, 90, 70)
    part = floor_shadow_sum([(field, p.world_to_object(), _m(p), rect)], view.floor_points,
                            view.on_floor, LIGHT, DEN)
    none = floor_shadow_sum([(field, p.world_to_object(), _m(p), None)], view.floor_points,
                            view.on_floor, LIGHT, DEN)
    for k in range(3):
        inside = np.zeros(full[k].shape, bool)
        inside[40:70, 30:90] = True
        np.testing.assert_array_equal(part[k][inside], full[k][inside])
        assert np.all(part[k][~inside] == 0.0) and np.all(none[k] == 0.0)
        assert np.abs(full[k][~inside]).max() > 0


def test_several_fields_are_the_float32_sum_of_their_own_layers():
    """Three placed fields whose squares overlap: the sum in their order, bit for bit."""
    rng = np.random.default_rng(9)
    view = make_view(CAMERA, 640, 360, 96)
    h, w = view.net_height, view.net_width
    items = [(_field(rng), p.world_to_object(), _m(p), _whole(view))
             for p in (Placement(0.0, 0.0, 0.0), Placement(120.0, -40.0, 37.0, 1.2), Placement(-90.0, 60.0, -80.0))]
    own = [floor_shadow_sum([item], view.floor_points, view.on_floor, LIGHT, DEN) for item in items]
    together = floor_shadow_sum(items, view.floor_points, view.on_floor, LIGHT, DEN)
    for k, name in enumerate(("shadow_inputs", "raw_shadow", "sdiffn")):
        overlap = np.sum([np.abs(o[k]).sum(axis=-1) > 0 for o in own], axis=0) >= 2
        assert overlap.sum() > 20, name
        np.testing.assert_array_equal(together[k], (own[0][k] + own[1][k]) + own[2][k], err_msg=name)
    assert together[0].shape == (h, w, SH_COUNT) and together[1].shape == (h, w, 1)


def test_a_field_is_packed_once():
    field = _field(np.random.default_rng(1))
    p = packed_field(field)
    assert packed_field(field) is p
    assert p.table.shape == ((30 + 2) * (40 + 2) + 21 * 25 + 17 * 19, SH_COUNT)
    np.testing.assert_array_equal(p.table[p.offset[2]:], field.levels[1].coeffs.reshape(-1, SH_COUNT))


@pytest.mark.gl
def test_the_layer_renderer_agrees_with_its_per_basis_lookup(tmp_path):
    obj = realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "teapot.ply"), cache_dir=tmp_path,
                                  **PRT_FAST)
    camera, placement = PhotoCamera(), Placement(x_mm=-40.0, y_mm=30.0, yaw_deg=-60.0, scale=1.3)
    with realtime.LayerRenderer() as r:
        a = r.render(obj, placement, camera, LIGHT, 640, 360)
        b = r.render(obj, placement, camera, LIGHT, 640, 360, per_basis=True)     # numpy lookup
    assert a.timings["floor_shadows"] > 0.0
    for name in ("shadow_inputs", "raw_shadow", "sdiffn"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.abs(y).max() > 0.1
        np.testing.assert_allclose(x, y, atol=2e-6 * np.abs(y).max(), err_msg=name)
    assert a.raw_shadow.min() < 0.7     # the teapot's shadow is in the compared frame

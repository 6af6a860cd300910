"""The shadow layers looked up on the rasteriser (renderer/gl_shadow.py).

Reference: the numpy lookup :meth:`renderer.prt.ShadowField.sample` at the
network pixels' floor points (float64 geometry), on a synthetic field with
random nodes and nested finer levels, and through the layer renderer on a
bundled object (the per-basis path keeps the numpy lookup).
"""
import numpy as np
import pytest

import renderer  # noqa: F401  (sets PYOPENGL_PLATFORM before pyrender)
from renderer import prt, realtime
from renderer.camera import PhotoCamera
from renderer.gl_shadow import ShadowFieldRenderer
from renderer.objects import load_object
from renderer.placement import Placement
from renderer.prt import ShadowField, ShadowLevel
from renderer.realtime_view import make_view
from renderer.sh import FLOOR_DENOMINATOR, SH_COUNT
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gl]

LIGHT = np.array([2.0, -0.6, 1.5, 0.9, 0.35, -0.3, 0.4, 0.5, 0.25])
PRT_FAST = {"vertex_samples": 32, "floor_samples": 256, "grid_size": 48}


def _field(rng) -> ShadowField:
    """Random nodes on a 40 x 30 coarse grid of 10 mm cells, two nested finer levels."""
    coarse = rng.uniform(-0.2, 1.0, (30, 40, SH_COUNT)).astype(np.float32)
    fine1 = ShadowLevel(rng.uniform(-0.2, 1.0, (21, 25, SH_COUNT)), np.array([-40.0, -30.0]), 5.0)
    fine2 = ShadowLevel(rng.uniform(-0.2, 1.0, (17, 19, SH_COUNT)), np.array([-20.0, -15.0]), 2.5)
    return ShadowField(coarse, np.array([-200.0, -150.0]), 10.0, (fine1, fine2))


@pytest.mark.parametrize("placement", [Placement(0.0, 0.0, 0.0), Placement(60.0, -40.0, 37.0, 1.7)])
def test_lookup_matches_numpy_at_the_floor_points(placement):
    rng = np.random.default_rng(4)
    field = _field(rng)
    camera = PhotoCamera(fov_y_deg=50.0, height_mm=400.0, pitch_deg=28.0)
    view = make_view(camera, 640, 360, 96)
    h, w = view.net_height, view.net_width
    gy, gx = field.shape
    lo, hi = field.origin_xy - field.cell_mm, field.origin_xy + field.cell_mm * np.array([gx, gy])
    square = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    m_rot = prt.object_frame_lighting(np.eye(SH_COUNT), placement.yaw_deg).T
    den = float(FLOOR_DENOMINATOR @ LIGHT)
    pose = placement.world_to_object() @ view.pose
    with ShadowFieldRenderer() as r:
        si, raw, num = r.render(field, square, pose, view.net_intrinsics, (0, 0, w, h), m_rot, LIGHT, den)
    pts = placement.world_to_object_points(view.floor_points)[..., :2]
    n_world = (field.sample(pts) * view.on_floor[..., None]).astype(np.float64) @ m_rot
    expected_si = n_world * (LIGHT / den)
    scale = np.abs(expected_si).max()
    assert np.abs(expected_si).sum(axis=-1).min() == 0.0 and scale > 0.1      # zeros and values both tested
    np.testing.assert_allclose(si, expected_si, atol=2e-4 * scale)
    np.testing.assert_allclose(raw, expected_si.sum(axis=-1), atol=2e-4 * 9 * scale)
    np.testing.assert_allclose(num, n_world @ LIGHT, atol=2e-4 * 9 * scale * den)
    assert np.all(si[~view.on_floor] == 0.0)                                  # above the horizon


def test_layer_renderer_uses_it_and_agrees_with_the_per_basis_lookup(tmp_path):
    obj = realtime.prepare_object(load_object(RESOURCES_DIR / "objects" / "teapot.ply"), cache_dir=tmp_path,
                                  **PRT_FAST)
    assert ShadowFieldRenderer.supports(obj.prt.shadow)
    camera, placement = PhotoCamera(), Placement(x_mm=-40.0, y_mm=30.0, yaw_deg=-60.0, scale=1.3)
    with realtime.LayerRenderer() as r:
        a = r.render(obj, placement, camera, LIGHT, 640, 360)
        b = r.render(obj, placement, camera, LIGHT, 640, 360, per_basis=True)     # numpy lookup
    for name in ("shadow_inputs", "raw_shadow", "sdiffn"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.abs(y).max() > 0.1
        np.testing.assert_allclose(x, y, atol=2e-4 * np.abs(y).max(), err_msg=name)
    assert a.raw_shadow.min() < 0.7     # the teapot's shadow is in the compared frame


def test_several_fields_in_one_pass_are_the_sum_of_their_own_passes():
    """render_sum: three placed fields drawn in turn with additive blending into one rectangle
    equal the float32 sum of each one's own render pasted into it (outputs are linear in the
    numerators); the squares overlap, so the sums are exercised where fields meet."""
    rng = np.random.default_rng(9)
    camera = PhotoCamera(fov_y_deg=50.0, height_mm=400.0, pitch_deg=28.0)
    view = make_view(camera, 640, 360, 96)
    h, w = view.net_height, view.net_width
    den = float(FLOOR_DENOMINATOR @ LIGHT)
    items = []
    for placement in (Placement(0.0, 0.0, 0.0), Placement(120.0, -40.0, 37.0, 1.2), Placement(-90.0, 60.0, -80.0)):
        field = _field(rng)
        gy, gx = field.shape
        lo, hi = field.origin_xy - field.cell_mm, field.origin_xy + field.cell_mm * np.array([gx, gy])
        square = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        m_rot = prt.object_frame_lighting(np.eye(SH_COUNT), placement.yaw_deg).T
        items.append((field, square, placement.world_to_object() @ view.pose, m_rot))
    rect = (0, 0, w, h)
    with ShadowFieldRenderer() as r:
        own = [r.render(f, sq, pose, view.net_intrinsics, rect, m, LIGHT, den) for f, sq, pose, m in items]
        together = r.render_sum(items, view.net_intrinsics, rect, LIGHT, den)
        again = r.render(*items[0][:3], view.net_intrinsics, rect, items[0][3], LIGHT, den)
    for k, name in enumerate(("shadow_inputs", "raw_shadow", "sdiffn")):
        want = (own[0][k] + own[1][k]) + own[2][k]
        overlap = np.sum([np.abs(o[k]).reshape(h, w, -1).sum(axis=-1) > 0 for o in own], axis=0) >= 2
        assert overlap.sum() > 20, name
        np.testing.assert_array_equal(together[k], want, err_msg=name)
        np.testing.assert_array_equal(again[k], own[0][k], err_msg=name)      # the blend state is undone

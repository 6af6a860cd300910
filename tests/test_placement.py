"""Object placement (renderer/placement.py) against analytic rotations, the
second floor-point transform in renderer.prt and the SH rotation sense of
renderer.prt.object_frame_lighting."""
import math

import numpy as np
import pytest

from renderer import prt
from renderer.errors import InputError
from renderer.placement import Placement
from renderer.sh import fibonacci_sphere, sh_basis


def test_yaw_is_counter_clockwise_seen_from_above():
    p = Placement(yaw_deg=90.0)
    np.testing.assert_allclose(p.object_to_world_points([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p.object_to_world_points([0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], atol=1e-12)


def test_scale_then_yaw_then_translation():
    p = Placement(x_mm=10.0, y_mm=-20.0, yaw_deg=30.0, scale=2.0)
    a = math.radians(30.0)
    v = np.array([3.0, 4.0, 5.0])
    expected = np.array([2 * (3 * math.cos(a) - 4 * math.sin(a)) + 10.0,
                         2 * (3 * math.sin(a) + 4 * math.cos(a)) - 20.0, 10.0])
    np.testing.assert_allclose(p.object_to_world_points(v), expected, atol=1e-12)
    m = p.object_to_world()
    np.testing.assert_allclose(m[:3, :3] @ v + m[:3, 3], expected, atol=1e-12)
    # The floor stays the floor.
    assert p.object_to_world_points([7.0, 8.0, 0.0])[2] == 0.0


def test_inverse_matches_prt_floor_transform():
    rng = np.random.default_rng(0)
    p = Placement(x_mm=-35.0, y_mm=120.0, yaw_deg=-67.0, scale=0.7)
    world = rng.uniform(-500, 500, (50, 3))
    world[:, 2] = 0.0
    obj = p.world_to_object_points(world)
    np.testing.assert_allclose(obj[:, :2], prt.world_to_object_xy(world[:, :2], (p.x_mm, p.y_mm),
                                                                   p.yaw_deg, p.scale), atol=1e-9)
    np.testing.assert_allclose(p.object_to_world_points(obj), world, atol=1e-9)
    np.testing.assert_allclose(p.world_to_object() @ p.object_to_world(), np.eye(4), atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 25.0, 90.0, -140.0])
def test_yaw_sense_matches_object_frame_lighting(yaw):
    """Radiance from object-frame direction ω_o under the object-frame lighting
    equals radiance from the world direction it is placed at, R_z(yaw) ω_o."""
    c = np.random.default_rng(1).normal(size=9)
    c_obj = prt.object_frame_lighting(c, yaw)
    d = fibonacci_sphere(200)
    world_d = d @ Placement(yaw_deg=yaw).rotation().T
    np.testing.assert_allclose(sh_basis(d) @ c_obj, sh_basis(world_d) @ c, atol=1e-5)


def test_dict_round_trip_and_defaults():
    p = Placement(1.5, -2.0, 33.0, 1.25)
    assert Placement.from_dict(p.to_dict()) == p
    assert Placement.from_dict({"yaw_deg": 10}) == Placement(yaw_deg=10)


@pytest.mark.parametrize("kwargs, field", [
    ({"scale": 0.0}, "placement.scale"), ({"scale": -1.0}, "placement.scale"),
    ({"x_mm": float("nan")}, "placement.x_mm"), ({"yaw_deg": float("inf")}, "placement.yaw_deg"),
    ({"y_mm": "3"}, "placement.y_mm"), ({"scale": True}, "placement.scale")])
def test_validate_names_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        Placement(**kwargs).validate()


def test_from_dict_refuses_unknown_fields():
    with pytest.raises(InputError, match="placement.w_mm"):
        Placement.from_dict({"w_mm": 1.0})
    assert Placement.from_dict({"z_mm": 1.0}) == Placement(z_mm=1.0)
    with pytest.raises(InputError, match="placement.z_mm.*below the floor"):
        Placement.from_dict({"z_mm": -1.0})
    with pytest.raises(InputError, match="placement"):
        Placement.from_dict([1, 2])


def test_the_matrices_are_made_once_and_handed_out_as_copies():
    """A placement keeps its matrices (a frame asks for each many times): a caller that writes into
    one does not change the next; equality, hashing and pickling still see the fields only."""
    import pickle
    p = Placement(x_mm=40.0, y_mm=-15.0, yaw_deg=25.0, scale=1.5)
    fresh = Placement(x_mm=40.0, y_mm=-15.0, yaw_deg=25.0, scale=1.5)
    for name in ("rotation", "object_to_world", "world_to_object"):
        m = getattr(p, name)()
        want = m.copy()
        m[...] = 7.0
        np.testing.assert_array_equal(getattr(p, name)(), want)
        np.testing.assert_array_equal(getattr(fresh, name)(), want)
    points = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 0.5]])
    np.testing.assert_allclose(p.world_to_object_points(p.object_to_world_points(points)), points, atol=1e-12)
    assert p == fresh and hash(p) == hash(fresh) and pickle.loads(pickle.dumps(p)) == fresh

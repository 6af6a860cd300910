"""Camera of a photo: pose, projection, floor and horizon geometry."""
import json
import math

import numpy as np
import pytest

from renderer.camera import LOOKAT_MIN_PITCH_DEG, PhotoCamera, look_at_pose
from renderer.errors import InputError

SIZES = [(640, 480), (480, 640), (128, 128), (1001, 333)]


@pytest.mark.parametrize("pitch,height,roll", [(15.0, 650.0, 0.0), (28.44, 600.0, 0.0),
                                               (45.0, 1000.0, 12.0), (70.0, 300.0, -35.0)])
def test_pose_looks_at_origin_from_spec_position(pitch, height, roll):
    cam = PhotoCamera(pitch_deg=pitch, height_mm=height, roll_deg=roll)
    pose = cam.pose()
    eye = np.array([0.0, -height / math.tan(math.radians(pitch)), height])
    np.testing.assert_allclose(pose[:3, 3], eye, atol=1e-9)
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(pose[3], [0, 0, 0, 1])
    forward = -rot[:, 2]
    np.testing.assert_allclose(forward, -eye / np.linalg.norm(eye), atol=1e-12)
    # the angle of the optical axis below the horizontal is the pitch
    assert math.degrees(math.asin(-forward[2])) == pytest.approx(pitch)


def test_zero_roll_camera_is_upright_and_looks_along_plus_y():
    pose = PhotoCamera(pitch_deg=30.0).pose()
    np.testing.assert_allclose(pose[:3, 0], [1.0, 0.0, 0.0], atol=1e-12)  # right = +X
    assert pose[2, 1] > 0.0  # camera up has a world-up component
    assert pose[1, 3] < 0.0 and -pose[1, 2] > 0.0  # stands at -Y, looks towards +Y


def test_defaults_are_the_centre_of_the_paper_training_cameras():
    cam = PhotoCamera()
    assert cam.fov_y_deg == 47.0 and cam.height_mm == 650.0 and cam.roll_deg == 0.0
    assert cam.pitch_deg == pytest.approx(math.degrees(math.atan2(650, 1200)), abs=0.01)
    assert cam.position()[1] == pytest.approx(-1200.0, abs=0.5)


def test_below_min_pitch_camera_stays_and_turns():
    lo = PhotoCamera(pitch_deg=LOOKAT_MIN_PITCH_DEG)
    for pitch in (5.0, 0.0, -20.0):
        cam = PhotoCamera(pitch_deg=pitch)
        np.testing.assert_allclose(cam.position(), lo.position())
        forward = -cam.pose()[:3, 2]
        assert math.degrees(math.asin(-forward[2])) == pytest.approx(pitch)


@pytest.mark.parametrize("width,height", SIZES)
def test_origin_projects_to_image_centre(width, height):
    cam = PhotoCamera(pitch_deg=33.0, height_mm=500.0, roll_deg=17.0)
    px, depth = cam.world_to_pixel(np.zeros(3), width, height)
    np.testing.assert_allclose(px, [width / 2, height / 2], atol=1e-9)
    assert depth == pytest.approx(np.linalg.norm(cam.position()))


def test_point_behind_camera_gives_nan_pixel():
    cam = PhotoCamera()
    behind = cam.position() - 100.0 * (-cam.pose()[:3, 2])
    px, depth = cam.world_to_pixel(behind, 64, 64)
    assert depth < 0 and np.isnan(px).all()


@pytest.mark.parametrize("width,height", SIZES)
@pytest.mark.parametrize("roll", [0.0, 25.0])
def test_floor_round_trips(width, height, roll):
    rng = np.random.default_rng(1)
    cam = PhotoCamera(fov_y_deg=50.0, pitch_deg=35.0, height_mm=700.0, roll_deg=roll)
    floor = np.column_stack([rng.uniform(-400, 400, 200), rng.uniform(-500, 1500, 200), np.zeros(200)])
    px, depth = cam.world_to_pixel(floor, width, height)
    assert (depth > 0).all()
    back, valid = cam.pixel_to_floor(px, width, height)
    assert valid.all()
    np.testing.assert_allclose(back, floor, atol=1e-6)
    # and the other way: random pixels below the horizon
    pixels = np.column_stack([rng.uniform(0, width, 300), rng.uniform(0, height, 300)])
    pts, valid = cam.pixel_to_floor(pixels, width, height)
    assert valid.any()
    np.testing.assert_allclose(pts[valid, 2], 0.0)
    again, _ = cam.world_to_pixel(pts[valid], width, height)
    np.testing.assert_allclose(again, pixels[valid], atol=1e-6)
    assert np.isnan(pts[~valid]).all()


def test_pixel_to_floor_invalid_above_horizon():
    cam = PhotoCamera(fov_y_deg=60.0, pitch_deg=10.0)
    w, h = 200, 100
    row = cam.horizon_row(w, h)
    _, valid = cam.pixel_to_floor(np.array([[100.0, row - 0.5], [100.0, row + 0.5], [100.0, 0.0]]), w, h)
    assert valid.tolist() == [False, True, False]


@pytest.mark.parametrize("fov", [20.0, 47.0, 90.0])
@pytest.mark.parametrize("width,height", SIZES)
@pytest.mark.parametrize("zfar", [5000.0, None])
def test_projection_matches_pyrender(fov, width, height, zfar):
    import pyrender

    cam = PhotoCamera(fov_y_deg=fov)
    ours = cam.projection(width, height, znear=20.0, zfar=zfar)
    ref = pyrender.PerspectiveCamera(yfov=math.radians(fov), znear=20.0, zfar=zfar,
                                     aspectRatio=width / height).get_projection_matrix(width, height)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("width,height", SIZES)
def test_world_to_pixel_agrees_with_opengl_pipeline(width, height):
    """Clip space -> NDC -> viewport with OpenGL's rules is a second route."""
    rng = np.random.default_rng(2)
    cam = PhotoCamera(fov_y_deg=40.0, pitch_deg=22.0, height_mm=400.0, roll_deg=-8.0)
    pts = np.column_stack([rng.uniform(-200, 200, 50), rng.uniform(-200, 400, 50), rng.uniform(0, 200, 50)])
    clip = (cam.projection(width, height) @ np.linalg.inv(cam.pose()) @ np.column_stack([pts, np.ones(50)]).T).T
    ndc = clip[:, :3] / clip[:, 3:]
    expected = np.column_stack([(ndc[:, 0] + 1) / 2 * width, (1 - ndc[:, 1]) / 2 * height])
    px, depth = cam.world_to_pixel(pts, width, height)
    np.testing.assert_allclose(px, expected, atol=1e-7)
    np.testing.assert_allclose(depth, clip[:, 3], rtol=1e-12)
    fx, fy, cx, cy = cam.intrinsics(width, height)
    assert fx == fy == pytest.approx(height / 2 / math.tan(math.radians(20.0)))
    assert (cx, cy) == (width / 2, height / 2)


def _on_line(points, line):
    (x0, y0), (x1, y1) = line
    d = np.array([x1 - x0, y1 - y0]) / math.hypot(x1 - x0, y1 - y0)
    rel = points - [x0, y0]
    return np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])


@pytest.mark.parametrize("pitch,roll", [(10.0, 0.0), (5.0, 0.0), (-10.0, 0.0), (15.0, 20.0), (0.0, -30.0)])
def test_far_floor_points_project_onto_horizon(pitch, roll):
    w, h = 800, 600
    cam = PhotoCamera(fov_y_deg=60.0, pitch_deg=pitch, roll_deg=roll)
    line = cam.horizon_line(w, h)
    assert line is not None
    xs = np.linspace(-3e8, 3e8, 9)
    far = np.column_stack([xs, np.full(9, 1e9), np.zeros(9)])
    px, depth = cam.world_to_pixel(far, w, h)
    assert (depth > 0).all()
    assert _on_line(px, line).max() < 1e-3
    # end points lie on the image border
    for x, y in line:
        assert min(abs(x), abs(x - w), abs(y), abs(y - h)) < 1e-9
    if roll == 0.0:
        assert line == ((0.0, pytest.approx(cam.horizon_row(w, h))), (float(w), pytest.approx(cam.horizon_row(w, h))))


@pytest.mark.parametrize("roll", [-30.0, 10.0, 40.0])
def test_roll_rotates_horizon_by_roll_angle(roll):
    w, h = 640, 640
    cam = PhotoCamera(fov_y_deg=60.0, pitch_deg=5.0, roll_deg=roll)
    (x0, y0), (x1, y1) = cam.horizon_line(w, h)
    # counter-clockwise angle in the image (rows grow downwards)
    angle = math.degrees(math.atan2(-(y1 - y0), x1 - x0))
    assert angle == pytest.approx(roll, abs=1e-9)


def test_horizon_none_when_outside_image():
    assert PhotoCamera().horizon_line(128, 128) is None  # pitch 28 > fov/2: above the image
    assert PhotoCamera(pitch_deg=-40.0).horizon_line(128, 128) is None  # below it


def _brute_floor_visible(cam, w, h):
    cols, rows = np.meshgrid(np.linspace(0, w, 41), np.linspace(0, h, 41))
    _, valid = cam.pixel_to_floor(np.stack([cols, rows], -1), w, h)
    return bool(valid.any())


@pytest.mark.parametrize("pitch,roll", [(28.0, 0.0), (-22.0, 0.0), (-25.0, 0.0), (-40.0, 0.0),
                                        (-26.0, 30.0), (-35.0, 30.0), (60.0, 80.0)])
def test_floor_visible_matches_brute_force(pitch, roll):
    cam = PhotoCamera(fov_y_deg=47.0, pitch_deg=pitch, roll_deg=roll)
    assert cam.floor_visible(300, 200) == _brute_floor_visible(cam, 300, 200)


def test_floor_not_visible_when_looking_up():
    assert PhotoCamera(fov_y_deg=47.0, pitch_deg=-24.0).floor_visible(100, 100) is False
    assert PhotoCamera(fov_y_deg=47.0, pitch_deg=-23.0).floor_visible(100, 100) is True


@pytest.mark.parametrize("roll", [0.0, 20.0, -45.0])
def test_with_pitch_from_horizon_inverts_horizon(roll):
    w, h = 640, 480
    for pitch in (-30.0, 0.0, 8.0, 25.0, 60.0):
        truth = PhotoCamera(fov_y_deg=55.0, pitch_deg=pitch, roll_deg=roll)
        row = truth.horizon_row(w, h)
        guessed = PhotoCamera(fov_y_deg=55.0, pitch_deg=40.0, roll_deg=roll).with_pitch_from_horizon(row, w, h)
        assert guessed.pitch_deg == pytest.approx(pitch, abs=1e-9)
    # the ray through the centre column at the horizon row is horizontal
    cam = PhotoCamera(fov_y_deg=55.0, pitch_deg=12.0, roll_deg=roll)
    row = cam.horizon_row(w, h)
    rays = cam.pixel_rays(np.array([[w / 2, row], [w / 2, row + 1.0]]), w, h)
    assert abs(rays[0, 2]) < 1e-12 and rays[1, 2] < 0


@pytest.mark.parametrize("field,value", [("fov_y_deg", 0.5), ("fov_y_deg", 170.0), ("height_mm", 0.0),
                                         ("height_mm", -3.0), ("pitch_deg", 89.0), ("pitch_deg", -90.0),
                                         ("roll_deg", float("nan")), ("height_mm", float("inf")),
                                         ("fov_y_deg", "47")])
def test_validate_names_bad_field(field, value):
    cam = PhotoCamera(**{field: value})
    with pytest.raises(InputError, match=field):
        cam.validate()


def test_json_round_trip_and_strictness():
    cam = PhotoCamera(fov_y_deg=52.5, height_mm=812.0, pitch_deg=-3.25, roll_deg=4.0)
    assert PhotoCamera.from_dict(json.loads(json.dumps(cam.to_dict()))) == cam
    with pytest.raises(InputError, match="zoom"):
        PhotoCamera.from_dict({**cam.to_dict(), "zoom": 2})
    with pytest.raises(InputError, match="roll_deg"):
        PhotoCamera.from_dict({k: v for k, v in cam.to_dict().items() if k != "roll_deg"})
    with pytest.raises(InputError, match="pitch_deg"):
        PhotoCamera.from_dict({**cam.to_dict(), "pitch_deg": 95.0})


def test_look_at_pose_general_eye():
    eye = np.array([40.0, -1250.0, 620.0])
    pose = look_at_pose(eye, roll_deg=0.0)
    forward = -pose[:3, 2]
    np.testing.assert_allclose(forward, -eye / np.linalg.norm(eye), atol=1e-12)
    assert abs(pose[2, 0]) < 1e-12  # zero roll: the camera's right is horizontal


def test_view_projection_equals_the_camera_projection():
    from renderer.realtime_view import make_view
    cam = PhotoCamera(fov_y_deg=50.0, height_mm=900.0, pitch_deg=25.0, roll_deg=4.0)
    view = make_view(cam, 800, 450)
    pts = np.random.default_rng(1).uniform([-600, -300, -100], [600, 3000, 800], (50, 3))
    pts[0] = cam.position() + np.array([0.0, -100.0, 0.0])    # behind the camera
    p1, d1 = view.world_to_pixel(pts)
    p2, d2 = cam.world_to_pixel(pts, 800, 450)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(d1, d2)
    assert np.isnan(p1[0]).all()

"""Float read-back through OpenGL (renderer/gl_float.py).

References are independent of the module: pinhole ray casting and
barycentric interpolation in numpy, analytic polygon areas, pyrender's own
shaders and its stock 8-bit read-back.
"""
import threading

import numpy as np
import pytest
import trimesh

import renderer  # noqa: F401  (sets PYOPENGL_PLATFORM before pyrender)
import pyrender
from pyrender.constants import RenderFlags

from renderer import gl_float
from renderer.errors import InputError

pytestmark = [pytest.mark.gl]

YFOV = np.radians(40.0)


def _camera():
    return pyrender.PerspectiveCamera(yfov=YFOV, znear=10.0, zfar=5000.0)


def _look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """Camera-to-world pose, OpenGL frame (looks down -Z, +Y up)."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = right, np.cross(back, right), back
    pose[:3, 3] = eye
    return pose


def _pixel_rays(pose, width, height, offsets=((0.5, 0.5),)):
    """World-space ray directions through points of each pixel (pinhole with
    vertical FOV YFOV, square pixels, row 0 at the top).  (len(offsets), H, W, 3)."""
    t = np.tan(YFOV / 2)
    aspect = width / height
    rays = []
    for ox, oy in offsets:
        cols = np.arange(width) + ox
        rows = np.arange(height) + oy
        x = (2 * cols / width - 1) * t * aspect
        y = (1 - 2 * rows / height) * t
        d = np.stack(np.broadcast_arrays(x[None, :], y[:, None],
                                         -np.ones((height, width))), -1)
        rays.append(d @ pose[:3, :3].T)
    return np.array(rays)


def _barycentric_hits(tri, origin, dirs):
    """Barycentric coordinates (..., 3) where rays hit the triangle's plane."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    s = ((a - origin) @ n) / (dirs @ n)
    p = origin + dirs * s[..., None]
    e1, e2, q = b - a, c - a, p - a
    m = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    rhs = np.stack([q @ e1, q @ e2], -1)
    uv = rhs @ np.linalg.inv(m).T
    return np.concatenate([1 - uv.sum(-1, keepdims=True), uv], -1)


def _sample_offsets(samples):
    """The module's sample positions as (column, row) offsets from the pixel
    corner, row down."""
    return [(0.5 + dx, 0.5 - dy) for dx, dy in gl_float.SAMPLE_PATTERNS[samples]]


@pytest.fixture(scope="module")
def tilted_triangle():
    """A large triangle tilted against the view, with 27 data channels."""
    tri = np.array([[-160.0, 40.0, 0.0], [150.0, -30.0, 60.0],
                    [10.0, 60.0, 190.0]])
    pose = _look_at([60.0, -400.0, 200.0], [0.0, 0.0, 70.0])
    values = np.random.default_rng(3).uniform(-3.0, 5.0, (3, 27))
    values[:, 0] = [-3.0, 5.0, 1.5]   # one channel spans the whole range
    mesh = trimesh.Trimesh(tri, [[0, 1, 2]], process=False)
    return mesh, pose, values.astype(np.float32)


@pytest.mark.parametrize("samples, target_bytes", [
    (4, gl_float.DEFAULT_MAX_TARGET_BYTES),   # all 28 slots in one pass
    (4, 1),                                   # one attachment per pass: 7
    (1, gl_float.DEFAULT_MAX_TARGET_BYTES)])
def test_float_data_match_ray_cast_interpolation(tilted_triangle, samples,
                                                 target_bytes):
    mesh, pose, values = tilted_triangle
    w = h = 128
    bary = _barycentric_hits(mesh.vertices, pose[:3, 3],
                             _pixel_rays(pose, w, h, _sample_offsets(samples)))
    hit = np.all(bary > 0, -1)                         # (S, H, W)
    # A sample within ~0.01 px of an edge (subpixel snapping) is ambiguous.
    ambiguous = np.any(np.abs(bary).min(-1) < 1e-4, 0)
    expected = (np.where(hit[..., None], bary, 0) @ values.astype(np.float64)
                ).mean(0)
    expected_cov = hit.mean(0)
    ok = ~ambiguous
    assert ambiguous.sum() < 60 and (expected_cov == 1).sum() > 3000

    with gl_float.VertexDataRenderer(w, h, samples, target_bytes) as r:
        got, cov = r.render(mesh, pose, _camera(), values)
    assert got.shape == (h, w, 27) and got.dtype == np.float32
    assert cov.shape == (h, w) and cov.dtype == np.float32
    np.testing.assert_array_equal(cov[ok], expected_cov[ok])
    np.testing.assert_allclose(got[ok], expected[ok], atol=2e-5)

    ch = got[cov > 0, 0]
    assert np.unique(ch).size > 2000          # float, not 256 levels
    assert ch.min() < -2.5 and ch.max() > 4.5  # beyond [0, 1] on both sides


def test_coverage_is_antialiased_at_straight_edges():
    w, h = 96, 64
    pose = np.eye(4)
    pose[2, 3] = 250.0
    # A convex quadrilateral in the plane z = 0, fronto-parallel at distance
    # 250, edges slanted and at fractional pixel positions.
    quad = np.array([[-83.3, -52.1, 0], [71.7, -61.9, 0], [64.2, 48.3, 0],
                     [-77.9, 41.6, 0]])
    mesh = trimesh.Trimesh(quad, [[0, 1, 2], [0, 2, 3]], process=False)
    f = h / 2 / np.tan(YFOV / 2)                 # focal length in pixels
    px = np.c_[w / 2 + f * quad[:, 0] / 250, h / 2 - f * quad[:, 1] / 250]
    x, y = px.T
    orient = np.sign(x @ np.roll(y, -1) - y @ np.roll(x, -1))
    area = 0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1))
    perimeter = np.linalg.norm(px - np.roll(px, -1, 0), axis=1).sum()

    for samples in (4, 16):
        cov = gl_float.render_coverage(mesh, pose, _camera(), w, h,
                                       samples=samples)
        # Analytic point-in-polygon at the sample positions.
        inside = []
        for ox, oy in _sample_offsets(samples):
            rows, cols = np.mgrid[0:h, 0:w] + np.array([oy, ox])[:, None, None]
            dist = [orient * ((q[0] - p[0]) * (rows - p[1])
                              - (q[1] - p[1]) * (cols - p[0]))
                    / np.linalg.norm(q - p)
                    for p, q in zip(px, np.roll(px, -1, 0))]
            inside.append(np.min(dist, 0))
        inside = np.array(inside)
        # Vertices snap to the rasteriser's subpixel grid (1/256 px here).
        ok = np.all(np.abs(inside) > 5e-3, 0)
        np.testing.assert_array_equal(cov[ok], (inside > 0).mean(0)[ok])
        assert ok.mean() > 0.99

        fractional = (cov > 0) & (cov < 1)
        assert cov.min() == 0 and cov.max() == 1
        assert len(np.unique(cov[fractional])) == samples - 1
        assert fractional.sum() > 0.5 * perimeter   # the outline is soft
        assert abs(cov.sum() - area) < 0.05 * perimeter


def test_coverage_equals_pyrender_alpha_through_float_path():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=90.0)
    pose = _look_at([0.0, -400.0, 150.0], [0.0, 0.0, 0.0])
    w, h = 80, 60
    cov = gl_float.render_coverage(mesh, pose, _camera(), w, h)
    value = np.float32(0.37)
    got, _ = gl_float.render_vertex_data(
        mesh, pose, _camera(), np.full((len(mesh.vertices), 1), value), w, h)

    scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0])
    colors = np.ones((len(mesh.vertices), 4), np.float32)
    colors[:, :3] = value
    material = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=True)
    scene.add(pyrender.Mesh([pyrender.Primitive(
        positions=mesh.vertices, indices=mesh.faces, color_0=colors,
        material=material)]))
    scene.add(_camera(), pose=pose)
    with gl_float.FloatOffscreenRenderer(w, h) as r:
        color, depth = r.render_float(scene, RenderFlags.FLAT)
    assert color.dtype == np.float32 and color.shape == (h, w, 4)
    np.testing.assert_allclose(cov, color[..., 3], atol=1e-6)
    np.testing.assert_allclose(got[..., 0], color[..., 0], atol=1e-6)
    assert set(np.unique(cov)) >= {0.25, 0.5, 0.75, 1.0}
    # depth is one sample's: present where covered, absent where not
    assert np.all(depth[cov == 1] > 0) and np.all(depth[cov == 0] == 0)


def test_rendering_is_linear_in_the_data():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=100.0)
    mesh.vertices[:, 2] *= 0.6
    pose = _look_at([250.0, -300.0, 200.0], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(7)
    v1 = rng.normal(0.0, 3.0, (len(mesh.vertices), 6)).astype(np.float32)
    v2 = rng.normal(0.0, 3.0, (len(mesh.vertices), 6)).astype(np.float32)
    w, h = 72, 72
    r1, c1 = gl_float.render_vertex_data(mesh, pose, _camera(), v1, w, h)
    r2, c2 = gl_float.render_vertex_data(mesh, pose, _camera(), v2, w, h)
    r12, c12 = gl_float.render_vertex_data(mesh, pose, _camera(), v1 + v2,
                                           w, h)
    rs, _ = gl_float.render_vertex_data(mesh, pose, _camera(), -2.5 * v1, w, h)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(c1, c12)
    # llvmpipe interpolates with float32 plane equations: the rounding grows
    # with the data's screen gradient (large for noise on 3 px triangles);
    # measured 2.2e-4 here.
    tol = 5e-5 * (np.abs(v1).max() + np.abs(v2).max())
    np.testing.assert_allclose(r12, r1 + r2, atol=tol)
    np.testing.assert_allclose(rs, -2.5 * r1, atol=2.5 * tol)
    assert r1.min() < -3 and r1.max() > 3      # signed data, no clamping
    # Every sample is interpolated inside its triangle (no extrapolation to
    # pixel centres, no hidden surfaces added in): bounded by the vertex data.
    assert c1.max() == 1
    assert np.abs(r1).max() <= np.abs(v1).max() * (1 + 1e-5)
    edge = (c1 > 0) & (c1 < 1)
    assert edge.sum() > 20 and np.abs(r1[edge]).max() > 0.1


def test_float_path_matches_stock_8bit_pyrender():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    box = trimesh.creation.box(extents=(120.0, 60.0, 40.0))
    box.apply_translation([60.0, 50.0, -40.0])
    pose = _look_at([150.0, -350.0, 180.0], [0.0, 0.0, 0.0])
    w, h = 96, 72

    def scene():
        s = pyrender.Scene(bg_color=[0.2, 0.3, 0.4, 1.0],
                           ambient_light=[0.1, 0.1, 0.1])
        s.add(pyrender.Mesh.from_trimesh(sphere, material=(
            pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[0.8, 0.4, 0.2, 1.0], metallicFactor=0.2,
                roughnessFactor=0.6))))
        s.add(pyrender.Mesh.from_trimesh(box))
        s.add(pyrender.DirectionalLight(intensity=2.5),
              pose=_look_at([100.0, -200.0, 300.0], [0.0, 0.0, 0.0]))
        s.add(_camera(), pose=pose)
        return s

    with gl_float.FloatOffscreenRenderer(w, h) as r:
        color, depth = r.render_float(scene())
    gl_float.shared_context()
    stock = pyrender.renderer.Renderer(w, h)   # pyrender's own 8-bit path
    try:
        ref_color, ref_depth = stock.render(
            scene(), RenderFlags.OFFSCREEN | RenderFlags.RGBA)
    finally:
        stock.delete()
    assert ref_color.dtype == np.uint8
    np.testing.assert_allclose(color, ref_color / 255.0, atol=1 / 255 + 1e-6)
    np.testing.assert_allclose(depth, ref_depth, rtol=1e-6)
    off_grid = np.abs(color * 255 - np.round(color * 255)) > 0.01
    assert off_grid.mean() > 0.2                # not 8-bit in disguise
    assert (depth > 0).mean() > 0.1


def test_row_zero_is_the_top():
    # Camera looks along +Y (horizontal); a triangle above the optical axis
    # must appear in the upper rows.
    pose = _look_at([0.0, -500.0, 0.0], [0.0, 0.0, 0.0])
    tri = trimesh.Trimesh([[-50, 0, 40], [50, 0, 40], [0, 0, 120]],
                          [[0, 1, 2]], process=False)
    cov = gl_float.render_coverage(tri, pose, _camera(), 64, 48)
    rows = np.nonzero(cov.any(axis=1))[0]
    assert rows.size > 5 and rows.max() < 24

    scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0])
    scene.add(pyrender.Mesh.from_trimesh(tri, smooth=False))
    scene.add(_camera(), pose=pose)
    with gl_float.FloatOffscreenRenderer(64, 48) as r:
        color, depth = r.render_float(scene, RenderFlags.FLAT |
                                      RenderFlags.SKIP_CULL_FACES)
    np.testing.assert_array_equal(np.nonzero((color[..., 3] > 0).any(axis=1))[0],
                                  rows)


def test_multiple_meshes_and_per_mesh_values():
    left = trimesh.Trimesh([[-90, 0, -40], [-10, 0, -40], [-50, 0, 40]],
                           [[0, 1, 2]], process=False)
    right = left.copy()
    right.apply_translation([100.0, 0, 0])
    pose = _look_at([0.0, -500.0, 0.0], [0.0, 0.0, 0.0])
    w, h = 64, 48
    got, cov = gl_float.render_vertex_data(
        [left, right], pose, _camera(), [np.full((3, 2), -1.5),
                                         np.full((3, 2), 4.0)], w, h)
    left_half = np.arange(w) < w // 2
    assert (cov[:, left_half] > 0).sum() > 50
    assert (cov[:, ~left_half] > 0).sum() > 50
    np.testing.assert_allclose(got[..., 1],
                               np.where(np.arange(w) < w // 2, -1.5, 4.0) * cov,
                               atol=1e-6)


def test_nearest_surface_wins_whatever_the_draw_order():
    def quad(y, x0):
        return trimesh.Trimesh([[x0, y, -60], [x0 + 120, y, -60],
                                [x0 + 120, y, 60], [x0, y, 60]],
                               [[0, 1, 2], [0, 2, 3]], process=False)

    near, far = quad(-100.0, -100.0), quad(100.0, -20.0)   # overlap in x
    pose = _look_at([0.0, -600.0, 0.0], [0.0, 0.0, 0.0])
    results = []
    for meshes, vals in (([near, far], [-1.0, 2.0]), ([far, near], [2.0, -1.0])):
        got, cov = gl_float.render_vertex_data(
            meshes, pose, _camera(), [np.full((4, 1), v) for v in vals], 64, 48)
        results.append(got[..., 0])
        full = got[cov == 1, 0]          # (mixed only where the quads meet)
        assert (np.abs(full + 1) < 1e-5).sum() > 30
        assert (np.abs(full - 2) < 1e-5).sum() > 30
    np.testing.assert_array_equal(results[0], results[1])
    # The overlap (x in [-20, 20] mm at the near quad's depth) shows the
    # near value: the centre pixel's column.
    assert np.isclose(results[0][24, 32], -1.0, atol=1e-5)


def test_resize_delete_and_bad_input():
    scene = pyrender.Scene(bg_color=[0.5, 0.5, 0.5, 1.0])
    scene.add(pyrender.Mesh.from_trimesh(
        trimesh.creation.icosphere(subdivisions=2, radius=50.0)))
    scene.add(_camera(), pose=_look_at([0, -300, 0], [0, 0, 0]))
    r = gl_float.FloatOffscreenRenderer(32, 24)
    assert r.render_float(scene, RenderFlags.FLAT)[0].shape == (24, 32, 4)
    r.resize(50, 40)
    color, depth = r.render_float(scene, RenderFlags.FLAT)
    assert color.shape == (40, 50, 4) and depth.shape == (40, 50)
    assert color[0, 0, 0] == np.float32(0.5)      # background survives
    r.delete()
    with pytest.raises(RuntimeError):
        r.render_float(scene)

    mesh = trimesh.creation.box(extents=(10, 10, 10))
    pose = _look_at([0, -300, 0], [0, 0, 0])
    with pytest.raises(InputError, match="values_per_vertex"):
        gl_float.render_vertex_data(mesh, pose, _camera(),
                                    np.zeros((len(mesh.vertices) + 1, 3)), 8, 8)
    with pytest.raises(InputError, match="not finite"):
        gl_float.render_vertex_data(mesh, pose, _camera(),
                                    np.full((len(mesh.vertices), 3), np.nan),
                                    8, 8)
    with pytest.raises(InputError, match="image size"):
        gl_float.FloatOffscreenRenderer(0, 10)


def test_gl_objects_belong_to_the_thread_that_made_them():
    """Each thread renders in its own EGL context: a renderer made on this thread is
    refused on another, and the other thread draws the same picture with its own."""
    here = gl_float.VertexDataRenderer(8, 8, samples=4)
    mine = gl_float.render_coverage(trimesh.creation.box(), np.eye(4), _camera(), 8, 8)
    caught, theirs = [], []

    def other():
        try:
            here.render(trimesh.creation.box(), np.eye(4), _camera())
        except RuntimeError as e:
            caught.append(e)
        theirs.append(gl_float.render_coverage(trimesh.creation.box(), np.eye(4), _camera(), 8, 8))

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert caught and "thread" in str(caught[0])
    assert theirs and np.array_equal(theirs[0], mine)
    here.delete()


def test_kept_geometry_is_redrawn_right(tilted_triangle):
    """TriangleBuffers: read-only geometry stays uploaded, other geometry in between
    replaces it, and writeable arrays are sent again (so an edit in place shows)."""
    import types
    mesh, pose, values = tilted_triangle
    frozen = types.SimpleNamespace(vertices=np.array(mesh.vertices, np.float32), faces=np.array(mesh.faces))
    for a in (frozen.vertices, frozen.faces):
        a.setflags(write=False)
    moved = types.SimpleNamespace(vertices=np.array(mesh.vertices, np.float32) + [40.0, 0.0, 0.0],
                                  faces=np.array(mesh.faces))
    with gl_float.VertexDataRenderer(80, 60, 1) as r:
        first = r.render(frozen, pose, _camera(), values)
        again = r.render(frozen, pose, _camera(), values)
        other = r.render(moved, pose, _camera(), values)
        moved.vertices -= [40.0, 0.0, 0.0]          # writeable: edited in place between two draws
        edited = r.render(moved, pose, _camera(), values)
    with gl_float.VertexDataRenderer(80, 60, 1) as fresh:
        want_other = fresh.render(types.SimpleNamespace(vertices=moved.vertices + [40.0, 0.0, 0.0],
                                                        faces=moved.faces), pose, _camera(), values)
    assert not np.array_equal(first[1], other[1])
    np.testing.assert_array_equal(other[1], want_other[1])
    for got in (again, edited):
        np.testing.assert_array_equal(got[0], first[0])
        np.testing.assert_array_equal(got[1], first[1])


@pytest.mark.parametrize("samples", [1, 4])
def test_a_region_equals_that_corner_of_the_full_render(tilted_triangle, samples):
    mesh, pose, values = tilted_triangle
    with gl_float.VertexDataRenderer(80, 60, samples) as r:
        full_v, full_c = r.render(mesh, pose, _camera(), values)
        # an earlier full frame left data everywhere: the region must not see it
        part_v, part_c = r.render(mesh, pose, _camera(), values, region=(50, 37))
        again_v, again_c = r.render(mesh, pose, _camera(), values)
        with pytest.raises(InputError, match="region"):
            r.render(mesh, pose, _camera(), values, region=(81, 10))
    assert full_c[:37, :50].any() and full_c[:37, :50].min() == 0.0
    np.testing.assert_array_equal(part_v, full_v[:37, :50])
    np.testing.assert_array_equal(part_c, full_c[:37, :50])
    np.testing.assert_array_equal(again_v, full_v)   # scissor is off again


def test_a_pixel_camera_region_does_not_depend_on_the_buffer_size(tilted_triangle):
    """An IntrinsicsCamera region gets its own projection: the same numbers in a
    bigger buffer, and the full render's corner to rounding."""
    mesh, pose, values = tilted_triangle
    fy = 30.0 / np.tan(YFOV / 2.0)       # the same view as _camera() at 80 x 60
    cam = pyrender.IntrinsicsCamera(fy, fy, 40.0, 30.0, znear=10.0, zfar=5000.0)
    with gl_float.VertexDataRenderer(80, 60, 4) as r:
        full_v, full_c = r.render(mesh, pose, cam, values)
        part_v, part_c = r.render(mesh, pose, cam, values, region=(50, 38))
    with gl_float.VertexDataRenderer(128, 96, 4) as big:
        big_v, big_c = big.render(mesh, pose, cam, values, region=(50, 38))
    assert part_c.any() and part_c.min() == 0.0
    np.testing.assert_array_equal(big_v, part_v)
    np.testing.assert_array_equal(big_c, part_c)
    same = part_c == full_c[:38, :50]
    assert same.mean() > 0.99
    np.testing.assert_allclose(part_v[same], full_v[:38, :50][same], rtol=1e-5, atol=1e-5)


def test_downsampling_averages_2x2_blocks_of_the_region(tilted_triangle):
    mesh, pose, values = tilted_triangle
    with gl_float.VertexDataRenderer(80, 60, 1) as r:
        full_v, full_c = r.render(mesh, pose, _camera(), values, region=(50, 36))
        half_v, half_c = r.render(mesh, pose, _camera(), values, region=(50, 36), downsample=2)
        with pytest.raises(InputError, match="downsample"):
            r.render(mesh, pose, _camera(), values, region=(51, 36), downsample=2)
    assert half_v.shape == (18, 25, 27) and half_c.shape == (18, 25)
    blocks = lambda a: a.reshape(18, 2, 25, 2, *a.shape[2:]).astype(np.float64).mean(axis=(1, 3))
    np.testing.assert_allclose(half_v, blocks(full_v), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(half_c, blocks(full_c))       # multiples of 1/4, exact
    assert 0.0 < half_c.mean() < 1.0 and set(np.unique(half_c)) <= {0.0, 0.25, 0.5, 0.75, 1.0}


def test_results_are_their_own_memory_not_the_read_back_kept_between_draws(tilted_triangle):
    """The renderer reads back into memory it keeps from draw to draw: what a draw returned
    stays as it was while later draws (another region, another size) reuse that memory."""
    mesh, pose, values = tilted_triangle
    with gl_float.VertexDataRenderer(80, 60, 1) as r:
        first_v, first_c = r.render(mesh, pose, _camera(), values, region=(50, 36), downsample=2)
        kept_v, kept_c = first_v.copy(), first_c.copy()
        r.render(mesh, pose, _camera(), values * 3.0, region=(50, 36), downsample=2)
        r.render(mesh, pose, _camera(), values[:, :2], region=(80, 60))
    assert kept_c.any()
    np.testing.assert_array_equal(first_v, kept_v)
    np.testing.assert_array_equal(first_c, kept_c)


def test_window_depth_in_the_coverage_slot_is_each_samples_depth(tilted_triangle):
    """``window_depth``: the coverage channel carries gl_FragCoord.z; turned back into camera
    depth it is the ray-cast distance along the view axis of each drawn sample (a tilted
    triangle: the depth varies over it); 0 where nothing is drawn; the data as without it."""
    from renderer.group_raster import vertex_depth
    mesh, pose, values = tilted_triangle
    cam = _camera()
    with gl_float.VertexDataRenderer(96, 72, 1) as r:
        data, depth = r.render(mesh, pose, cam, values, window_depth=True)
        plain, cov = r.render(mesh, pose, cam, values)
        with pytest.raises(InputError, match="window_depth"):
            r.render(mesh, pose, cam, values, region=(50, 36), downsample=2, window_depth=True)
    np.testing.assert_array_equal(data, plain)
    hit = cov > 0
    assert hit.sum() > 500 and np.all(depth[~hit] == 0.0) and np.all(depth[hit] > 0.0)
    n, f = cam.znear, cam.zfar
    z = 2.0 * n * f / (f + n - (2.0 * depth.astype(np.float64) - 1.0) * (f - n))
    # the camera depth interpolated as data: exact for a quantity linear over the triangle
    with gl_float.VertexDataRenderer(96, 72, 1) as r:
        zdata, _ = r.render(mesh, pose, cam, vertex_depth(mesh.vertices, pose)[:, None])
    np.testing.assert_allclose(z[hit], zdata[hit, 0], rtol=2e-5)
    assert zdata[hit, 0].max() - zdata[hit, 0].min() > 50.0


def test_back_faces_culled_per_mesh():
    """``cull_back_faces`` per mesh: culling a closed box's back faces leaves the picture as drawn
    with every face, while culling an open box (its top taken off, seen from above) shows what
    its inside hid; per-mesh flags draw each as its own flag says, in one picture."""
    def box(x, open_top):
        tm = trimesh.creation.box(extents=(120.0, 120.0, 120.0))
        tm.apply_translation([x, 0.0, 60.0])
        if open_top:
            tm.update_faces(tm.face_normals[:, 2] < 0.5)          # no top
        return tm
    closed, open_ = box(-90.0, False), box(90.0, True)
    pose = _look_at([0.0, -350.0, 600.0], [0.0, 0.0, 40.0])
    values = [np.asarray(m.vertices)[:, 2:3].astype(np.float32) for m in (closed, open_)]   # height
    r = gl_float.VertexDataRenderer(160, 120, samples=4)
    try:
        draw = {flags: r.render([closed, open_], pose, _camera(), values, cull_back_faces=flags)
                for flags in (False, True, (True, False), (False, True))}
    finally:
        r.delete()
    none, every = draw[False], draw[True]
    left = np.arange(160) < 80
    # the closed box: the same picture culled or not
    np.testing.assert_array_equal(none[0][:, left], every[0][:, left])
    np.testing.assert_array_equal(none[1][:, left], every[1][:, left])
    # the open box: culled, its far inner walls and floor vanish (pixels go to 0 coverage)
    assert (none[1][:, ~left] > every[1][:, ~left] + 0.5).sum() > 100
    # per mesh: each half as its flag says, bit for bit
    for flags, (a, b) in (((True, False), (every, none)), ((False, True), (none, every))):
        got, cov = draw[flags]
        np.testing.assert_array_equal(cov[:, left], a[1][:, left])
        np.testing.assert_array_equal(cov[:, ~left], b[1][:, ~left])
        np.testing.assert_array_equal(got[:, left], a[0][:, left])
        np.testing.assert_array_equal(got[:, ~left], b[0][:, ~left])
    with pytest.raises(InputError, match="cull_back_faces"):
        gl_float.VertexDataRenderer(16, 16).render([closed, open_], pose, _camera(), values,
                                                   cull_back_faces=(True,))

"""Object import, normalisation, simplification, bundled objects, teapot and
the star shape of Eq. 17."""
import hashlib
import math

import numpy as np
import pytest
import trimesh
from PIL import Image

from renderer.errors import InputError
from renderer.objects import OPEN_MESH_WARNING, Mesh, load_object, simplify
from resources import RESOURCES_DIR

OBJECTS = RESOURCES_DIR / "objects"
# 8-bit sRGB codes and their linear values (IEC 61966-2-1 tables)
SRGB_TABLE = {0: 0.0, 128: 0.215861, 188: 0.502886, 255: 1.0}


def _box(extents=(10.0, 20.0, 30.0), offset=(100.0, 50.0, 7.0)):
    b = trimesh.creation.box(extents=extents)
    b.apply_translation(offset)
    return b


# ---------------------------------------------------------------- bundled files
BUNDLED = {
    # name: (axis and size of the stated extent, linear albedo of most vertices)
    "teapot": ((0, 200.0), (0.82, 0.80, 0.74)),
    "mug": ((2, 100.0), (0.55, 0.04, 0.03)),
    "sphere": ((2, 120.0), (0.5, 0.5, 0.5)),
    "star": (("max", 150.0), (0.03, 0.22, 0.80)),
}


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_object_file(name):
    path = OBJECTS / f"{name}.ply"
    assert path.stat().st_size < 1_000_000
    raw = trimesh.load(path, process=False)  # second reader: the file as stored
    lo, hi = raw.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-4)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-4)
    (axis, size), albedo = BUNDLED[name]
    extent = (hi - lo).max() if axis == "max" else (hi - lo)[axis]
    assert extent == pytest.approx(size, rel=0.01)
    mesh = load_object(path)
    assert mesh.vertices.dtype == np.float32 and mesh.faces.dtype == np.int32
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-4)
    assert len(mesh.faces) >= 3000
    # the albedo most vertices carry, decoded from 8-bit sRGB
    values, counts = np.unique(np.round(mesh.albedo, 3), axis=0, return_counts=True)
    np.testing.assert_allclose(values[counts.argmax()], albedo, atol=0.004)


def test_bundled_sphere_radius_and_warnings():
    sphere = load_object(OBJECTS / "sphere.ply")
    r = np.linalg.norm(sphere.vertices - [0.0, 0.0, 60.0], axis=1)
    np.testing.assert_allclose(r, 60.0, rtol=1e-5)
    assert sphere.warnings == []
    assert load_object(OBJECTS / "mug.ply").warnings == []
    assert OPEN_MESH_WARNING in load_object(OBJECTS / "teapot.ply").warnings


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("ext", ["obj", "stl", "off", "ply"])
def test_box_round_trip(tmp_path, ext):
    path = tmp_path / f"box.{ext}"
    _box().export(path)
    mesh = load_object(path)
    np.testing.assert_allclose(mesh.bounds, [[-5, -10, 0], [5, 10, 30]], atol=1e-5)
    assert len(mesh.faces) == 12 and len(mesh.vertices) == 8  # STL's copies are welded
    assert mesh.warnings == []
    assert mesh.name == "box" and mesh.source == str(path)
    np.testing.assert_allclose(mesh.albedo, 0.8)


def test_size_mm_scales_largest_extent(tmp_path):
    path = tmp_path / "box.obj"
    _box().export(path)
    mesh = load_object(path, size_mm=90.0)
    np.testing.assert_allclose(mesh.bounds, [[-15, -30, 0], [15, 30, 90]], atol=1e-4)


def test_glb_metres_to_millimetres_and_y_up(tmp_path):
    path = tmp_path / "box.glb"
    _box(extents=(0.1, 0.2, 0.3), offset=(1.0, 2.0, 3.0)).export(path)
    mesh = load_object(path)
    # glTF +Y (0.2 m) becomes +Z, glTF Z (0.3 m) becomes Y
    np.testing.assert_allclose(mesh.bounds, [[-50, -150, 0], [50, 150, 200]], atol=1e-3)


def test_glb_scene_node_transforms_are_applied(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(0.1, 0.1, 0.1)), node_name="a",
                       transform=trimesh.transformations.translation_matrix([-0.5, 0.0, 0.0]))
    scene.add_geometry(trimesh.creation.box(extents=(0.1, 0.1, 0.1)), node_name="b",
                       transform=trimesh.transformations.translation_matrix([0.5, 0.0, 0.0]))
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = load_object(path)
    assert len(mesh.faces) == 24
    np.testing.assert_allclose(mesh.bounds[1] - mesh.bounds[0], [1100, 100, 100], atol=1e-3)


def test_vertex_colours_srgb_to_linear(tmp_path):
    box = _box()
    codes = np.array(list(SRGB_TABLE))
    rgb = np.stack([codes[np.arange(8) % 4], codes[(np.arange(8) + 1) % 4], codes[(np.arange(8) + 2) % 4]], 1)
    rgba = np.column_stack([rgb, np.full(8, 255)]).astype(np.uint8)
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=rgba)
    path = tmp_path / "coloured.ply"
    box.export(path)
    mesh = load_object(path)
    # match vertices by position to the ones written
    order = [np.argmin(np.linalg.norm(mesh.vertices - (v - [100, 50, 7 - 15]), axis=1)) for v in box.vertices]
    expected = np.vectorize(SRGB_TABLE.get)(rgb)
    np.testing.assert_allclose(mesh.albedo[order], expected, atol=2e-6)


def test_gltf_vertex_colours_are_linear(tmp_path):
    box = _box(extents=(0.1, 0.1, 0.1))
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=np.tile([128, 64, 255, 255], (8, 1)).astype(np.uint8))
    path = tmp_path / "coloured.glb"
    box.export(path)
    mesh = load_object(path)
    # glTF COLOR_0 is linear by specification: 128/255, not sRGB-decoded 0.216
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to([128 / 255, 64 / 255, 1.0], (8, 3)), atol=1e-6)


def test_constant_albedo_overrides_file(tmp_path):
    path = tmp_path / "box.stl"
    _box().export(path)
    mesh = load_object(path, albedo=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to([0.1, 0.2, 0.3], (8, 3)), atol=1e-7)
    with pytest.raises(InputError, match="albedo"):
        load_object(path, albedo=(1.5, 0.0, 0.0))


def _checker():
    texels = np.zeros((4, 4, 3), np.uint8)
    texels[::2, ::2] = (255, 0, 0)
    texels[1::2, 1::2] = (0, 0, 255)
    texels[::2, 1::2] = (128, 128, 128)
    texels[1::2, ::2] = (188, 255, 0)
    return Image.fromarray(texels)


def _textured_box(image, material_kind):
    box = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    # UVs on texel centres, where bilinear and nearest sampling agree
    rng = np.random.default_rng(3)
    uv = (rng.integers(0, 4, size=(8, 2)) + 0.5) / 4.0
    if material_kind == "pbr":
        material = trimesh.visual.material.PBRMaterial(baseColorTexture=image,
                                                       baseColorFactor=[255, 255, 255, 255])
    else:
        material = trimesh.visual.material.SimpleMaterial(image=image)
    box.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    return box, uv


@pytest.mark.parametrize("ext,kind", [("glb", "pbr"), ("obj", "simple")])
def test_texture_sampled_per_vertex(tmp_path, ext, kind):
    image = _checker()
    box, uv = _textured_box(image, kind)
    path = tmp_path / f"tex.{ext}"
    box.export(path)
    mesh = load_object(path)
    assert mesh.warnings == []
    # trimesh's own nearest-texel lookup is the reference
    expected_codes = trimesh.visual.color.uv_to_color(uv, image)[:, :3]
    expected = np.vectorize(SRGB_TABLE.get)(expected_codes)
    src = box.vertices
    if ext == "glb":
        src = src[:, [0, 2, 1]] * [1000.0, -1000.0, 1000.0]
    src = src - [(src[:, 0].min() + src[:, 0].max()) / 2, (src[:, 1].min() + src[:, 1].max()) / 2, src[:, 2].min()]
    assert len(mesh.vertices) == 8
    order = [np.argmin(np.linalg.norm(mesh.vertices - v, axis=1)) for v in src]
    np.testing.assert_allclose(mesh.albedo[order], expected, atol=2e-6)
    assert len(np.unique(np.round(expected, 4), axis=0)) > 1  # the test can see a wrong lookup


def test_unreadable_texture_is_a_warning(tmp_path):
    box, _ = _textured_box(_checker(), "simple")
    path = tmp_path / "tex.obj"
    box.export(path)
    for png in tmp_path.glob("*.png"):
        png.write_bytes(b"not a png at all")
    mesh = load_object(path)
    assert any("texture" in w for w in mesh.warnings)
    assert len(np.unique(mesh.albedo, axis=0)) == 1  # constant fallback


def test_missing_material_library_is_a_warning(tmp_path):
    path = tmp_path / "nomtl.obj"
    path.write_text("mtllib gone.mtl\nusemtl red\nv 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\n"
                    "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
    mesh = load_object(path)
    assert any("material" in w for w in mesh.warnings)
    np.testing.assert_allclose(mesh.albedo, 0.8)


# -------------------------------------------------------------------- simplify
def _two_tone_sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=50.0)
    albedo = np.where(s.vertices[:, 2:3] > 0, [0.9, 0.1, 0.1], [0.1, 0.1, 0.9])
    return Mesh(s.vertices + [0, 0, 50], s.faces, albedo, name="ball", source="test")


@pytest.mark.parametrize("budget", [1000, 300])
def test_simplify_to_budget_keeps_albedo(budget):
    mesh = _two_tone_sphere()
    out = simplify(mesh, budget)
    assert 0.5 * budget <= len(out.faces) <= budget
    assert out.albedo.shape == out.vertices.shape
    top = out.vertices[:, 2] > 60
    bottom = out.vertices[:, 2] < 40
    assert top.any() and bottom.any()
    np.testing.assert_allclose(out.albedo[top], np.broadcast_to([0.9, 0.1, 0.1], (top.sum(), 3)), atol=1e-6)
    np.testing.assert_allclose(out.albedo[bottom], np.broadcast_to([0.1, 0.1, 0.9], (bottom.sum(), 3)), atol=1e-6)
    r = np.linalg.norm(out.vertices - [0, 0, 50], axis=1)
    assert np.abs(r - 50).max() < 5  # still a sphere
    assert out.bounds[0, 2] == pytest.approx(0.0, abs=1e-4)


def test_load_with_face_budget(tmp_path):
    path = tmp_path / "ball.ply"
    trimesh.creation.icosphere(subdivisions=4, radius=50.0).export(path)
    assert len(load_object(path).faces) == 5120
    assert len(load_object(path, face_budget=800).faces) <= 800


# ----------------------------------------------------------------- bad inputs
def _write(path, data):
    (path.write_bytes if isinstance(data, bytes) else path.write_text)(data)
    return path


BAD_FILES = {
    "corrupt.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n\x00\x01",
    "corrupt.glb": b"glTF" + b"\x00" * 40,
    "corrupt.off": "this is not an OFF file",
    "empty.obj": "",
    "nan.obj": "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n",
    "inf.obj": "v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n",
    "point.obj": "v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n",
    "zeros.stl": b"\x00" * 50,
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_file_raises_input_error_naming_it(tmp_path, name):
    path = _write(tmp_path / name, BAD_FILES[name])
    with pytest.raises(InputError, match=name):
        load_object(path)


def test_point_cloud_and_missing_and_unsupported(tmp_path):
    pc = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(50, 3))).export(pc)
    with pytest.raises(InputError, match=r"cloud\.ply.*point cloud"):
        load_object(pc)
    with pytest.raises(InputError, match=r"absent\.obj.*not found"):
        load_object(tmp_path / "absent.obj")
    with pytest.raises(InputError, match=r"thing\.fbx.*unsupported"):
        load_object(_write(tmp_path / "thing.fbx", "x"))
    path = tmp_path / "box.obj"
    _box().export(path)
    with pytest.raises(InputError, match="size_mm"):
        load_object(path, size_mm=-1)
    with pytest.raises(InputError, match="face_budget"):
        load_object(path, face_budget=0)


def test_open_mesh_loads_with_warning(tmp_path):
    box = _box()
    path = tmp_path / "open.ply"
    trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(path)
    mesh = load_object(path)
    assert len(mesh.faces) == 11
    assert OPEN_MESH_WARNING in mesh.warnings


def test_mesh_hash_and_bounds():
    mesh = _two_tone_sphere()
    expected = hashlib.sha256(mesh.vertices.astype(np.float32).tobytes()
                              + mesh.faces.astype(np.int32).tobytes()).hexdigest()
    assert mesh.content_hash() == expected
    moved = Mesh(mesh.vertices + [0, 0, 1e-3], mesh.faces, mesh.albedo)
    assert moved.content_hash() != mesh.content_hash()
    np.testing.assert_allclose(mesh.bounds, [[-50, -50, 0], [50, 50, 100]], atol=1e-3)


# ---------------------------------------------------------------------- teapot
def test_teapot_data_and_symmetry():
    from tools.teapot import TEAPOT_PATCHES, TEAPOT_POINTS, evaluate_patch, patch_control_points, teapot_mesh

    assert len(TEAPOT_PATCHES) == 32 and all(len(p) == 16 for p in TEAPOT_PATCHES)
    assert len(TEAPOT_POINTS) == 306
    # published values (Crow 1987): first point, the lid knob top, the spout tip
    assert TEAPOT_POINTS[0] == (1.4, 0.0, 2.4)
    assert TEAPOT_POINTS[203] == (0.0, 0.0, 3.15)
    assert TEAPOT_POINTS[187] == (3.525, -0.25, 2.49375)
    # the control points are symmetric about the plane y = 0
    pts = np.array(TEAPOT_POINTS)
    mirrored = pts * [1, -1, 1]
    assert np.min(np.linalg.norm(mirrored[:, None] - pts[None], axis=2), axis=1).max() == 0.0
    # a Bezier patch passes through its corner control points
    nets = patch_control_points()
    corners = evaluate_patch(nets[4], [0.0, 1.0], [0.0, 1.0])
    np.testing.assert_allclose(corners, nets[4][[0, 0, 3, 3], [0, 3, 0, 3]].reshape(2, 2, 3), atol=1e-12)

    v, f = teapot_mesh(segments=8)
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # Z up: bottom at z = 0
    assert v[:, 2].max() == pytest.approx(3.15)  # knob on top
    top = v[np.argmax(v[:, 2])]
    assert np.hypot(top[0], top[1]) < 1e-9
    mv = v * [1, -1, 1]
    d = np.min(np.linalg.norm(mv[:, None] - v[None], axis=2), axis=1)
    assert d.max() < 1e-9
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_winding_consistent
    # outward: on the body's widest band, normals point away from the axis
    c, n = mesh.triangles_center, mesh.face_normals
    band = (np.abs(c[:, 2] - 1.2) < 0.2) & (np.abs(c[:, 0]) < 1.5)
    assert ((n[band, :2] * c[band, :2]).sum(1) > 0).all()
    assert len(f) == 32 * 2 * 64 - 8 * 8  # pole triangles of lid and bottom dropped
    scaled, _ = teapot_mesh(segments=8, size_mm=200.0)
    assert np.ptp(scaled[:, 0]) == pytest.approx(200.0)


# ------------------------------------------------------------------ star shape
def test_real_sh_orthonormal():
    from renderer.star_shape import real_sh_basis

    # Gauss-Legendre in cos(theta) x uniform in phi: exact for degree <= 8
    t, wt = np.polynomial.legendre.leggauss(12)
    phi = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ct, ph = np.meshgrid(t, phi, indexing="ij")
    st = np.sqrt(1 - ct ** 2)
    dirs = np.stack([st * np.cos(ph), st * np.sin(ph), ct], -1).reshape(-1, 3)
    w = (wt[:, None] * np.full(phi.shape, 2 * np.pi / len(phi))[None]).reshape(-1)
    y = real_sh_basis(dirs)
    gram = (y * w[:, None]).T @ y
    np.testing.assert_allclose(gram, np.eye(25), atol=1e-12)


def test_real_sh_match_known_forms():
    from renderer.sh import sh_basis
    from renderer.star_shape import real_sh_basis

    rng = np.random.default_rng(5)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    ours = real_sh_basis(d)
    np.testing.assert_allclose(ours[:, :9], sh_basis(d), atol=2e-6)  # 6-digit constants
    np.testing.assert_allclose(ours[:, 20], 3 / 16 * math.sqrt(1 / math.pi) * (35 * z ** 4 - 30 * z ** 2 + 3), atol=1e-12)
    np.testing.assert_allclose(ours[:, 15], 0.25 * math.sqrt(35 / (2 * math.pi)) * x * (x ** 2 - 3 * y ** 2), atol=1e-12)
    np.testing.assert_allclose(ours[:, 16], 0.75 * math.sqrt(35 / math.pi) * x * y * (x ** 2 - y ** 2), atol=1e-12)


def test_star_shape_deterministic_and_eq17():
    from renderer.star_shape import real_sh_basis, star_shape_mesh

    v1, f1 = star_shape_mesh(np.random.default_rng(7))
    v2, f2 = star_shape_mesh(np.random.default_rng(7))
    v3, _ = star_shape_mesh(np.random.default_rng(8))
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(f1, f2)
    assert not np.allclose(v1, v3)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    np.testing.assert_array_equal(f1, sphere.faces)
    x = np.random.default_rng(7).uniform(-1, 1, 25)
    dirs = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    radii = np.maximum(0, real_sh_basis(dirs) @ x)
    np.testing.assert_allclose(np.linalg.norm(v1, axis=1), radii, atol=1e-12)
    # vertices are on their directions (star-shaped about the origin)
    nz = radii > 0
    np.testing.assert_allclose(v1[nz] / radii[nz, None], dirs[nz], atol=1e-12)
    assert (radii == 0).any()  # the clamp is in effect for this seed
    scaled, _ = star_shape_mesh(np.random.default_rng(7), size_mm=150.0)
    assert np.ptp(scaled, axis=0).max() == pytest.approx(150.0)
    np.testing.assert_allclose(scaled, v1 * (150.0 / np.ptp(v1, axis=0).max()), atol=1e-9)

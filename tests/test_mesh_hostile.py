"""Hostile and huge mesh files (issue 20 item 5): material and texture
references confined to the mesh's folder (nothing outside is ever opened),
the face cap checked before the heavy work, NaN coordinates named."""
from __future__ import annotations

import base64
import builtins
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from renderer import objects
from renderer.errors import InputError
from renderer.objects import DEFAULT_ALBEDO, load_object

TRI_OBJ = "mtllib {mtl}\nv 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n" \
          "usemtl red\nf 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1/1 4/4 3/3\nf 2/2 3/3 4/4\n"


def _png(path: Path, rgb=(255, 0, 0)) -> Path:
    Image.new("RGB", (4, 4), rgb).save(path)
    return path


@pytest.fixture
def layout(tmp_path):
    """tmp/secret.png, tmp/secret.mtl outside; tmp/mesh/ holds the meshes."""
    _png(tmp_path / "secret.png", (0, 255, 0))
    (tmp_path / "secret.mtl").write_text("newmtl red\nKd 0 1 0\nmap_Kd secret.png\n")
    (tmp_path / "secret.bin").write_bytes(b"\x00" * 64)
    mesh = tmp_path / "mesh"
    mesh.mkdir()
    return tmp_path


@pytest.fixture
def opened(monkeypatch):
    """Every path opened through open / io.open / os.open, resolved."""
    log: list[Path] = []
    real_open, real_io_open, real_os_open = builtins.open, io.open, os.open

    def note(file):
        if isinstance(file, (str, bytes, os.PathLike)):
            with_str = os.fsdecode(file)
            log.append(Path(with_str).resolve())

    def logged_open(file, *a, **k):
        note(file)
        return real_open(file, *a, **k)

    def logged_io_open(file, *a, **k):
        note(file)
        return real_io_open(file, *a, **k)

    def logged_os_open(path, *a, **k):
        note(path)
        return real_os_open(path, *a, **k)

    monkeypatch.setattr(builtins, "open", logged_open)
    monkeypatch.setattr(io, "open", logged_io_open)
    monkeypatch.setattr(os, "open", logged_os_open)
    return log


def _secrets_opened(log, root: Path):
    """Opened paths named secret* (all of them lie outside the mesh's folder)."""
    return [p for p in log if p.name.startswith("secret")]


def _refusal(mesh, reference):
    hits = [w for w in mesh.warnings if "refused" in w and reference in w]
    assert hits, mesh.warnings
    return hits[0]


@pytest.mark.parametrize("kind", ["dotdot", "absolute", "symlink"])
def test_texture_outside_the_folder_is_never_opened(layout, opened, kind):
    folder = layout / "mesh"
    if kind == "dotdot":
        ref = "../secret.png"
    elif kind == "absolute":
        ref = str(layout / "secret.png")
    else:
        os.symlink(layout / "secret.png", folder / "link.png")
        ref = "link.png"
    (folder / "tri.mtl").write_text(f"newmtl red\nKd 0.5 0.25 0.125\nmap_Kd {ref}\n")
    path = folder / "tri.obj"
    path.write_text(TRI_OBJ.format(mtl="tri.mtl"))
    mesh = load_object(path)
    assert not _secrets_opened(opened, layout)
    assert (folder / "tri.mtl").resolve() in opened          # the log does see what is read
    assert len(mesh.faces) == 4
    note = _refusal(mesh, ref)
    assert str(path) in note
    # the texture was skipped: the material's Kd is the plain albedo (the green secret never shows)
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to([0.5, 0.25, 0.125], mesh.albedo.shape), atol=0.005)


@pytest.mark.parametrize("kind", ["dotdot", "absolute", "symlink"])
def test_material_library_outside_the_folder_is_never_opened(layout, opened, kind):
    folder = layout / "mesh"
    if kind == "dotdot":
        ref = "../secret.mtl"
    elif kind == "absolute":
        ref = str(layout / "secret.mtl")
    else:
        os.symlink(layout / "secret.mtl", folder / "link.mtl")
        ref = "link.mtl"
    path = folder / "tri.obj"
    path.write_text(TRI_OBJ.format(mtl=ref))
    mesh = load_object(path)
    assert not _secrets_opened(opened, layout)
    assert len(mesh.faces) == 4
    _refusal(mesh, ref)
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to(DEFAULT_ALBEDO, mesh.albedo.shape), atol=1e-6)


def test_texture_in_a_subfolder_is_still_read(layout):
    folder = layout / "mesh"
    (folder / "textures").mkdir()
    _png(folder / "textures" / "red.png")
    (folder / "tri.mtl").write_text("newmtl red\nmap_Kd textures/red.png\n")
    path = folder / "tri.obj"
    path.write_text(TRI_OBJ.format(mtl="tri.mtl"))
    mesh = load_object(path)
    assert not [w for w in mesh.warnings if "refused" in w or "texture" in w], mesh.warnings
    np.testing.assert_allclose(mesh.albedo, np.broadcast_to([1.0, 0.0, 0.0], mesh.albedo.shape), atol=1e-6)


def test_resolver_refuses_urls_and_windows_paths(tmp_path):
    resolver = objects.ConfinedResolver(tmp_path / "x.obj")
    for ref in ["file:///etc/passwd", "http://example.com/t.png", "C:\\textures\\t.png", "..\\t.png",
                "a/../../t.png", "/etc/passwd"]:
        with pytest.raises(PermissionError):
            resolver.get(ref)
    assert len(resolver.refused) == 6
    with pytest.raises(FileNotFoundError):
        resolver.get("absent.png")


def _gltf(image_uri: str | None = None, buffer_uri: str | None = None) -> dict:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    uv = np.array([[0, 0], [1, 0], [0, 1]], np.float32).tobytes()
    idx = np.array([0, 1, 2, 0], np.uint16).tobytes()   # padded to 8 bytes
    blob = pos + uv + idx
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2,
                                    "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "buffers": [{"byteLength": len(blob), "uri": buffer_uri or
                     "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
                        {"buffer": 0, "byteOffset": 36, "byteLength": 24},
                        {"buffer": 0, "byteOffset": 60, "byteLength": 6}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC2"},
                      {"bufferView": 2, "componentType": 5123, "count": 3, "type": "SCALAR"}],
    }
    if image_uri is not None:
        doc["textures"] = [{"source": 0}]
        doc["images"] = [{"uri": image_uri}]
    return doc


def test_gltf_image_outside_the_folder_is_never_opened(layout, opened):
    path = layout / "mesh" / "tri.gltf"
    path.write_text(json.dumps(_gltf(image_uri="../secret.png")))
    mesh = load_object(path)
    assert not _secrets_opened(opened, layout)
    assert len(mesh.faces) == 1
    _refusal(mesh, "../secret.png")


def test_gltf_buffer_outside_the_folder_is_refused_naming_it(layout, opened):
    path = layout / "mesh" / "tri.gltf"
    path.write_text(json.dumps(_gltf(buffer_uri="../secret.bin")))
    with pytest.raises(InputError, match=r"tri\.gltf.*refused.*secret\.bin"):
        load_object(path)
    assert not _secrets_opened(opened, layout)


# ------------------------------------------------------------------ face cap
@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=1, radius=10.0)     # 80 faces


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl", ".off", ".glb"])
def test_face_cap_refuses_a_mesh_just_over_it(tmp_path, sphere, suffix):
    path = tmp_path / f"big{suffix}"
    sphere.export(path)
    assert len(sphere.faces) == 80
    with pytest.raises(InputError, match=rf"big\{suffix}.*80 faces.*79.*max_faces.*face_budget"):
        load_object(path, max_faces=79)
    assert len(load_object(path, max_faces=80).faces) == 80


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".off", ".obj"])
def test_face_cap_is_checked_from_the_header_before_parsing(tmp_path, sphere, suffix, monkeypatch):
    path = tmp_path / f"big{suffix}"
    sphere.export(path)

    def no_parse(*a, **k):
        raise AssertionError("trimesh parsed a file its header already refuses")
    monkeypatch.setattr(trimesh, "load", no_parse)
    with pytest.raises(InputError, match="header states 80 faces"):
        load_object(path, max_faces=10)


def test_face_cap_checked_after_parsing_before_the_heavy_work(tmp_path, sphere, monkeypatch):
    path = tmp_path / "big.glb"
    sphere.export(path)

    def no_weld(*a, **k):
        raise AssertionError("welded a mesh over the cap")
    monkeypatch.setattr(objects, "_weld_exact", no_weld)
    with pytest.raises(InputError, match="it has 80 faces"):
        load_object(path, max_faces=79)


def test_face_count_of_a_large_obj_is_counted_across_chunks(tmp_path):
    path = tmp_path / "many.obj"
    lines = ["v 0 0 0", "v 1 0 0", "v 0 1 0"] + ["f 1 2 3"] * 3000
    path.write_text("\n".join(lines) + "\n")
    assert objects._count_lines(path, b"f ", b"f\t") == 3000
    assert objects._stated_face_count(path, ".obj", 10) == 3000


def test_default_cap_and_bad_cap(tmp_path, sphere):
    assert objects.DEFAULT_MAX_FACES == 2_000_000
    path = tmp_path / "s.ply"
    sphere.export(path)
    assert len(load_object(path, max_faces=None).faces) == 80
    with pytest.raises(InputError, match="max_faces"):
        load_object(path, max_faces=0)


def test_progress_reports_the_stages(tmp_path, sphere):
    path = tmp_path / "s.ply"
    sphere.export(path)
    seen = []
    load_object(path, face_budget=40, progress=lambda stage, f: seen.append((stage, f)))
    stages = [s for s, _ in seen]
    assert stages[0] == "reading" and stages[-1] == "done" and "simplifying" in stages
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


# ------------------------------------------------------------- non-finite
def test_nan_vertices_message_names_the_file(tmp_path):
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], np.float32)
    path = tmp_path / "broken_scan.ply"
    trimesh.Trimesh(verts, [[0, 1, 2]], process=False).export(path)
    with pytest.raises(InputError, match=r"broken_scan\.ply.*NaN or infinity"):
        load_object(path)


# ------------------------------------------------------------- broken OBJ files (issue 16 item 5)
_TET = "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\n"
#: name -> (file text, words the one-line message must hold)
BROKEN_OBJ = {
    "index_out_of_range": (_TET + "f 1 2 3\nf 1 2 99\n", "line 6: face refers to vertex 99, but the file has 4 vertices"),
    "negative_index": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -9\n", "line 4: face refers to vertex -9"),
    "cut_in_a_vertex": (_TET + "f 1 2 3\nf 1 2 4\nv 0.5 0.", "line 7: v '0.5 0.' has 2 of 3 coordinates"),
    "garbage_vertices": ("v a b c\nf x y z\n", "line 1: 'v a b c' is not numbers"),
    "garbage_bytes": ("\x00\x01 garbage ## \nzzz\n", "contains no triangle mesh"),
}


@pytest.mark.parametrize("name", sorted(BROKEN_OBJ))
def test_a_broken_obj_is_one_line_naming_the_file_and_the_fault(tmp_path, name):
    text, words = BROKEN_OBJ[name]
    path = tmp_path / f"{name}.obj"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_object(path)
    message = str(err.value)
    assert message.startswith(str(path)) and words in message
    assert "\n" not in message
    for raw in ("IndexError", "ValueError", "Traceback", "out of bounds for axis"):
        assert raw not in message


def test_neucomp_run_names_the_broken_obj_in_one_line(tmp_path, capsys, monkeypatch):
    from app import cli
    root = Path(__file__).resolve().parents[1]
    bad = tmp_path / "broken.obj"
    bad.write_text(_TET + "f 1 2 99\n")
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    code = cli.main(["run", str(root / "resources" / "graphs" / "raw.json"), "-i",
                     str(root / "resources" / "demo" / "photo.png"), "-o", str(tmp_path / "out"), "-q",
                     "--set", f"object.path={json.dumps(str(bad))}"])
    out, err = capsys.readouterr()
    assert code == 1
    failed = [line for line in (out + err).splitlines() if "FAILED" in line]
    assert len(failed) == 1
    assert "broken.obj" in failed[0] and "face refers to vertex 99, but the file has 4 vertices" in failed[0]
    assert "IndexError" not in out + err and "Traceback" not in out + err

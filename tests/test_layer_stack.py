"""Layer stacks, checked by second readers: Debian's ``exrheader`` for channel
names, types and header attributes, and OpenEXR's plain per-channel API for
every pixel value."""
import errno
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from renderer import layer_stack
from renderer.errors import InputError
from renderer.layer_stack import read_layer_stack, split_basis, stack_basis, write_layer_stack
from file_checks import raises_naming, read_only_folder

H, W = 6, 7
RNG = np.random.default_rng(11)

needs_exrheader = pytest.mark.skipif(shutil.which("exrheader") is None, reason="exrheader is not installed")


def exrheader(path):
    """(channel name -> 16 or 32 bits, string attribute -> value) from exrheader's text."""
    text = subprocess.run(["exrheader", str(path)], check=True, capture_output=True, text=True).stdout
    channels = {m.group(1): int(m.group(2))
                for m in re.finditer(r"^ {4}(\S+), (16|32)-bit floating-point, sampling 1 1$", text, re.M)}
    strings = {m.group(1): m.group(2)
               for m in re.finditer(r'^(\S+) \(type string\): "(.*)"$', text, re.M)}
    compression = re.search(r"^compression \(type compression\): (\w+)", text, re.M).group(1)
    return channels, strings, compression


def openexr_channels(path):
    """Every channel's pixels, read with OpenEXR's per-channel API."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: ch.pixels.copy() for name, ch in f.channels().items()}


def scene_layers():
    layers = {f"C_sh{i}": RNG.normal(size=(H, W, 3)).astype(np.float32) for i in range(9)}
    layers.update({f"Sdiffn_sh{i}": RNG.normal(size=(H, W)).astype(np.float32) for i in range(9)})
    layers["A"] = RNG.random((H, W)).astype(np.float32)
    layers["I"] = (RNG.random((H, W, 3)) * 3).astype(np.float32)
    layers["M"] = RNG.random((H, W, 1)).astype(np.float32)
    layers["F"] = RNG.normal(size=(H, W, 5)).astype(np.float32)
    layers["X"] = RNG.random((H, W, 4)).astype(np.float32)
    return layers


SUFFIXES = {1: ["Y"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"], 5: ["c0", "c1", "c2", "c3", "c4"]}


def expected_channels(layers):
    """EXR channel name -> (layer, index) as SPEC section 4 spells them."""
    out = {}
    for name, arr in layers.items():
        c = 1 if arr.ndim == 2 else arr.shape[2]
        suffixes = ["A"] if name == "A" else SUFFIXES[c]
        for k, s in enumerate(suffixes):
            out[f"{name}.{s}"] = (name, k)
    return out


def plane(arr, k):
    return arr if arr.ndim == 2 else arr[:, :, k]


METADATA = {"sh": np.linspace(-1, 1, 9), "camera": {"fov_deg": 40.0, "pose": np.eye(4)},
            "generator": "datagen 1", "seed": 12345}
METADATA_JSON = {"sh": np.linspace(-1, 1, 9).tolist(), "camera": {"fov_deg": 40.0, "pose": np.eye(4).tolist()},
                 "generator": "datagen 1", "seed": 12345}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    layers = scene_layers()
    path = tmp_path_factory.mktemp("stack") / "scene_0001.exr"
    write_layer_stack(path, layers, METADATA, default_layer="I", half=True)
    return path, layers


@needs_exrheader
def test_exrheader_sees_every_channel_type_and_attribute(written):
    path, layers = written
    channels, strings, compression = exrheader(path)
    expected = {name: (16 if re.search(r"_sh\d$", layer) else 32)
                for name, (layer, _) in expected_channels(layers).items()}
    expected.update({"R": 32, "G": 32, "B": 32})  # the default layer I, unprefixed
    assert channels == expected
    assert compression == "zip"
    assert json.loads(strings["neucomp_metadata"]) == METADATA_JSON
    assert strings["neucomp_generator"] == "datagen 1"
    assert json.loads(strings["neucomp_seed"]) == 12345
    assert json.loads(strings["neucomp_camera"]) == METADATA_JSON["camera"]
    assert json.loads(strings["neucomp_sh"]) == METADATA_JSON["sh"]
    assert strings["neucomp_default_layer"] == "I"


def test_openexr_reads_every_value(written):
    path, layers = written
    raw = openexr_channels(path)
    names = expected_channels(layers)
    assert set(raw) == set(names) | {"R", "G", "B"}
    for cname, (layer, k) in names.items():
        source = plane(layers[layer], k)
        if re.search(r"_sh\d$", layer):
            assert raw[cname].dtype == np.float16
            np.testing.assert_array_equal(raw[cname], source.astype(np.float16))
            np.testing.assert_allclose(raw[cname].astype(np.float32), source, rtol=1e-3, atol=1e-4)
        else:
            assert raw[cname].dtype == np.float32
            np.testing.assert_array_equal(raw[cname], source)
    for k, c in enumerate("RGB"):
        np.testing.assert_array_equal(raw[c], layers["I"][:, :, k])


def test_read_back(written):
    path, layers = written
    stack = read_layer_stack(path)
    assert set(stack.layers) == set(layers)  # the unprefixed copy of I is not returned twice
    assert stack.default_layer == "I"
    assert stack.metadata == METADATA_JSON
    for name, arr in layers.items():
        got = stack.layer(name)
        want = arr[:, :, None] if arr.ndim == 2 else arr
        assert got.dtype == np.float32 and got.shape == want.shape
        if re.search(r"_sh\d$", name):
            np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)
        else:
            np.testing.assert_array_equal(got, want)
    assert stack.channel_names("A") == ["A"]
    assert stack.channel_names("M") == ["Y"]
    assert stack.channel_names("X") == ["R", "G", "B", "A"]
    assert stack.channel_names("F") == ["c0", "c1", "c2", "c3", "c4"]
    assert stack.path == str(path)


def test_stack_basis_orders_slices_by_basis_index(written):
    path, layers = written
    stack = read_layer_stack(path)
    raw = openexr_channels(path)
    c = stack_basis(stack, "C")
    assert c.shape == (9, H, W, 3) and c.dtype == np.float32
    s = stack_basis(stack, "Sdiffn")
    assert s.shape == (9, H, W, 1)
    for i in range(9):
        for k, ch in enumerate("RGB"):
            np.testing.assert_array_equal(c[i, :, :, k], raw[f"C_sh{i}.{ch}"].astype(np.float32))
        np.testing.assert_array_equal(s[i, :, :, 0], raw[f"Sdiffn_sh{i}.Y"].astype(np.float32))


def test_split_basis_names_and_round_trip():
    arr = RNG.normal(size=(9, H, W, 3)).astype(np.float32)
    parts = split_basis("Rglossy", arr)
    assert list(parts) == [f"Rglossy_sh{i}" for i in range(9)]
    for i in range(9):
        np.testing.assert_array_equal(parts[f"Rglossy_sh{i}"], arr[i])
    np.testing.assert_array_equal(stack_basis(parts, "Rglossy"), arr)
    assert split_basis("S", arr[..., 0])["S_sh4"].shape == (H, W, 1)
    with pytest.raises(InputError, match="Rglossy"):
        split_basis("Rglossy", arr[:8])


@needs_exrheader
def test_half_by_name_and_compression(tmp_path):
    layers = {"I": RNG.random((H, W, 3)).astype(np.float32), "C_sh0": RNG.random((H, W, 3)).astype(np.float32)}
    path = tmp_path / "named.exr"
    write_layer_stack(path, layers, half=["I"], compression="none")
    channels, strings, compression = exrheader(path)
    assert channels == {"I.R": 16, "I.G": 16, "I.B": 16, "C_sh0.R": 32, "C_sh0.G": 32, "C_sh0.B": 32}
    assert compression == "none"
    assert json.loads(strings["neucomp_metadata"]) == {}
    write_layer_stack(path, layers)  # default: nothing half, overwrite in place
    channels, _, _ = exrheader(path)
    assert set(channels.values()) == {32}
    assert read_layer_stack(path).default_layer is None


def test_foreign_unprefixed_channels_become_rgba(tmp_path):
    rgb = RNG.random((H, W, 3)).astype(np.float32)
    diffuse = RNG.random((H, W, 3)).astype(np.float32)
    chans = {c: rgb[:, :, k].copy() for k, c in enumerate("RGB")}
    chans["A"] = np.ones((H, W), np.float32)
    chans.update({f"ViewLayer.Diffuse.{c}": diffuse[:, :, k].copy() for k, c in enumerate("RGB")})
    chans["depth.Z"] = np.full((H, W), 2.5, np.float32)
    path = tmp_path / "nuke.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, chans).write(str(path))
    stack = read_layer_stack(path)
    assert set(stack.layers) == {"rgba", "ViewLayer.Diffuse", "depth"}
    assert stack.default_layer == "rgba" and stack.metadata == {}
    assert stack.channel_names("rgba") == ["R", "G", "B", "A"]
    np.testing.assert_array_equal(stack.layers["rgba"][..., :3], rgb)
    np.testing.assert_array_equal(stack.layers["ViewLayer.Diffuse"], diffuse)
    assert stack.channel_names("depth") == ["Z"]


def test_edited_default_channels_are_not_dropped(tmp_path):
    # The header records I as the default layer, but the unprefixed channels differ from it.
    i = RNG.random((H, W, 3)).astype(np.float32)
    chans = {f"I.{c}": i[:, :, k].copy() for k, c in enumerate("RGB")}
    chans.update({c: (i[:, :, k] + 1).copy() for k, c in enumerate("RGB")})
    path = tmp_path / "edited.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "neucomp_default_layer": "I"}, chans).write(str(path))
    stack = read_layer_stack(path)
    assert set(stack.layers) == {"I", "rgba"}
    np.testing.assert_array_equal(stack.layers["rgba"], i + 1)


# --------------------------------------------------------------------------- errors

def test_read_errors_name_the_file(tmp_path):
    assert "does not exist" in raises_naming("gone.exr", read_layer_stack, tmp_path / "gone.exr")
    folder = tmp_path / "dir.exr"
    folder.mkdir()
    raises_naming(folder, read_layer_stack, folder)
    empty = tmp_path / "empty.exr"
    empty.write_bytes(b"")
    assert "empty" in raises_naming(empty, read_layer_stack, empty)
    png = tmp_path / "photo.exr"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    assert "not an OpenEXR" in raises_naming(png, read_layer_stack, png)

    good = tmp_path / "good.exr"
    write_layer_stack(good, {"I": RNG.random((40, 30, 3)).astype(np.float32)})
    data = good.read_bytes()
    cut = tmp_path / "cut.exr"
    for keep in (0.05, 0.5, 0.95):
        cut.write_bytes(data[:int(len(data) * keep)])
        assert "truncated or corrupt" in raises_naming(cut, read_layer_stack, cut)
    stack = read_layer_stack(good)
    assert "C_sh3" in raises_naming(good, stack.layer, "C_sh3")
    assert "C_sh0" in raises_naming(good, stack_basis, stack, "C")
    assert "30 x 40" in raises_naming(good, read_layer_stack, good, max_pixels=100)


def test_bad_json_metadata_is_reported(tmp_path):
    path = tmp_path / "badmeta.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
                  "neucomp_metadata": "{not json"}, {"Y": np.zeros((2, 2), np.float32)}).write(str(path))
    assert "neucomp_metadata" in raises_naming(path, read_layer_stack, path)


def test_multipart_file_refused(tmp_path):
    parts = [OpenEXR.Part({"type": OpenEXR.scanlineimage, "compression": OpenEXR.ZIP_COMPRESSION, "name": n},
                          {"Y": np.zeros((2, 2), np.float32)}) for n in ("left", "right")]
    path = tmp_path / "stereo.exr"
    OpenEXR.File(parts).write(str(path))
    assert "2 parts" in raises_naming(path, read_layer_stack, path)


@pytest.mark.parametrize("layers,kwargs,fragment", [
    ({}, {}, "no layers"),
    ({"I": np.zeros((4, 4, 3)), "A": np.zeros((4, 5))}, {}, "5 x 4"),
    ({"C.sh0": np.zeros((4, 4))}, {}, "C.sh0"),
    ({"I": np.full((4, 4, 3), np.nan)}, {}, "NaN"),
    ({"C_sh0": np.full((4, 4, 3), 1e6)}, {"half": True}, "half"),
    ({"I": np.zeros((4, 4, 3))}, {"half": ["J"]}, "J"),
    ({"A": np.zeros((4, 4))}, {"default_layer": "A"}, "3 (RGB) or 4"),
    ({"I": np.zeros((4, 4, 3))}, {"default_layer": "B"}, "'B'"),
    ({"I": np.zeros((4, 4, 3))}, {"compression": "lzma"}, "lzma"),
    ({"I": np.zeros((4, 4, 3))}, {"metadata": {"metadata": 1}}, "reserved"),
    ({"I": np.zeros((4, 4, 3))}, {"metadata": {"f": object()}}, "JSON"),
    ({"I": np.zeros((4, 4, 3))}, {"metadata": {"x": float("nan")}}, "JSON"),
])
def test_write_errors_name_the_file(tmp_path, layers, kwargs, fragment):
    path = tmp_path / "bad.exr"
    metadata = kwargs.pop("metadata", None)
    message = raises_naming(path, write_layer_stack, path, layers, metadata, **kwargs)
    assert fragment in message
    assert list(tmp_path.iterdir()) == []


def test_write_path_errors(tmp_path):
    layers = {"I": np.zeros((2, 2, 3), np.float32)}
    assert ".exr" in raises_naming("stack.png", write_layer_stack, tmp_path / "stack.png", layers)
    assert "does not exist" in raises_naming("s.exr", write_layer_stack, tmp_path / "nope" / "s.exr", layers)


def test_failed_write_leaves_previous_file_untouched(tmp_path, monkeypatch):
    path = tmp_path / "scene.exr"
    write_layer_stack(path, {"I": np.ones((2, 2, 3), np.float32)})
    previous = path.read_bytes()

    class Exploding:
        def __init__(self, header, channels):
            pass

        def write(self, out):
            out.write(b"\x76\x2f\x31\x01 half a file")
            raise RuntimeError("killed")
    monkeypatch.setattr(layer_stack.OpenEXR, "File", Exploding)
    assert "killed" in raises_naming(path, write_layer_stack, path, {"I": np.zeros((2, 2, 3), np.float32)})
    assert path.read_bytes() == previous
    assert [p.name for p in tmp_path.iterdir()] == ["scene.exr"]


def test_full_disk_error_gives_the_system_reason(tmp_path, monkeypatch):
    path = tmp_path / "scene.exr"
    write_layer_stack(path, {"I": np.ones((2, 2, 3), np.float32)})
    previous = path.read_bytes()
    real_write = os.write
    written = []

    def filling_disk(fd, data):     # the disk fills up after the first 100 bytes
        if written:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written.append(real_write(fd, bytes(data[:100])))
        return written[-1]
    monkeypatch.setattr(layer_stack.os, "write", filling_disk)
    with pytest.raises(InputError) as info:
        write_layer_stack(path, {"I": RNG.random((64, 64, 3)).astype(np.float32)})
    monkeypatch.undo()
    message = str(info.value)
    assert str(path) in message and "No space left on device" in message, message
    assert info.value.__cause__.errno == errno.ENOSPC
    assert written == [100]
    assert path.read_bytes() == previous
    assert [p.name for p in tmp_path.iterdir()] == ["scene.exr"]


def test_file_size_limit_gives_the_system_reason(tmp_path):
    """A real refusal by the kernel (RLIMIT_FSIZE: EFBIG), in a child process."""
    path = tmp_path / "big.exr"
    script = f"""
import resource
import numpy as np
from renderer.errors import InputError
from renderer.layer_stack import write_layer_stack
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
try:
    write_layer_stack({str(path)!r}, {{"I": np.random.default_rng(1).random((64, 64, 3)).astype(np.float32)}})
except InputError as exc:
    print("InputError:", exc, "| errno", exc.__cause__.errno)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                         cwd=Path(layer_stack.__file__).parents[1])
    assert out.returncode == 0, out.stderr
    assert f"InputError: could not write {path}: {os.strerror(errno.EFBIG)} | errno {errno.EFBIG}" in out.stdout
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs POSIX permissions and a non-root user")
def test_read_only_folder_gives_the_system_reason(tmp_path):
    with read_only_folder(tmp_path, 0o500) as folder:
        message = raises_naming("s.exr", write_layer_stack, folder / "s.exr", {"I": np.zeros((2, 2, 3), np.float32)})
    assert os.strerror(errno.EACCES) in message
    assert list(folder.iterdir()) == []


def test_written_bytes_are_openexrs_own_file_output(tmp_path, monkeypatch):
    """Encoding in memory and writing with Python gives the bytes OpenEXR writes to a file itself."""
    layers = scene_layers()
    ours = tmp_path / "ours.exr"
    write_layer_stack(ours, layers, {"seed": 3}, default_layer="I", half=True)
    captured = {}
    real = OpenEXR.File

    class Recording(real):
        def __init__(self, header, channels):
            captured["args"] = (dict(header), {k: v.copy() for k, v in channels.items()})
            super().__init__(header, channels)
    monkeypatch.setattr(layer_stack.OpenEXR, "File", Recording)
    write_layer_stack(tmp_path / "again.exr", layers, {"seed": 3}, default_layer="I", half=True)
    monkeypatch.undo()
    real(*captured["args"]).write(str(tmp_path / "theirs.exr"))
    assert ours.read_bytes() == (tmp_path / "theirs.exr").read_bytes()


def test_caller_arrays_are_not_modified(tmp_path):
    layers = {"I": RNG.random((H, W, 3)).astype(np.float32)}
    before = layers["I"].copy()
    write_layer_stack(tmp_path / "s.exr", layers, default_layer="I")
    assert isinstance(layers["I"], np.ndarray)
    np.testing.assert_array_equal(layers["I"], before)


def test_stacks_and_images_declare_their_primaries(tmp_path):
    """SPEC section 4: every EXR written says its primaries (linear Rec. 709, D65), read back
    by OpenEXR and by a second reader, the openexr package's exrheader."""
    import shutil
    import subprocess

    import OpenEXR

    from renderer.image_io import write_image
    write_layer_stack(tmp_path / "s.exr", {"B": np.zeros((4, 4, 3), np.float32)}, {})
    write_image(tmp_path / "i.exr", np.zeros((4, 4, 3), np.float32))
    for name in ("s.exr", "i.exr"):
        got = OpenEXR.File(str(tmp_path / name)).header()["chromaticities"]
        np.testing.assert_allclose(got, (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290), atol=1e-6)
        if shutil.which("exrheader"):
            text = subprocess.run(["exrheader", str(tmp_path / name)], capture_output=True, text=True).stdout
            assert "red   (0.64 0.33)" in text and "white (0.3127 0.329)" in text

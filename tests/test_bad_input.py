"""Issue 20 items 3 and 4: images refused before they are decoded, and a batch
that survives its worst photo.  One test per failure seen in the issue."""
import json
import os
import struct
import subprocess
import sys
import threading
import zlib
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest

import renderer.atomic
from app.cli import main
from nodes import batch
from nodes.batch import remove_stale_temporaries, replay
from nodes.graph_file import load_graph
from nodes.library.io_nodes import LOAD_IMAGE, MAX_PHOTO_ASPECT
from renderer import image_io
from renderer.errors import InputError
from renderer.image_io import probe_image, read_image, write_image
from renderer.realtime_view import MAX_NET_ASPECT, NET_SHORT_SIDE, net_size
from file_checks import raises_naming

ROOT = Path(__file__).resolve().parents[1]

#: photo → blend → viewer: the composite equals the photo.
PASS_THROUGH = {
    "schema": 1,
    "nodes": {
        "photo": {"type": "load_image", "params": {"path": "x.png"}},
        "blend": {"type": "blend", "inputs": {"background": ["photo", "image"]}},
        "viewer": {"type": "viewer", "inputs": {"image": ["blend", "composite"]}},
    },
}

#: A function for a subprocess: its own peak resident memory in kB.
PEAK_KB_CODE = """def peak_kb():
    # VmHWM: this process's own peak (ru_maxrss keeps the forking parent's across exec on Linux)
    try:
        with open('/proc/self/status') as fh:
            return next(int(l.split()[1]) for l in fh if l.startswith('VmHWM:'))
    except (OSError, StopIteration, ValueError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
"""


def png_chunk(ctype: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + ctype + data + struct.pack(">I", zlib.crc32(ctype + data))


def tiny_png_claiming(width: int, height: int) -> bytes:
    """A 1-row PNG whose IHDR claims ``width`` x ``height`` (a few dozen bytes)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", zlib.compress(b"\0" * 4))
            + png_chunk(b"IEND", b""))


def encoded(ext: str, shape=(24, 32, 3)) -> bytes:
    img = (np.random.default_rng(3).random(shape) * 255).astype(np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def in_thread(fn, timeout: float):
    """(finished, result or exception) of ``fn()`` run in a daemon thread."""
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["value"] = exc
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    return not thread.is_alive(), box.get("value")


class Ctx:
    """The little of a node context that load_image uses."""

    node_id = "photo"

    def resolve(self, path):
        return path


def load_photo(path, **params):
    values = {"path": str(path), "max_megapixels": 64.0, "downscale": False}
    values.update(params)
    return LOAD_IMAGE.execute(Ctx(), {}, values)


def graph_file(tmp_path) -> Path:
    path = tmp_path / "pass.json"
    path.write_text(json.dumps(PASS_THROUGH))
    return path


def photos(folder: Path, count: int = 3) -> list[Path]:
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(0)
    out = []
    for k in range(count):
        write_image(folder / f"p{k}.png", rng.random((12, 16, 3), dtype=np.float32))
        out.append(folder / f"p{k}.png")
    return out


# --------------------------------------------------------------------------- not a regular file

@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
def test_a_fifo_named_photo_png_is_refused_without_hanging(tmp_path):
    fifo = tmp_path / "photo.png"
    os.mkfifo(fifo)
    try:
        finished, value = in_thread(lambda: read_image(fifo), timeout=10)
        assert finished, "reading a FIFO hung"
        assert isinstance(value, InputError) and "photo.png" in str(value) and "pipe" in str(value), value
        finished, value = in_thread(lambda: probe_image(fifo), timeout=10)
        assert finished and isinstance(value, InputError)
    finally:
        # Unblock a reader that might still wait on the pipe (then it reads EOF).
        try:
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
    # In a batch: the FIFO is one failure, the others are written.
    good = photos(tmp_path / "in", 2)
    finished, value = in_thread(lambda: replay(load_graph(graph_file(tmp_path)), [good[0], fifo, good[1]],
                                               tmp_path / "out"), timeout=60)
    assert finished, "a batch with a FIFO hung"
    assert not isinstance(value, BaseException), value
    assert sorted(value.written) == sorted(map(str, good))
    assert [p for p, _ in value.failures] == [str(fifo)] and "pipe" in value.failures[0][1]


def test_a_folder_and_a_device_named_as_images_are_refused(tmp_path):
    folder = tmp_path / "x.png"
    folder.mkdir()
    assert "folder" in raises_naming(folder, read_image, folder)
    if os.path.exists("/dev/null"):
        device = tmp_path / "dev.jpg"
        device.symlink_to("/dev/null")
        assert "device" in raises_naming(device, read_image, device)


# --------------------------------------------------------------------------- truncation

@pytest.mark.parametrize("cut", [2, 10, 100, 0.5, 0.9])
def test_a_truncated_jpeg_is_refused(tmp_path, cut):
    data = encoded(".jpg", (64, 80, 3))
    keep = len(data) - cut if isinstance(cut, int) else int(len(data) * cut)
    path = tmp_path / "cut.jpg"
    path.write_bytes(data[:keep])
    assert "truncated or corrupt" in raises_naming(path, read_image, path)


def test_a_truncated_png_and_exr_are_refused(tmp_path):
    data = encoded(".png", (64, 80, 3))
    for keep in (len(data) - 12, len(data) - 1, len(data) // 2, 40):
        path = tmp_path / "cut.png"
        path.write_bytes(data[:keep])
        raises_naming(path, read_image, path)
    exr = tmp_path / "cut.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {c: np.random.default_rng(1).random((64, 80)).astype(np.float32) for c in "RGB"}).write(str(exr))
    whole = exr.read_bytes()
    for keep in (len(whole) - 1, len(whole) // 2, 30):
        exr.write_bytes(whole[:keep])
        raises_naming(exr, read_image, exr)


# --------------------------------------------------------------------------- aspect ratio

@pytest.mark.parametrize("width,height", [(4000, 2), (1, 1000), (17, 1)])
def test_an_extreme_aspect_ratio_photo_is_refused_at_load(tmp_path, width, height):
    path = tmp_path / f"strip_{width}x{height}.png"
    write_image(path, np.full((height, width, 3), 0.5, np.float32))
    message = raises_naming(path, load_photo, path)
    assert "aspect ratio" in message and f"{MAX_PHOTO_ASPECT:g}:1" in message
    # read_image itself reads it (panoramas and backgrounds have no such rule)
    assert read_image(path).width == width


def test_an_aspect_ratio_at_the_limit_loads(tmp_path):
    path = tmp_path / "wide.png"
    write_image(path, np.full((2, 32, 3), 0.25, np.float32))
    out = load_photo(path)
    assert out["image"].shape == (2, 32, 3) and out["alpha"].shape == (2, 32, 1)


def test_network_size_is_bounded_for_any_aspect():
    cap = MAX_NET_ASPECT * NET_SHORT_SIDE * NET_SHORT_SIDE
    for width, height in [(4000, 2), (2, 4000), (1, 1000), (1000, 1), (65535, 1), (1, 1), (3, 7),
                          (1280, 720), (2048, 128), (2049, 128), (100000, 99999)]:
        w, h = net_size(width, height)
        assert 1 <= w and 1 <= h and w * h <= cap, (width, height, w, h)
        # the aspect ratio is kept (to the rounding of the short side)
        assert (w >= h) == (width >= height)
        if max(width, height) <= MAX_NET_ASPECT * min(width, height):
            assert min(w, h) == NET_SHORT_SIDE
    assert net_size(4000, 2) == (2048, 1) and net_size(1, 1000) == (2, 2048)
    assert net_size(1280, 720) == (228, 128)   # unchanged for photos


# --------------------------------------------------------------------------- pixel limit, memory errors

def test_a_64_megapixel_photo_is_refused_by_default_with_a_clear_message(tmp_path, monkeypatch):
    path = tmp_path / "big.png"
    path.write_bytes(tiny_png_claiming(9248, 6936))   # 64.1 megapixels, as a phone's full-resolution mode
    monkeypatch.setattr(image_io.cv2, "imdecode", lambda *a, **k: pytest.fail("the image was decoded"))
    message = raises_naming(path, load_photo, path)
    assert "9248 x 6936" in message and "64.1 megapixels" in message and "limit of 64 megapixels" in message
    assert "--set photo.max_megapixels=" in message and "--set photo.downscale=true" in message
    # the reader's own limit (64 Mi pixels, used by the GUI and layer stacks) works from the header too
    path.write_bytes(tiny_png_claiming(10000, 8000))
    assert "10000 x 8000 = 80,000,000 pixels" in raises_naming(path, read_image, path)


def test_a_memory_error_in_the_image_writer_does_not_abort_the_batch(tmp_path, monkeypatch, capsys):
    good = photos(tmp_path / "in", 4)
    real = image_io.write_image

    def write(path, *args, **kwargs):
        if Path(path).stem == "p1":
            raise MemoryError()
        if Path(path).stem == "p2":
            raise RuntimeError("a bug in the writer")
        return real(path, *args, **kwargs)
    monkeypatch.setattr(image_io, "write_image", write)
    result = replay(load_graph(graph_file(tmp_path)), good, tmp_path / "out")
    assert sorted(result.written) == [str(good[0]), str(good[3])]
    failures = dict(result.failures)
    assert "out of memory" in failures[str(good[1])] and "max_megapixels" in failures[str(good[1])]
    assert "RuntimeError: a bug in the writer" in failures[str(good[2])]
    # the command line: every photo tried, a summary of the failures, exit 1, no traceback
    code = main(["run", str(graph_file(tmp_path)), "--input", *map(str, good), "--output", str(tmp_path / "o2"), "-q"])
    err = capsys.readouterr().err
    assert code == 1
    assert "2 photo(s) written" in err and "2 failed" in err and "FAILED" in err and "p1.png" in err
    assert "Traceback" not in err


def test_a_memory_error_while_decoding_is_one_photos_failure(tmp_path, monkeypatch):
    good = photos(tmp_path / "in", 2)

    def decode(*args, **kwargs):
        raise MemoryError()
    monkeypatch.setattr(image_io, "_decode_cv2", decode)
    result = replay(load_graph(graph_file(tmp_path)), good, tmp_path / "out")
    assert not result.written and len(result.failures) == 2
    assert all("out of memory" in m for _, m in result.failures)


# --------------------------------------------------------------------------- header first

def _sparse(path: Path, head: bytes, size: int) -> bool:
    with open(path, "wb") as fh:
        fh.write(head)
        fh.truncate(size)
    return path.stat().st_blocks * 512 < 64 << 20   # really sparse here


def test_a_7_gb_sparse_file_is_not_read_whole(tmp_path):
    png, jpg, junk = tmp_path / "sparse.png", tmp_path / "sparse.jpg", tmp_path / "sparse_junk.png"
    size = 7 << 30
    jpeg = encoded(".jpg")
    if not all([_sparse(png, tiny_png_claiming(4000, 3000), size), _sparse(jpg, jpeg[:len(jpeg) // 2], size),
                _sparse(junk, b"", size)]):
        pytest.skip("this file system has no sparse files")
    code = (   # bytes read (/proc/self/io rchar: every read() of the process) and peak memory, not seconds
        "import resource, sys, time\n"
        "from renderer.image_io import read_image\n"
        "from renderer.errors import InputError\n"
        "def rchar():\n"
        "    try:\n"
        "        with open('/proc/self/io') as fh:\n"
        "            return next(int(l.split()[1]) for l in fh if l.startswith('rchar:'))\n"
        "    except (OSError, StopIteration, ValueError):\n"
        "        return None\n"
        "t, r = time.perf_counter(), rchar()\n"
        "for p in sys.argv[1:]:\n"
        "    try:\n"
        "        read_image(p)\n"
        "        print('READ', p)\n"
        "    except InputError as exc:\n"
        "        print('REFUSED', exc)\n"
        "after = rchar()\n"
        "print('READ_BYTES', -1 if r is None or after is None else after - r)\n"
        "print('SECONDS', time.perf_counter() - t)\n"
        + "".join(l + "\n" for l in PEAK_KB_CODE.splitlines()) +
        "print('PEAK_KB', peak_kb())\n")
    out = subprocess.run([sys.executable, "-c", code, str(png), str(jpg), str(junk)], capture_output=True,
                         text=True, cwd=ROOT, timeout=120, check=True).stdout
    lines = out.splitlines()
    refused = [line for line in lines if line.startswith("REFUSED")]
    assert len(refused) == 3, out
    assert "sparse.png is 7,516,192,768 bytes, more than any 4000 x 3000 PNG image can be" in refused[0]
    assert "sparse.jpg" in refused[1] and "bytes, more than any" in refused[1]
    assert "sparse_junk.png is not a valid PNG" in refused[2]
    read_bytes = int(next(line for line in lines if line.startswith("READ_BYTES")).split()[1])
    peak_kb = int(next(line for line in lines if line.startswith("PEAK_KB")).split()[1])
    print(next(line for line in lines if line.startswith("SECONDS")))       # a figure, not a check
    assert peak_kb < 600 * 1024, out
    assert read_bytes < 64 << 20, out       # -1 where /proc/self/io is missing: peak memory alone then


def test_dimensions_are_checked_from_the_header_before_the_file_is_read(tmp_path, monkeypatch):
    path = tmp_path / "huge.png"
    path.write_bytes(tiny_png_claiming(100000, 100000) + b"\0" * 100000)
    reads = []
    real_read = image_io._Head.read
    monkeypatch.setattr(image_io._Head, "read", lambda self, offset, count: reads.append(count)
                        or real_read(self, offset, count))
    monkeypatch.setitem(image_io._HEADER_SIZE, "png", lambda *a: pytest.fail("the whole file was walked"))
    monkeypatch.setattr(image_io.cv2, "imdecode", lambda *a, **k: pytest.fail("the image was decoded"))
    assert "100000 x 100000" in raises_naming(path, read_image, path)
    assert sum(reads) < 100                # refused on the header's word: the rest was never read
    info = probe_image(path)
    assert (info.kind, info.width, info.height) == ("png", 100000, 100000)


def test_a_file_too_large_for_its_dimensions_is_refused(tmp_path):
    path = tmp_path / "padded.png"
    data = encoded(".png", (4, 4, 3))
    # a valid PNG followed by 70 MB of ancillary chunks: no 4 x 4 image needs that
    filler = png_chunk(b"tEXt", b"k\0" + b"x" * (1 << 20))
    path.write_bytes(data[:-12] + filler * 70 + data[-12:])
    assert "more than any 4 x 4 PNG image can be" in raises_naming(path, read_image, path)


def test_exr_channels_that_would_not_fit_in_memory_are_refused_before_decoding(tmp_path, monkeypatch):
    path = tmp_path / "many.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {f"c{k:02d}": np.zeros((10, 10), np.float32) for k in range(40)}).write(str(path))
    monkeypatch.setattr(image_io, "read_exr_channels", lambda *a: pytest.fail("decoded"))
    message = raises_naming(path, read_image, path, max_pixels=200)
    assert "160 bytes of channels per pixel" in message


# --------------------------------------------------------------------------- batch output folder

def test_an_output_path_equal_to_an_input_is_refused(tmp_path, capsys):
    good = photos(tmp_path / "in", 2)
    before = [p.read_bytes() for p in good]
    graph = str(graph_file(tmp_path))
    code = main(["run", graph, "--input", *map(str, good), "--output", str(tmp_path / "in"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "would overwrite the input photo" in err and "p0.png" in err
    # the same folder reached through a symlink and a relative path
    (tmp_path / "link").symlink_to(tmp_path / "in")
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        code = main(["run", graph, "--input", "in/p0.png", "--output", "link/../link", "-q"])
    finally:
        os.chdir(cwd)
    assert code == 2 and "would overwrite" in capsys.readouterr().err
    assert [p.read_bytes() for p in good] == before
    # another format into the same folder is fine
    assert main(["run", graph, "--input", str(good[0]), "--output", str(tmp_path / "in"), "--format", "tif",
                 "-q"]) == 0
    assert (tmp_path / "in" / "p0.tif").is_file()


STALE = [".p0.png.tmp-abcd1234.png", ".p0.png.k2j4h5g6.png", ".old.exr.tmp-zz_99xy0.exr"]
KEPT = [".hidden", "notes.txt", ".p0.png", "p0.png.k2j4h5g6.png", ".config.json.abcdefgh.json.bak"]


def test_a_stale_temporary_of_an_interrupted_run_is_removed(tmp_path):
    good = photos(tmp_path / "in", 1)
    out = tmp_path / "out"
    out.mkdir()
    for name in STALE + KEPT:
        (out / name).write_bytes(b"partial")
    assert main(["run", str(graph_file(tmp_path)), "--input", str(good[0]), "--output", str(out), "-q"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert not set(STALE) & set(names)
    assert set(KEPT) <= set(names) and "p0.png" in names


def test_stale_temporaries_are_matched_by_name_without_the_atomic_helper(tmp_path, monkeypatch):
    monkeypatch.delattr(renderer.atomic, "remove_stale_temporaries", raising=False)
    for name in STALE + KEPT:
        (tmp_path / name).write_bytes(b"partial")
    (tmp_path / ".dir.png.tmp-abcd1234.png").mkdir()
    removed = remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted(STALE)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(KEPT + [".dir.png.tmp-abcd1234.png"])
    assert batch._TEMPORARY.fullmatch(".a.b.png.0123abcd.png")


def test_a_second_run_into_the_same_output_folder_is_refused(tmp_path):
    from renderer.folder_lock import FolderLockedError, folder_lock
    good = photos(tmp_path / "in", 1)
    with folder_lock(tmp_path / "out", "another neucomp run"):
        with pytest.raises(FolderLockedError) as info:
            replay(load_graph(graph_file(tmp_path)), good, tmp_path / "out")
    assert "in use by another run" in str(info.value) and not (tmp_path / "out" / "p0.png").exists()
    assert replay(load_graph(graph_file(tmp_path)), good, tmp_path / "out").ok
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["p0.png"]

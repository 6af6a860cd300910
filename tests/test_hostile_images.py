"""A hostile corpus for the image reader: every file gives either the right
image or the project's InputError naming the file, never another exception
and never a hang; the files that claim huge dimensions cost no memory.

The corpus (generated here, in a temporary folder) has truncated PNG, JPEG,
TIFF, OpenEXR and Radiance HDR files cut at several points, empty files,
wrong content under an image name, tiny files whose headers claim huge
dimensions, unusual but valid layouts (16-bit, palette, grey+alpha, 1-bit,
interlaced PNG; CMYK and grey JPEG; EXR with only Y, only Z, 40 channels, a
layer, half floats), broken HDR headers and things that are not files at all
(a folder, a named pipe, a device, a dangling link)."""
import io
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

from renderer.colour import srgb_to_linear
from renderer.errors import InputError
from renderer.image_io import read_image

ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(20)
#: (H, W) of the base images the truncated copies are cut from.
SHAPE = (48, 64)
REFUSE = "refuse"

from test_bad_input import PEAK_KB_CODE  # noqa: E402  (the subprocess peak-memory probe)


# --------------------------------------------------------------------------- encoders

def png_chunk(ctype: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + ctype + data + struct.pack(">I", zlib.crc32(ctype + data))


def png(rows: list[bytes], width: int, height: int, depth: int, colour: int, extra: bytes = b"") -> bytes:
    """A PNG by hand: ``rows`` are the packed sample bytes of each row (filter 0 is added)."""
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    raw = b"".join(b"\x00" + r for r in rows)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + extra + png_chunk(b"IDAT", zlib.compress(raw))
            + png_chunk(b"IEND", b""))


def cv2_bytes(ext: str, img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def exr_bytes(channels: dict, tmp: Path) -> bytes:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(tmp))
    data = tmp.read_bytes()
    tmp.unlink()
    return data


def patch_exr_window(data: bytes, window) -> bytes:
    key = b"dataWindow\0box2i\0" + struct.pack("<i", 16)
    at = data.index(key) + len(key)
    return data[:at] + struct.pack("<4i", *window) + data[at + 16:]


def tiny_tiff(width: int, height: int, pixels: bytes) -> bytes:
    """An uncompressed 8-bit RGB classic TIFF with one strip (IFD first)."""
    entries = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 2),
               (273, 4, 1, 0), (277, 3, 1, 3), (278, 4, 1, height), (279, 4, 1, len(pixels))]
    ifd_size = 2 + 12 * len(entries) + 4
    data_at = 8 + ifd_size
    entries[5] = (273, 4, 1, data_at)
    out = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", len(entries))
    for tag, typ, n, value in entries:
        out += struct.pack("<HHI", tag, typ, n) + (struct.pack("<HH", value, 0) if typ == 3 else struct.pack("<I", value))
    return out + struct.pack("<I", 0) + pixels


def linear8(v) -> np.ndarray:
    return srgb_to_linear(np.asarray(v, np.float64) / 255.0)


# --------------------------------------------------------------------------- the corpus

def build_corpus(folder: Path) -> dict[str, tuple[Path, object]]:
    """name → (path, expectation): REFUSE, or a function that checks the Image."""
    cases: dict[str, tuple[Path, object]] = {}

    def add(name: str, data: bytes, expect):
        path = folder / name
        path.write_bytes(data)
        cases[name] = (path, expect)

    h, w = SHAPE
    img8 = (RNG.random((h, w, 3)) * 255).astype(np.uint8)
    bases = {
        "png": cv2_bytes(".png", img8),
        "jpg": cv2_bytes(".jpg", img8),
        "tif": tiny_tiff(w, h, img8.tobytes()),
        "exr": exr_bytes({c: RNG.random((h, w)).astype(np.float32) for c in "RGB"}, folder / "t.exr"),
        "hdr": cv2_bytes(".hdr", RNG.random((h, w, 3)).astype(np.float32)),
    }
    # truncated at several points: always refused
    for ext, data in bases.items():
        for cut in (1, 8, 0.1, 0.25, 0.5, 0.75, 0.95, -1):
            keep = len(data) - 1 if cut == -1 else (cut if isinstance(cut, int) else int(len(data) * cut))
            add(f"cut_{ext}_{cut}.{ext}", data[:keep], REFUSE)
        add(f"empty.{ext}", b"", REFUSE)

    # wrong content under an image name
    add("text.png", b"this is not an image at all\n" * 10, REFUSE)
    add("random.jpg", RNG.integers(0, 256, 5000, dtype=np.uint8).tobytes(), REFUSE)
    add("gif.png", b"GIF89a\x01\x00\x01\x00\x00\x00\x00;", REFUSE)
    add("bmp.png", cv2_bytes(".bmp", img8), REFUSE)
    add("html.jpg", b"<!DOCTYPE html><html><body>404</body></html>", REFUSE)
    add("png_magic_only.png", b"\x89PNG\r\n\x1a\n", REFUSE)
    add("jpeg_soi_only.jpg", b"\xff\xd8\xff", REFUSE)
    add("exr_magic_only.exr", b"\x76\x2f\x31\x01\x02\x00\x00\x00", REFUSE)
    ref_jpg = cv2.imdecode(np.frombuffer(bases["jpg"], np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    add("jpeg_named.png", bases["jpg"], lambda im: np.allclose(im.rgb, linear8(ref_jpg), atol=1e-6))
    add("png_named.exr", bases["png"], lambda im: np.allclose(im.rgb, linear8(img8[:, :, ::-1]), atol=1e-6))
    add("corrupt_idat.png", png([b"\x07" * 10] * 4, 4, 4, 8, 2), REFUSE)

    # tiny files whose headers claim huge dimensions: refused before decoding
    add("huge_ihdr.png", png([b"\0\0\0"], 100000, 100000, 8, 2), REFUSE)
    add("huge_ihdr_max.png", png([b"\0\0\0"], 2**31 - 1, 2**31 - 1, 16, 6), REFUSE)
    add("huge_ihdr_strip.png", png([b"\0\0\0"], 2**31 - 1, 1, 8, 2), REFUSE)
    jpg = bytearray(bases["jpg"])
    sof = jpg.index(b"\xff\xc0")
    jpg[sof + 5:sof + 9] = struct.pack(">HH", 65535, 65535)
    add("huge_sof.jpg", bytes(jpg), REFUSE)
    jpg[sof + 5:sof + 9] = struct.pack(">HH", 0, 640)
    add("zero_height_sof.jpg", bytes(jpg), REFUSE)
    add("huge_window.exr", patch_exr_window(bases["exr"], (0, 0, 99999, 99999)), REFUSE)
    add("extreme_window.exr", patch_exr_window(bases["exr"], (-2**31, -2**31, 2**31 - 1, 2**31 - 1)), REFUSE)
    add("negative_window.exr", patch_exr_window(bases["exr"], (0, 0, -5, -5)), REFUSE)
    add("huge.tif", tiny_tiff(100000, 100000, b"\0" * 30), REFUSE)
    add("huge.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n" + b"\0" * 64, REFUSE)

    # unusual but valid layouts: the right image
    v16 = RNG.integers(0, 65536, (5, 6, 3)).astype(np.uint16)
    add("rgb16.png", png([r.astype(">u2").tobytes() for r in v16], 6, 5, 16, 2),
        lambda im: im.source_bits == 16 and np.allclose(im.rgb, srgb_to_linear(v16 / 65535.0), atol=1e-6))
    grey16 = RNG.integers(0, 65536, (4, 3)).astype(np.uint16)
    add("grey16.png", png([r.astype(">u2").tobytes() for r in grey16], 3, 4, 16, 0),
        lambda im: np.allclose(im.rgb, srgb_to_linear(grey16 / 65535.0)[:, :, None].repeat(3, 2), atol=1e-6))
    palette = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]], np.uint8)
    index = RNG.integers(0, 4, (3, 5)).astype(np.uint8)
    add("palette.png", png([r.tobytes() for r in index], 5, 3, 8, 3, png_chunk(b"PLTE", palette.tobytes())),
        lambda im: im.alpha is None and np.allclose(im.rgb, linear8(palette[index]), atol=1e-6))
    ga = RNG.integers(0, 256, (4, 4, 2)).astype(np.uint8)
    add("grey_alpha.png", png([r.tobytes() for r in ga], 4, 4, 8, 4),
        lambda im: np.allclose(im.rgb, linear8(ga[:, :, :1]).repeat(3, 2), atol=1e-6)
        and np.allclose(im.alpha, ga[:, :, 1] / 255.0, atol=1e-6))
    bits = np.array([[1, 0, 1, 1, 0, 0, 1, 0, 1]], np.uint8)
    add("one_bit.png", png([np.packbits(bits[0]).tobytes()], 9, 1, 1, 0),
        lambda im: np.allclose(im.rgb[0, :, 0], bits[0], atol=1e-6))
    add("interlaced.png", adam7_png(img8),
        lambda im: np.allclose(im.rgb, linear8(img8), atol=1e-6))
    grey_jpg = cv2_bytes(".jpg", img8[:, :, 0])
    add("grey.jpg", grey_jpg, lambda im: im.rgb.shape == (h, w, 3)
        and np.allclose(im.rgb[:, :, 0], im.rgb[:, :, 2]))
    cmyk = _pillow_cmyk_jpeg()
    if cmyk is not None:
        # left half paper white (no ink), right half full black ink
        add("cmyk.jpg", cmyk, lambda im: im.rgb.shape == (8, 16, 3) and im.rgb[:, :6].min() > 0.9
            and im.rgb[:, 10:].max() < 0.05)
    y = RNG.random((6, 7)).astype(np.float32)
    add("y_only.exr", exr_bytes({"Y": y}, folder / "t.exr"),
        lambda im: np.allclose(im.rgb, y[:, :, None].repeat(3, 2)) and im.alpha is None)
    add("z_only.exr", exr_bytes({"Z": y}, folder / "t.exr"), REFUSE)
    forty = {f"extra{k:02d}": RNG.random((4, 5)).astype(np.float32) for k in range(36)}
    rgb = {c: RNG.random((4, 5)).astype(np.float32) for c in "RGBA"}
    add("forty_channels.exr", exr_bytes({**forty, **rgb}, folder / "t.exr"),
        lambda im: np.allclose(im.rgb, np.dstack([rgb[c] for c in "RGB"])))
    add("forty_no_colour.exr", exr_bytes({f"c{k:02d}": y for k in range(40)}, folder / "t.exr"), REFUSE)
    add("layer_only.exr", exr_bytes({f"diffuse.{c}": rgb[c] for c in "RGB"}, folder / "t.exr"),
        lambda im: np.allclose(im.rgb, np.dstack([rgb[c] for c in "RGB"])))
    add("half.exr", exr_bytes({c: rgb[c].astype(np.float16) for c in "RGBA"}, folder / "t.exr"),
        lambda im: im.source_bits == 16 and np.allclose(im.rgb, np.dstack([rgb[c] for c in "RGB"]), atol=1e-3))
    add("luma_chroma.exr", exr_bytes({"Y": y, "RY": y, "BY": y}, folder / "t.exr"), REFUSE)
    nan = rgb["R"].copy()
    nan[1, 1] = np.nan
    add("nan.exr", exr_bytes({"R": nan, "G": rgb["G"], "B": rgb["B"]}, folder / "t.exr"), REFUSE)
    add("valid.tif", bases["tif"], lambda im: np.allclose(im.rgb, linear8(img8), atol=1e-6))

    # Radiance HDR headers
    add("hdr_no_resolution.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n", REFUSE)
    add("hdr_no_blank_line.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n-Y 2 +X 2\n" + b"\x80" * 16, REFUSE)
    add("hdr_garbled_resolution.hdr", b"#?RADIANCE\n\n-Y two +X 2\n" + b"\x80" * 16, REFUSE)
    add("hdr_same_axis_twice.hdr", b"#?RADIANCE\n\n-Y 2 +Y 2\n" + b"\x80" * 16, REFUSE)
    add("hdr_short_data.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 10 +X 10\n" + b"\x80" * 16, REFUSE)
    add("hdr_comment_only.hdr", b"#?RADIANCE\n# nothing else\n", REFUSE)

    # not regular files
    folder_png = folder / "folder.png"
    folder_png.mkdir()
    cases["folder.png"] = (folder_png, REFUSE)
    dangling = folder / "dangling.png"
    dangling.symlink_to(folder / "nowhere.png")
    cases["dangling.png"] = (dangling, REFUSE)
    if os.path.exists("/dev/zero"):
        device = folder / "device.jpg"
        device.symlink_to("/dev/zero")
        cases["device.jpg"] = (device, REFUSE)
    if hasattr(os, "mkfifo"):
        fifo = folder / "fifo.png"
        os.mkfifo(fifo)
        cases["fifo.png"] = (fifo, REFUSE)
    link = folder / "link_to_valid.png"
    link.symlink_to(folder / "rgb16.png")   # a link to a regular file is followed
    cases["link_to_valid.png"] = (link, cases["rgb16.png"][1])
    return cases


def adam7_png(img8: np.ndarray) -> bytes:
    """An Adam7-interlaced 8-bit RGB PNG by hand (PNG spec, section 8.2)."""
    h, w, _ = img8.shape
    raw = b""
    for x0, y0, dx, dy in ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
                           (0, 1, 1, 2)):
        sub = img8[y0::dy, x0::dx]
        if sub.size:
            raw += b"".join(b"\x00" + row.tobytes() for row in sub)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 1)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", zlib.compress(raw))
            + png_chunk(b"IEND", b""))


def _pillow_cmyk_jpeg() -> bytes | None:
    try:
        from PIL import Image
    except ImportError:
        return None
    ink = np.zeros((8, 16, 4), np.uint8)
    ink[:, 8:, 3] = 255
    buf = io.BytesIO()
    Image.fromarray(ink, "CMYK").save(buf, "JPEG", quality=95)
    return buf.getvalue()


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return build_corpus(tmp_path_factory.mktemp("hostile"))


def _names():
    # The names are fixed; the files are built once per module by the fixture.
    import tempfile
    with tempfile.TemporaryDirectory() as folder:
        return sorted(build_corpus(Path(folder)))


NAMES = _names()


def read_guarded(path: Path, timeout: float = 10.0):
    """read_image in a daemon thread: (finished, Image or exception)."""
    box = {}

    def run():
        try:
            box["value"] = read_image(path)
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["value"] = exc
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        try:   # unblock a reader stuck on a pipe
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
    return not thread.is_alive(), box.get("value")


def test_the_corpus_is_large_enough():
    assert len(NAMES) >= 50, len(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_each_hostile_file_gives_the_image_or_an_input_error_naming_it(corpus, name):
    path, expect = corpus[name]
    finished, value = read_guarded(path)
    assert finished, f"reading {name} hung"
    if expect == REFUSE:
        assert isinstance(value, InputError), f"{name}: expected an InputError, got {value!r}"
        assert path.name in str(value), str(value)
        assert "\n" not in str(value) and "Traceback" not in str(value)
    else:
        assert not isinstance(value, BaseException), f"{name}: {value!r}"
        assert value.rgb.dtype == np.float32 and value.rgb.ndim == 3 and value.rgb.shape[2] == 3
        assert np.isfinite(value.rgb).all()
        assert expect(value), f"{name}: wrong pixels"


HUGE = ["huge_ihdr.png", "huge_ihdr_max.png", "huge_ihdr_strip.png", "huge_sof.jpg", "huge_window.exr",
        "extreme_window.exr", "huge.tif", "huge.hdr"]


def test_huge_declared_dimensions_cost_no_memory(corpus):
    """All the huge-dimension files read in one fresh process: its peak memory
    stays that of the imports (far under 2 GB)."""
    code = ("import resource, sys\n"
            "from renderer.image_io import read_image\n"
            "from renderer.errors import InputError\n"
            + "".join(l + "\n" for l in PEAK_KB_CODE.splitlines()) +
            "base = peak_kb()\n"
            "for p in sys.argv[1:]:\n"
            "    try:\n"
            "        read_image(p)\n"
            "        print('READ', p)\n"
            "    except InputError as exc:\n"
            "        print('REFUSED', exc)\n"
            "    try:\n"
            "        read_image(p, downscale=True)\n"
            "        print('READ', p)\n"
            "    except InputError as exc:\n"
            "        print('REFUSED', exc)\n"
            "print('PEAK_KB', base, peak_kb())\n")
    paths = [str(corpus[n][0]) for n in HUGE]
    out = subprocess.run([sys.executable, "-c", code, *paths], capture_output=True, text=True, cwd=ROOT,
                         timeout=120, check=True).stdout
    lines = out.splitlines()
    assert sum(line.startswith("REFUSED") for line in lines) == 2 * len(HUGE), out
    base_kb, peak_kb = map(int, lines[-1].split()[1:])
    assert peak_kb < 2 * 1024 * 1024, out
    assert peak_kb - base_kb < 200 * 1024, out      # nothing near a decoded image was allocated

"""HEIF photos (issue 17): read through pillow-heif (libheif), turned upright by the
file's own transforms, sRGB-decoded like a JPEG, and their EXIF seen by the camera
estimate.  The files are written here with pillow-heif's encoder (x265), which stores
an EXIF orientation as the HEIF ``irot`` / ``imir`` transforms; the reference for the
upright picture is Pillow's ``ImageOps.exif_transpose`` of the source picture with
that EXIF orientation (no HEIF involved)."""
import math

import numpy as np
import pytest
from PIL import Image, ImageOps

from renderer.colour import linear_to_srgb
from renderer.errors import InputError
from renderer.exif_camera import FULL_FRAME_DIAGONAL_MM, read_exif_fov
from renderer.image_io import probe_image, read_image

pillow_heif = pytest.importorskip("pillow_heif")

#: An asymmetric picture: gradients one way in each channel and a red block near the top left.
_Y, _X = np.mgrid[0:48, 0:64]
SOURCE = np.stack([_X * 4, _Y * 5, (_X + _Y) * 2], -1).astype(np.uint8)
SOURCE[4:16, 6:22] = (250, 30, 30)
#: x265 at quality 95 and 4:2:0 chroma (the encoder's defaults): measured mean 1.1, max 5 codes.
MEAN_CODES, MAX_CODES = 3.0, 12.0


def _exif(orientation=None, f35=None):
    exif = Image.Exif()
    if orientation:
        exif[0x0112] = orientation
    if f35:
        exif[0x8769] = {0xA405: f35}
    return exif


def _upright(orientation):
    """The source picture as Pillow turns it upright for this EXIF orientation."""
    im = Image.fromarray(SOURCE)
    im.getexif()[0x0112] = orientation
    return np.asarray(ImageOps.exif_transpose(im)).astype(np.float64)


def _write_heif(path, picture, **exif):
    pillow_heif.register_heif_opener()
    Image.fromarray(picture).save(path, format="HEIF", quality=95, exif=_exif(**exif).tobytes())
    return path


@pytest.mark.parametrize("orientation", [2, 3, 6, 8])
def test_heif_orientation_is_applied_once(tmp_path, orientation):
    path = _write_heif(tmp_path / f"o{orientation}.heic", SOURCE, orientation=orientation)
    data = path.read_bytes()
    assert (b"imir" if orientation == 2 else b"irot") in data       # stored as a HEIF transform
    img = read_image(path)
    assert img.source_bits == 8 and img.alpha is None
    codes = linear_to_srgb(img.rgb).astype(np.float64) * 255.0      # read_image sRGB-decodes: undo it
    want = _upright(orientation)
    assert codes.shape == want.shape
    err = np.abs(codes - want)
    assert err.mean() < MEAN_CODES and err.max() < MAX_CODES
    # every other orientation of the same shape (turned twice, or not at all) is far off
    for other in range(1, 9):
        candidate = _upright(other)
        if other != orientation and candidate.shape == codes.shape:
            assert np.abs(codes - candidate).mean() > 10 * err.mean(), other


def test_heif_is_probed_from_its_header_and_read_like_a_jpeg(tmp_path):
    path = _write_heif(tmp_path / "plain.heif", SOURCE)
    info = probe_image(path)
    assert info.kind == "heif" and info.width >= 64 and info.height >= 48   # coded size, before the crop
    img = read_image(path)
    assert img.rgb.shape == (48, 64, 3) and img.rgb.dtype == np.float32
    # the same 8-bit decoding as a PNG of the picture libheif decodes
    pillow_heif.register_heif_opener()
    decoded = np.asarray(Image.open(path).convert("RGB"))
    Image.fromarray(decoded).save(tmp_path / "same.png")
    np.testing.assert_array_equal(img.rgb, read_image(tmp_path / "same.png").rgb)


def test_heif_exif_gives_the_upright_fov(tmp_path):
    portrait = np.ascontiguousarray(np.full((400, 600, 3), 128, np.uint8))
    path = _write_heif(tmp_path / "turned.heic", portrait, orientation=6, f35=28)
    r = read_exif_fov(path)
    # stored 600 x 400, shown 400 wide x 600 high: as test_camera_estimate's JPEG with orientation 6
    want = 2 * math.degrees(math.atan(0.5 * FULL_FRAME_DIAGONAL_MM * 600 / math.hypot(600, 400) / 28))
    assert r.route == "35mm" and r.fov_y_deg == pytest.approx(want, rel=1e-9)
    assert read_image(path).rgb.shape == (600, 400, 3)


def test_load_image_reads_heif(tmp_path):
    from nodes.evaluate import Evaluator
    from nodes.graph import Graph
    path = _write_heif(tmp_path / "photo.heic", SOURCE, orientation=6, f35=35)
    g = Graph(str(tmp_path))
    g.add_node("load_image", "photo", {"path": str(path)})
    ev = Evaluator(g)
    ev.evaluate([("photo", "image"), ("photo", "info")])
    assert ev.value("photo", "image").shape == (64, 48, 3)
    assert ev.value("photo", "info")["exif"].fov_y_deg is not None


def test_broken_heif_names_the_file(tmp_path):
    data = _write_heif(tmp_path / "ok.heic", SOURCE).read_bytes()
    (tmp_path / "cut.heic").write_bytes(data[:len(data) - 200])
    with pytest.raises(InputError, match=r"cut\.heic is truncated or corrupt") as info:
        read_image(tmp_path / "cut.heic")
    assert "\n" not in str(info.value)
    junk = bytearray(data)
    start = data.find(b"mdat") + 40
    junk[start:start + 200] = bytes(200)                 # the coded picture zeroed, the boxes intact
    (tmp_path / "junk.heic").write_bytes(bytes(junk))
    try:
        read_image(tmp_path / "junk.heic")               # libheif may decode garbage as a picture
    except InputError as exc:
        assert "junk.heic" in str(exc)
    (tmp_path / "fake.heic").write_bytes(b"\x00\x00\x00\x18ftypheic" + bytes(12))
    with pytest.raises(InputError, match=r"fake\.heic"):
        read_image(tmp_path / "fake.heic")

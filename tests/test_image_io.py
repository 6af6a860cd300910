"""sRGB curves, image reading/writing and every way a user's file can fail.

Expected values come from outside the module: the IEC 61966-2-1 formulas in
float64, PNG files encoded here by hand with zlib, files written or read
directly with OpenCV / OpenEXR."""
import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest

from renderer import image_io, image_write
from renderer.colour import linear_to_srgb, srgb_to_linear
from renderer.image_io import DEFAULT_MAX_PIXELS, read_image, to_srgb8, write_image
from file_checks import raises_naming, read_only_folder


# --------------------------------------------------------------------------- references

def ref_decode(v):
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def ref_encode(v):
    v = np.maximum(np.asarray(v, dtype=np.float64), 0.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


def png_chunk(ctype: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + ctype + data + struct.pack(">I", zlib.crc32(ctype + data))


def make_png(pixels: np.ndarray, width=None, height=None) -> bytes:
    """A PNG encoded by hand: (H, W, C) uint8/uint16, C = 1 grey, 2 grey+alpha,
    3 RGB, 4 RGBA; filter 0 on every row.  ``width``/``height`` override the
    IHDR values (the pixel data is left as is)."""
    h, w, c = pixels.shape
    colour_type = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    depth = 16 if pixels.dtype == np.uint16 else 8
    ihdr = struct.pack(">IIBBBBB", w if width is None else width, h if height is None else height,
                       depth, colour_type, 0, 0, 0)
    raw = b"".join(b"\x00" + pixels[y].astype(">u2" if depth == 16 else "u1").tobytes() for y in range(h))
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", zlib.compress(raw))
            + png_chunk(b"IEND", b""))


def exr_write(path, channels, header=None):
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    hdr.update(header or {})
    OpenEXR.File(hdr, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(str(path))


def exr_channels(path):
    return {k: c.pixels for k, c in OpenEXR.File(str(path), separate_channels=True).channels().items()}


RNG = np.random.default_rng(7)


# --------------------------------------------------------------------------- colour

def test_srgb_known_values():
    assert srgb_to_linear(np.float32(0.5)) == pytest.approx(0.21404, abs=1e-5)
    assert linear_to_srgb(np.float32(0.21404114)) == pytest.approx(0.5, abs=1e-6)
    assert srgb_to_linear(np.float32(1.0)) == pytest.approx(1.0, abs=1e-7)
    assert linear_to_srgb(np.float32(1.0)) == pytest.approx(1.0, abs=1e-7)
    assert srgb_to_linear(np.float32(0.0)) == 0.0 and linear_to_srgb(np.float32(0.0)) == 0.0
    # the linear toe
    assert linear_to_srgb(np.float32(0.001)) == pytest.approx(0.01292, rel=1e-6)
    assert srgb_to_linear(np.float32(0.02)) == pytest.approx(0.02 / 12.92, rel=1e-6)


def test_srgb_continuous_at_the_thresholds():
    t = 0.0031308
    below, above = linear_to_srgb(np.float32([t * (1 - 1e-6), t * (1 + 1e-6)]))
    assert below == pytest.approx(12.92 * t, abs=2e-6)
    assert above == pytest.approx(1.055 * t ** (1 / 2.4) - 0.055, abs=2e-6)
    assert abs(above - below) < 1e-5
    below, above = srgb_to_linear(np.float32([0.04045 - 1e-7, 0.04045 + 1e-7]))
    assert abs(above - below) < 1e-6


def test_srgb_matches_the_standard_on_a_dense_ramp_and_round_trips():
    x = np.linspace(0.0, 1.0, 200001, dtype=np.float32)
    np.testing.assert_allclose(srgb_to_linear(x), ref_decode(x), atol=2e-7, rtol=2e-6)
    np.testing.assert_allclose(linear_to_srgb(x), ref_encode(x), atol=2e-7, rtol=2e-6)
    back = srgb_to_linear(linear_to_srgb(x))
    np.testing.assert_allclose(back, x, atol=1e-7, rtol=1e-5)
    assert back.dtype == np.float32


def test_srgb_shape_dtype_and_negatives():
    x = RNG.random((2, 3, 4)).astype(np.float32) * 2 - 0.5
    for fn in (srgb_to_linear, linear_to_srgb):
        y = fn(x)
        assert y.shape == x.shape and y.dtype == np.float32
        assert np.all(y[x < 0] == 0)
    assert linear_to_srgb(np.float32(4.0)) > 1.0  # no clipping above 1


def test_to_srgb8_inverts_the_decoding_of_every_code():
    codes = np.arange(256)
    linear = ref_decode(codes / 255.0).astype(np.float32).reshape(16, 16, 1).repeat(3, axis=2)
    out = to_srgb8(linear)
    assert out.dtype == np.uint8 and out.shape == (16, 16, 3)
    np.testing.assert_array_equal(out[..., 1].ravel(), codes)
    np.testing.assert_array_equal(to_srgb8(np.float32([[[-1.0, 2.0, np.nan]]])), [[[0, 255, 0]]])


# --------------------------------------------------------------------------- reading

@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_read_hand_encoded_png(tmp_path, channels, dtype):
    top = np.iinfo(dtype).max
    pixels = RNG.integers(0, top + 1, size=(5, 6, channels)).astype(dtype)
    path = tmp_path / "hand.png"
    path.write_bytes(make_png(pixels))
    img = read_image(path)
    colour_count = 1 if channels in (1, 2) else 3
    expected = ref_decode(pixels[..., :colour_count] / top)
    if colour_count == 1:
        expected = np.repeat(expected, 3, axis=2)  # greyscale expands to three channels
    assert img.rgb.shape == (5, 6, 3) and img.rgb.dtype == np.float32
    np.testing.assert_allclose(img.rgb, expected, atol=1e-6)
    assert img.source_bits == (8 if dtype == np.uint8 else 16)
    assert img.path == str(path)
    if channels in (2, 4):
        # alpha is rescaled only, never sRGB-decoded
        np.testing.assert_allclose(img.alpha, pixels[..., -1] / top, atol=1e-7)
        assert img.alpha.dtype == np.float32 and img.alpha.shape == (5, 6)
    else:
        assert img.alpha is None


def test_png_channel_order_is_rgb(tmp_path):
    pixels = np.zeros((2, 3, 3), np.uint8)
    pixels[..., 0] = 255  # pure red in the file
    path = tmp_path / "red.png"
    path.write_bytes(make_png(pixels))
    rgb = read_image(path).rgb
    assert np.all(rgb[..., 0] == 1.0) and np.all(rgb[..., 1:] == 0.0)


def test_read_radiance_hdr_written_by_opencv(tmp_path):
    rgb = np.empty((4, 5, 3), np.float32)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 4.0, 0.5, 0.01
    rgb *= RNG.uniform(0.5, 2.0, size=(4, 5, 1)).astype(np.float32)
    path = tmp_path / "sky.hdr"
    assert cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))
    img = read_image(path)
    # RGBE: 8-bit mantissas under one shared exponent, so the error scales with the brightest channel
    assert np.all(np.abs(img.rgb - rgb) <= rgb.max(axis=-1, keepdims=True) / 64)
    assert np.all(img.rgb[..., 0] > img.rgb[..., 1])  # R and B not swapped
    assert img.source_bits == 32 and img.alpha is None


def test_read_exr_written_by_openexr(tmp_path):
    rgb = (RNG.random((4, 6, 3)) * 10 - 1).astype(np.float32)  # linear, unclamped
    alpha = RNG.random((4, 6)).astype(np.float32)
    path = tmp_path / "plate.exr"
    exr_write(path, {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], "A": alpha})
    img = read_image(path)
    np.testing.assert_array_equal(img.rgb, rgb)
    np.testing.assert_array_equal(img.alpha, alpha)
    assert img.source_bits == 32

    half = tmp_path / "half.exr"
    exr_write(half, {"R": rgb[..., 0].astype(np.float16), "G": rgb[..., 1].astype(np.float16),
                     "B": rgb[..., 2].astype(np.float16)})
    img = read_image(half)
    np.testing.assert_array_equal(img.rgb, rgb.astype(np.float16).astype(np.float32))
    assert img.source_bits == 16 and img.alpha is None


def test_read_exr_greyscale_and_multilayer_choice(tmp_path):
    y = RNG.random((3, 4)).astype(np.float32)
    path = tmp_path / "grey.exr"
    exr_write(path, {"Y": y})
    np.testing.assert_array_equal(read_image(path).rgb, np.repeat(y[..., None], 3, axis=2))

    a, b = RNG.random((2, 3, 4, 3)).astype(np.float32)
    layered = tmp_path / "layers.exr"
    chans = {f"spec.{c}": b[..., k] for k, c in enumerate("RGB")}
    chans.update({f"diffuse.{c}": a[..., k] for k, c in enumerate("RGB")})
    chans["diffuse.A"] = y
    chans["depth.Z"] = y
    exr_write(layered, chans)
    img = read_image(layered)  # no unprefixed channels: the first RGB layer alphabetically
    np.testing.assert_array_equal(img.rgb, a)
    np.testing.assert_array_equal(img.alpha, y)

    both = tmp_path / "both.exr"
    chans.update({c: b[..., k] for k, c in enumerate("RGB")})
    exr_write(both, chans)
    np.testing.assert_array_equal(read_image(both).rgb, b)  # unprefixed RGB wins


def test_jpeg_exif_orientation_is_applied(tmp_path):
    img = np.zeros((2, 4, 3), np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    tiff = (b"MM\x00\x2a" + struct.pack(">I", 8) + struct.pack(">H", 1)
            + struct.pack(">HHIHH", 0x0112, 3, 1, 6, 0) + struct.pack(">I", 0))  # orientation 6: rotate 90
    app1 = b"Exif\x00\x00" + tiff
    data = buf.tobytes()
    path = tmp_path / "portrait.jpg"
    path.write_bytes(data[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + data[2:])
    assert read_image(path).rgb.shape == (4, 2, 3)


def test_format_is_taken_from_content(tmp_path):
    pixels = RNG.integers(0, 256, size=(3, 4, 3)).astype(np.uint8)
    path = tmp_path / "really_png.jpg"
    path.write_bytes(make_png(pixels))
    np.testing.assert_allclose(read_image(path).rgb, ref_decode(pixels / 255), atol=1e-6)


# --------------------------------------------------------------------------- writing

def smooth_image(h=16, w=20):
    yy, xx = np.mgrid[0:h, 0:w]
    return np.stack([xx / (w - 1), yy / (h - 1), 0.5 * (xx + yy) / (h + w - 2)], axis=-1).astype(np.float32)


@pytest.mark.parametrize("ext,depth", [(".png", 8), (".png", 16), (".tif", 16), (".tif", 8)])
def test_write_integer_formats_read_by_opencv(tmp_path, ext, depth):
    rgb = (RNG.random((6, 7, 3)) * 1.2 - 0.1).astype(np.float32)  # some out of [0, 1]: clipped
    alpha = RNG.random((6, 7)).astype(np.float32)
    path = tmp_path / f"out{ext}"
    write_image(path, rgb, alpha, bit_depth=depth)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    top = (1 << depth) - 1
    assert raw.dtype == (np.uint8 if depth == 8 else np.uint16) and raw.shape == (6, 7, 4)
    expected = np.rint(np.clip(ref_encode(rgb), 0, 1) * top)
    assert np.abs(raw[..., 2::-1].astype(np.int64) - expected).max() <= 1
    assert np.abs(raw[..., 3].astype(np.int64) - np.rint(alpha * top)).max() <= 1  # alpha not encoded
    back = read_image(path)
    np.testing.assert_allclose(back.rgb, ref_decode(np.clip(ref_encode(rgb), 0, 1)), atol=1.5 / top)
    np.testing.assert_allclose(back.alpha, alpha, atol=0.51 / top)
    assert back.source_bits == depth


def test_default_bit_depths(tmp_path):
    rgb = smooth_image()
    write_image(tmp_path / "a.png", rgb)
    write_image(tmp_path / "a.tif", rgb)
    assert cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint8
    assert cv2.imread(str(tmp_path / "a.tif"), cv2.IMREAD_UNCHANGED).dtype == np.uint16


def test_write_jpeg(tmp_path):
    rgb = smooth_image()
    path = tmp_path / "out.jpeg"
    write_image(path, rgb)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    expected = np.rint(ref_encode(rgb) * 255)
    assert np.abs(raw[..., ::-1] - expected).mean() < 1.5  # lossy, quality 95
    back = read_image(path)
    assert back.source_bits == 8 and np.abs(back.rgb - rgb).mean() < 0.01


def test_write_greyscale_png(tmp_path):
    grey = smooth_image()[..., 0]
    path = tmp_path / "mask.png"
    write_image(path, grey)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 2
    assert np.abs(raw - np.rint(ref_encode(grey) * 255)).max() <= 1


@pytest.mark.parametrize("depth", [32, 16])
def test_write_exr_read_by_openexr(tmp_path, depth):
    rgb = (RNG.random((5, 6, 3)) * 20 - 2).astype(np.float32)
    alpha = RNG.random((5, 6)).astype(np.float32)
    path = tmp_path / "out.exr"
    write_image(path, rgb, alpha, bit_depth=depth)
    chans = exr_channels(path)
    assert set(chans) == {"R", "G", "B", "A"}
    dtype = np.float32 if depth == 32 else np.float16
    for k, c in enumerate("RGB"):
        assert chans[c].dtype == dtype
        np.testing.assert_array_equal(chans[c], rgb[..., k].astype(dtype))  # linear, not clipped
    np.testing.assert_array_equal(chans["A"], alpha.astype(dtype))


def test_write_hdr_read_by_opencv(tmp_path):
    rgb = smooth_image() * 50 + 0.01
    path = tmp_path / "out.hdr"
    write_image(path, rgb)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert np.all(np.abs(raw[..., ::-1] - rgb) <= rgb.max(axis=-1, keepdims=True) / 64)


# --------------------------------------------------------------------------- read failures

def test_missing_folder_empty_and_extension(tmp_path):
    assert "does not exist" in raises_naming("nothere.png", read_image, tmp_path / "nothere.png")
    folder = tmp_path / "folder.png"
    folder.mkdir()
    assert "folder" in raises_naming(folder, read_image, folder)
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    assert "empty" in raises_naming(empty, read_image, empty)
    bmp = tmp_path / "pic.bmp"
    cv2.imwrite(str(bmp), np.zeros((2, 2, 3), np.uint8))
    assert "extension" in raises_naming(bmp, read_image, bmp)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"this is not an image at all")
    assert "not a valid PNG" in raises_naming(junk, read_image, junk)


def encoded(ext, img=None):
    img = (RNG.random((24, 32, 3)) * 255).astype(np.uint8) if img is None else img
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize("ext", [".png", ".jpg", ".tif"])
@pytest.mark.parametrize("keep", [0.3, 0.6, 0.9, 0.99, -1])
def test_truncated_files_are_refused(tmp_path, ext, keep):
    data = encoded(ext)
    cut = len(data) - 1 if keep == -1 else int(len(data) * keep)
    path = tmp_path / f"cut{ext}"
    path.write_bytes(data[:cut])
    assert "truncated or corrupt" in raises_naming(path, read_image, path)


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_truncation_is_found_from_the_structure_before_decoding(tmp_path, monkeypatch, ext):
    # Some OpenCV/libjpeg builds decode a truncated file partially (grey
    # fill) with only a warning: the chunk / marker walk must catch it first.
    data = encoded(ext)
    path = tmp_path / f"cut{ext}"
    path.write_bytes(data[:-2])

    def no_decoding(*args, **kwargs):
        raise AssertionError("the image was decoded")
    monkeypatch.setattr(image_io.cv2, "imdecode", no_decoding)
    assert "truncated or corrupt" in raises_naming(path, read_image, path)


def test_truncated_hdr_and_exr_are_refused(tmp_path):
    hdr = tmp_path / "cut.hdr"
    cv2.imwrite(str(hdr), RNG.random((40, 50, 3)).astype(np.float32))
    hdr.write_bytes(hdr.read_bytes()[:-200])
    raises_naming(hdr, read_image, hdr)
    exr = tmp_path / "cut.exr"
    exr_write(exr, {c: RNG.random((64, 50)).astype(np.float32) for c in "RGB"})
    data = exr.read_bytes()
    for keep in (0.02, 0.5, 0.99):
        exr.write_bytes(data[:int(len(data) * keep)])
        assert "truncated or corrupt" in raises_naming(exr, read_image, exr)


def test_corrupt_png_data_is_refused(tmp_path):
    pixels = RNG.integers(0, 256, size=(8, 8, 3)).astype(np.uint8)
    good = make_png(pixels)
    ihdr_end = 8 + 25
    idat = zlib.compress(b"\x07" * 100)  # valid zlib, invalid PNG filter bytes and length
    bad = good[:ihdr_end] + png_chunk(b"IDAT", idat) + png_chunk(b"IEND", b"")
    path = tmp_path / "bad.png"
    path.write_bytes(bad)
    raises_naming(path, read_image, path)


def test_zero_size_png_is_refused(tmp_path):
    path = tmp_path / "zero.png"
    path.write_bytes(make_png(np.zeros((1, 1, 3), np.uint8), width=0))
    assert "zero width or height" in raises_naming(path, read_image, path)


def test_oversize_png_refused_from_the_header(tmp_path, monkeypatch):
    path = tmp_path / "huge.png"
    path.write_bytes(make_png(np.zeros((4, 4, 3), np.uint8), width=100000, height=90000))

    def no_decoding(*args, **kwargs):
        raise AssertionError("the image was decoded")
    monkeypatch.setattr(image_io.cv2, "imdecode", no_decoding)
    message = raises_naming(path, read_image, path)
    assert "100000 x 90000" in message and f"{DEFAULT_MAX_PIXELS:,}" in message
    message = raises_naming(path, read_image, path, max_pixels=1000)
    assert "1,000" in message


def test_oversize_jpeg_and_exr_refused_from_the_header(tmp_path, monkeypatch):
    data = bytearray(encoded(".jpg"))
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", 60000, 50000)  # height, width in the frame header
    jpg = tmp_path / "huge.jpg"
    jpg.write_bytes(bytes(data))
    exr = tmp_path / "big.exr"
    exr_write(exr, {c: np.zeros((30, 40), np.float32) for c in "RGB"})

    def no_decoding(*args, **kwargs):
        raise AssertionError("the image was decoded")
    monkeypatch.setattr(image_io.cv2, "imdecode", no_decoding)
    monkeypatch.setattr(image_io, "read_exr_channels", no_decoding)
    assert "50000 x 60000" in raises_naming(jpg, read_image, jpg)
    message = raises_naming(exr, read_image, exr, max_pixels=1199)
    assert "40 x 30" in message and "1,199" in message


def test_downscale_exr_averages_blocks(tmp_path):
    h, w = 60, 80
    rgb = np.zeros((h, w, 3), np.float32)
    rgb[:, : w // 2] = [0.2, 0.4, 0.6]
    rgb[:, w // 2:] = [3.0, 2.0, 1.0]
    rgb[::2, ::2] += 1.0  # one pixel in every 2x2 block is brighter by 1: block mean +0.25
    path = tmp_path / "big.exr"
    exr_write(path, {c: rgb[..., k] for k, c in enumerate("RGB")})
    raises_naming(path, read_image, path, max_pixels=1200)
    img = read_image(path, max_pixels=1200, downscale=True)
    assert img.rgb.shape == (30, 40, 3)
    np.testing.assert_allclose(img.rgb[:, :20], np.broadcast_to([0.45, 0.65, 0.85], (30, 20, 3)), atol=1e-6)
    np.testing.assert_allclose(img.rgb[:, 20:], np.broadcast_to([3.25, 2.25, 1.25], (30, 20, 3)), atol=1e-6)


def test_downscale_png_straight_alpha_does_not_bleed(tmp_path):
    pixels = np.zeros((40, 60, 4), np.uint8)
    pixels[..., 1] = 255         # opaque green ...
    pixels[..., 3] = 255
    pixels[:, 1::2] = [255, 0, 0, 0]  # ... interleaved with transparent red columns
    path = tmp_path / "cutout.png"
    path.write_bytes(make_png(pixels))
    img = read_image(path, max_pixels=20 * 30, downscale=True)
    assert img.rgb.shape == (20, 30, 3) and img.rgb.shape[0] * img.rgb.shape[1] <= 600
    np.testing.assert_allclose(img.alpha, 0.5, atol=1e-6)
    np.testing.assert_allclose(img.rgb, np.broadcast_to([0.0, 1.0, 0.0], (20, 30, 3)), atol=1e-5)


def test_downscale_fits_odd_limits(tmp_path):
    path = tmp_path / "strip.exr"
    exr_write(path, {c: np.ones((3, 500), np.float32) for c in "RGB"})
    for limit in (7, 100, 1499):
        img = read_image(path, max_pixels=limit, downscale=True)
        assert img.height * img.width <= limit and img.height >= 1
        np.testing.assert_allclose(img.rgb, 1.0, atol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_exr_refused(tmp_path, bad):
    r = np.ones((4, 5), np.float32)
    r[1, 2] = bad
    r[3, 4] = bad
    path = tmp_path / "nan.exr"
    exr_write(path, {"R": r, "G": np.ones_like(r), "B": np.ones_like(r)})
    message = raises_naming(path, read_image, path)
    assert "2 pixels" in message and "NaN or infinite" in message


def test_non_finite_exr_alpha_refused(tmp_path):
    a = np.ones((4, 5), np.float32)
    a[0, 0] = np.nan
    path = tmp_path / "nan_alpha.exr"
    exr_write(path, {"R": a * 0, "G": a * 0, "B": a * 0, "A": a})
    assert "1 pixels" in raises_naming(path, read_image, path)


def test_non_finite_hdr_refused(tmp_path, monkeypatch):
    # RGBE cannot store NaN (OpenCV writes it as a finite value), so the
    # decoder is made to return one to check the HDR path runs the check.
    path = tmp_path / "nan.hdr"
    cv2.imwrite(str(path), np.ones((4, 5, 3), np.float32))
    real = cv2.imdecode

    def decode_with_nan(buf, flags):
        out = real(buf, flags)
        out[2, 3, 1] = np.nan
        return out
    monkeypatch.setattr(image_io.cv2, "imdecode", decode_with_nan)
    assert "1 pixels" in raises_naming(path, read_image, path)


def test_exr_without_colour_channels_refused(tmp_path):
    path = tmp_path / "depth.exr"
    exr_write(path, {"Z": np.zeros((2, 2), np.float32)})
    assert "no RGB" in raises_naming(path, read_image, path)


# --------------------------------------------------------------------------- write failures

def test_write_refuses_bad_destinations_and_data(tmp_path):
    rgb = smooth_image(4, 4)
    raises_naming("out.bmp", write_image, tmp_path / "out.bmp", rgb)
    message = raises_naming("a.png", write_image, tmp_path / "missing" / "a.png", rgb)
    assert "missing" in message and "does not exist" in message
    raises_naming("x.jpg", write_image, tmp_path / "x.jpg", rgb, rgb[..., 0])  # JPEG has no alpha
    raises_naming("x.jpg", write_image, tmp_path / "x.jpg", rgb, bit_depth=16)
    bad = rgb.copy()
    bad[0, 0, 0] = np.nan
    raises_naming("nan.png", write_image, tmp_path / "nan.png", bad)
    raises_naming("half.exr", write_image, tmp_path / "half.exr", rgb * 1e6, bit_depth=16)
    raises_naming("shape.png", write_image, tmp_path / "shape.png", rgb[..., :2])
    raises_naming("int.png", write_image, tmp_path / "int.png", (rgb * 255).astype(np.uint8))
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def assert_failed_write_leaves_no_trace(folder: Path, final: Path, previous: bytes | None):
    if previous is None:
        assert not final.exists()
    else:
        assert final.read_bytes() == previous
    leftovers = [p.name for p in folder.iterdir() if p != final]
    assert leftovers == [], leftovers


@pytest.mark.parametrize("existing", [False, True])
def test_failed_png_encode_leaves_no_partial_file(tmp_path, monkeypatch, existing):
    final = tmp_path / "out.png"
    previous = None
    if existing:
        write_image(final, smooth_image(3, 3))
        previous = final.read_bytes()

    def broken(ext, img, params=None):
        raise cv2.error("encoder exploded")
    monkeypatch.setattr(image_io.cv2, "imencode", broken)
    raises_naming(final, write_image, final, smooth_image())
    assert_failed_write_leaves_no_trace(tmp_path, final, previous)


def test_failed_exr_write_leaves_no_partial_file(tmp_path, monkeypatch):
    final = tmp_path / "out.exr"

    class HalfWriter:
        def __init__(self, header, channels):
            pass

        def write(self, name):
            Path(name).write_bytes(b"\x76\x2f\x31\x01 partial")
            raise RuntimeError("disk full")
    monkeypatch.setattr(image_write.OpenEXR, "File", HalfWriter)
    message = raises_naming(final, write_image, final, smooth_image())
    assert "disk full" in message
    assert_failed_write_leaves_no_trace(tmp_path, final, None)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores folder permissions")
def test_write_into_read_only_folder(tmp_path):
    with read_only_folder(tmp_path) as folder:
        raises_naming("out.png", write_image, folder / "out.png", smooth_image())
        assert list(folder.iterdir()) == []


@pytest.mark.parametrize("fmt, suffix", [("PNG", ".png"), ("TIFF", ".tif")])
@pytest.mark.parametrize("orientation", [3, 6, 8])
def test_exif_orientation_is_applied_to_png_and_tiff(tmp_path, fmt, suffix, orientation):
    """Issue 17: every format that carries an EXIF orientation is turned upright, as Pillow's
    ImageOps.exif_transpose (the second reader) turns it."""
    from PIL import Image, ImageOps
    from renderer.colour import srgb_to_linear
    code = (np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3) * 3)
    im = Image.fromarray(code)
    exif = im.getexif()
    exif[0x0112] = orientation
    path = tmp_path / f"turned{suffix}"
    im.save(path, fmt, exif=exif.tobytes())
    upright = np.asarray(ImageOps.exif_transpose(Image.open(path)))
    got = read_image(path).rgb
    assert got.shape == upright.shape
    np.testing.assert_allclose(got, srgb_to_linear(upright.astype(np.float32) / 255.0), atol=1e-6)

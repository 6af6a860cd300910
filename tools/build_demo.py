"""Regenerate the bundled demo photo and its true lighting (resources/demo/).

Run once as ``python tools/build_demo.py``.  The demo is a perspective crop
of one of the CC0 HDR panoramas that Debian's ``blender-data`` package ships
(Greg Zaal, HDRI Haven); the whole panorama, scaled by the same exposure as
the photo, gives the crop's lighting.  The outputs are byte-for-byte
reproducible on one machine (fixed PNG compression, coefficients rounded to
10 significant digits, sorted JSON keys).
"""
from __future__ import annotations

import sys
from pathlib import Path as _Path

ROOT = _Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # run as a script from the checkout
    sys.path.insert(0, str(ROOT))

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np

from resources import RESOURCES_DIR

from renderer.atomic import atomic_write_bytes, atomic_write_text
from renderer.errors import InputError
from renderer.image_io import read_image, to_srgb8, write_image
from renderer.panorama import crop_lighting_unwindowed, crop_perspective
from renderer.sh import window_lighting

#: The source panorama: a rooftop parking deck under a hazy sun.
SOURCE = Path("/usr/share/blender/datafiles/studiolights/world/city.exr")
AUTHOR = "Greg Zaal (HDRI Haven, https://hdrihaven.com), via Debian's blender-data package"
LICENCE = "CC0"
#: Linear factor applied to the panorama before cropping and projecting: the
#: asphalt comes out at ~0.15 linear (sRGB ~107/255), a natural dark grey.
EXPOSURE = 1.0
#: SPEC §1 photo camera.  The height is an estimate: HDRI panoramas are shot
#: from a tripod at roughly eye level (1.5-1.7 m) and this one shows no object
#: of known size on the deck's own level to measure it against.
CAMERA = {"fov_y_deg": 55.0, "height_mm": 1600.0, "pitch_deg": 20.0, "roll_deg": 0.0}
#: Azimuth of the view in the panorama frame (0 = panorama centre, +X;
#: positive turns left, towards +Y) and the photo size.
CROP = {"yaw_deg": 75.0, "width": 1280, "height": 720}

PHOTO_NAME = "photo.png"
#: The same crop in linear light, half-float EXR (unclipped sky; ~2 MB).
PHOTO_EXR_NAME = "photo.exr"
JSON_NAME = "demo.json"
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 9, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_DEFAULT]


def _rounded(obj):
    """``obj`` with every float (and array) rounded to 10 significant digits."""
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_rounded(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(f"{float(obj):.10g}")
    return obj


def encode_png_srgb8(image: np.ndarray) -> bytes:
    """Encode a linear RGB image as an 8-bit sRGB PNG with fixed compression.

    Parameters
    ----------
    image : (H, W, 3) float array
        Linear light; values above 1 clip to white.

    Returns
    -------
    bytes of the PNG file (zlib level 9, default strategy, so reruns match).
    """
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(to_srgb8(image)[..., ::-1]), _PNG_PARAMS)
    if not ok:
        raise RuntimeError("OpenCV could not encode the demo photo as PNG")
    return buf.tobytes()


def build_demo(out_dir: str | os.PathLike = RESOURCES_DIR / "demo",
               source: str | os.PathLike = SOURCE) -> dict:
    """Crop the demo photo from the source panorama and write it with its lighting.

    Parameters
    ----------
    out_dir : str or PathLike
        Folder for ``photo.png``, ``photo.exr`` and ``demo.json`` (created if missing).
    source : str or PathLike
        The equirect panorama (Blender's convention, linear EXR).

    Returns
    -------
    dict: the record written to ``demo.json``.

    Raises
    ------
    InputError
        If the panorama is missing or unreadable.
    """
    source = Path(source)
    if not source.is_file():
        raise InputError(f"{source}: source panorama not found (install Debian's blender-data package)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pano = read_image(source).rgb * np.float32(EXPOSURE)
    photo = crop_perspective(pano, yaw_deg=CROP["yaw_deg"], pitch_deg=CAMERA["pitch_deg"],
                             fov_y_deg=CAMERA["fov_y_deg"], width=CROP["width"],
                             height=CROP["height"], roll_deg=CAMERA["roll_deg"])
    unwindowed = crop_lighting_unwindowed(pano, CROP["yaw_deg"])
    windowed, info = window_lighting(unwindowed)
    record = _rounded({
        "source": str(source),
        "licence": LICENCE,
        "author": AUTHOR,
        "photo": PHOTO_NAME,
        "photo_linear": PHOTO_EXR_NAME,
        "exposure": EXPOSURE,
        "camera": dict(CAMERA),
        "crop": dict(CROP),
        "lighting": {
            "coefficients": windowed,
            "unwindowed": unwindowed,
            "window": info.as_dict(),
            "frame": "photo world frame of SPEC 1 (Z up, +Y away from the camera); "
                     "panorama frame rotated about Z by 90 - yaw_deg degrees",
            "units": "linear radiance of the photo (panorama x exposure), Rec. 709 luminance",
        },
    })
    atomic_write_bytes(out / PHOTO_NAME, encode_png_srgb8(photo))
    write_image(out / PHOTO_EXR_NAME, photo, bit_depth=16)
    atomic_write_text(out / JSON_NAME, json.dumps(record, indent=2, sort_keys=True) + "\n")
    for name in (PHOTO_NAME, PHOTO_EXR_NAME, JSON_NAME):
        os.chmod(out / name, 0o644)  # bundled data: readable by all (mkstemp makes 0600)
    return record


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python tools/build_demo.py [--source EXR] [--output DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default=str(SOURCE), help="equirect panorama (EXR)")
    parser.add_argument("--output", default=str(RESOURCES_DIR / "demo"), help="output folder")
    args = parser.parse_args(argv)
    try:
        record = build_demo(args.output, args.source)
    except InputError as exc:
        parser.exit(1, f"error: {exc}\n")
    print(f"wrote {PHOTO_NAME}, {PHOTO_EXR_NAME} and {JSON_NAME} in {args.output}; "
          f"window strength {record['lighting']['window']['strength']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

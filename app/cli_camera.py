"""``neucomp camera PHOTO... [--json]``: the camera of each photo from its EXIF
and its lines (:mod:`renderer.camera_estimate`).

With ``--json`` stdout holds one JSON object per photo and line, in the order
given: ``photo``, ``fov_y_deg``, ``pitch_deg`` (positive: looking down),
``roll_deg`` (positive: the horizon turned clockwise in the image),
``horizon_y`` (pixel row where the horizon crosses the centre column),
``source`` (``exif``, ``lines``, ``exif+lines`` or ``none``), ``confidence``
(0..1), ``sources`` and ``reason`` (per value: where it came from, or why it
is null), ``width``, ``height``, ``segments``, ``inliers``.  Without it, one
line of text per photo.

A photo that cannot be read: one line on stderr naming it; the other photos
are still measured, and the exit status is 2.
"""
from __future__ import annotations

import json
import sys

#: photos larger than this are area-downscaled on reading (the lines need no more)
MAX_PIXELS = 64_000_000


def add_arguments(subparsers):
    """Add the ``camera`` subcommand to the ``neucomp`` parser's subparsers; return its parser."""
    p = subparsers.add_parser(
        "camera", help="estimate each photo's camera (FOV, pitch, roll, horizon) from EXIF and lines",
        description="Estimates the camera of each photo: the vertical field of view from EXIF (35 mm "
                    "equivalent, or focal length and focal-plane resolution), else from vanishing points; pitch, "
                    "roll and the horizon from line segments and their vanishing points. A value the photo "
                    "cannot give is null, with a reason.")
    p.add_argument("photos", nargs="+", metavar="PHOTO", help="photo files (PNG, JPEG, TIFF, EXR, HDR)")
    p.add_argument("--json", action="store_true", help="one JSON object per photo on stdout")
    return p


def estimate_file(path: str):
    """The :class:`~renderer.camera_estimate.CameraEstimate` of one photo file.

    Raises :class:`renderer.errors.InputError` naming the file when it cannot be read.
    """
    from renderer.camera_estimate import estimate_camera
    from renderer.exif_camera import read_exif_fov
    from renderer.image_io import read_image
    img = read_image(path, max_pixels=MAX_PIXELS, downscale=True)
    est = estimate_camera(img.rgb, read_exif_fov(path))
    return est


def _text(photo: str, d: dict) -> str:
    def f(key, unit, nd=2):
        v = d[key]
        return f"{key}=null" if v is None else f"{key}={v:.{nd}f}{unit}"
    return (f"{photo}: {f('fov_y_deg', '°')} {f('pitch_deg', '°')} {f('roll_deg', '°')} {f('horizon_y', 'px', 1)} "
            f"source={d['source']} confidence={d['confidence']:.2f}"
            + "".join(f"\n  {k}: {why}" for k, why in d["reason"].items()))


def run(args) -> int:
    """Run ``neucomp camera``; returns the exit status (0, or 2 when a photo could not be read)."""
    from renderer.errors import InputError
    failed = 0
    for photo in args.photos:
        try:
            est = estimate_file(photo)
        except InputError as exc:
            print(f"neucomp camera: error: {str(exc).splitlines()[0] if str(exc) else photo}"
                  + ("" if photo in str(exc) else f" ({photo})"), file=sys.stderr)
            failed += 1
            continue
        except OSError as exc:
            print(f"neucomp camera: error: {photo}: {exc.strerror or exc}", file=sys.stderr)
            failed += 1
            continue
        d = est.to_json(photo)
        print(json.dumps(d) if args.json else _text(photo, d), flush=True)
    return 2 if failed else 0

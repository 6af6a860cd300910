"""The bundled demo: a photo with its camera and its true lighting.

Made by ``python tools/build_demo.py`` (see resources/README.md).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from resources import RESOURCES_DIR

from .errors import InputError
from .sh import SH_COUNT

DEMO_DIR = RESOURCES_DIR / "demo"
_CAMERA_KEYS = ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg")


def load_demo(demo_dir: str | os.PathLike = DEMO_DIR) -> dict:
    """Read the demo's ``demo.json``.

    Parameters
    ----------
    demo_dir : str or PathLike
        Folder holding ``demo.json`` and the photo (default resources/demo).

    Returns
    -------
    dict with
        ``photo`` : Path of the 8-bit sRGB photo (1280 x 720);
        ``photo_linear`` : Path of the same photo as linear half-float EXR
        (unclipped), or None when the demo has none;
        ``camera`` : {"fov_y_deg", "height_mm", "pitch_deg", "roll_deg"} floats
        (degrees, millimetres; SPEC §1 photo camera);
        ``lighting`` : (9,) float64 windowed monochrome SH coefficients in the
        photo's world frame and linear units;
        ``window`` : the window record; ``record`` : the whole JSON.

    Raises
    ------
    InputError
        If the file is missing, not JSON, or lacks a field (named in the message).
    """
    path = Path(demo_dir) / "demo.json"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the demo description: {exc}") from exc
    try:
        photo = Path(demo_dir) / record["photo"]
        linear = Path(demo_dir) / record["photo_linear"] if record.get("photo_linear") else None
        camera = {k: float(record["camera"][k]) for k in _CAMERA_KEYS}
        coeffs = np.asarray(record["lighting"]["coefficients"], dtype=np.float64)
        window = dict(record["lighting"]["window"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: missing or invalid field {exc}") from exc
    if coeffs.shape != (SH_COUNT,) or not np.all(np.isfinite(coeffs)):
        raise InputError(f"{path}: lighting.coefficients must be 9 finite numbers")
    if not photo.is_file():
        raise InputError(f"{path}: photo {photo} not found")
    if linear is not None and not linear.is_file():
        linear = None
    return {"photo": photo, "photo_linear": linear, "camera": camera, "lighting": coeffs, "window": window, "record": record}

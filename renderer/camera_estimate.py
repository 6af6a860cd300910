"""The camera of a photo from its EXIF and its lines (``neucomp camera``, the
camera node's ``auto`` mode).

Conventions of the result (issue #16): ``pitch_deg`` positive when the
camera looks down (as :class:`~renderer.camera.PhotoCamera`);
``roll_deg`` positive when the horizon appears turned **clockwise** in the
image (its right end lower).  ``PhotoCamera.roll_deg`` has the opposite sign
(positive turns the horizon counter-clockwise), so
``PhotoCamera.roll_deg = -CameraEstimate.roll_deg``
(:meth:`CameraEstimate.photo_camera_roll`).  ``horizon_y`` is the row, in
pixels of the photo as decoded, where the horizon crosses the image's centre
column (:meth:`PhotoCamera.horizon_row`; it may lie outside the image).

A value the photo cannot give is None with a reason; never a guess.  The
field of view comes from EXIF when the file records it
(:mod:`renderer.exif_camera`), else from the vanishing points when they
determine it; pitch, roll and horizon come from the lines
(:mod:`renderer.vanishing`), each kept only when the fit's standard deviation
is below its limit (:data:`SIGMA_LIMITS`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .exif_camera import ExifFov

#: a line value is given only when its standard deviation (from the fit's
#: covariance, inflated by SIGMA_INFLATION) is at most this: degrees, and
#: the horizon in fractions of the photo's height
SIGMA_LIMITS = {"pitch": 2.0, "roll": 2.0, "fov_y": 3.0, "horizon_row": 0.02}
#: the covariance of a line fit treats segments as independent; several
#: segments along one edge are not, so its deviations are scaled by this
SIGMA_INFLATION = 3.0
#: a line answer needs this many segments explained by the camera ...
MIN_INLIERS = 12
#: ... and this fraction of all segments found (branches, roots and rocks give
#: many segments, a few of which meet by chance; measured on forest crops: 16-25 %)
MIN_INLIER_FRACTION = 0.3
#: confidence of an EXIF field of view (a crop after capture would make it wrong)
EXIF_CONFIDENCE = 0.9

FIELDS = ("fov_y_deg", "pitch_deg", "roll_deg", "horizon_y")


@dataclass(frozen=True)
class CameraEstimate:
    """What a photo says about its camera.

    Attributes
    ----------
    fov_y_deg, pitch_deg, roll_deg : float or None
        Degrees; the conventions of the module docstring.
    horizon_y : float or None
        Row in pixels (of ``height``) where the horizon meets the centre column.
    width, height : int
        Size of the photo the estimate is for, pixels.
    sources : dict
        Field name -> ``"exif"`` or ``"lines"`` for each value given.
    reasons : dict
        Field name -> why it is None, for each value not given.
    confidence : float
        0..1: the least confidence of the values given (0 when none is).
    segments, inliers : int
        Line segments found and those the camera explains.
    """

    fov_y_deg: float | None
    pitch_deg: float | None
    roll_deg: float | None
    horizon_y: float | None
    width: int
    height: int
    sources: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)
    confidence: float = 0.0
    segments: int = 0
    inliers: int = 0

    @property
    def source(self) -> str:
        """``exif``, ``lines``, ``exif+lines`` or ``none``."""
        kinds = set(self.sources.values())
        if not kinds:
            return "none"
        return "+".join(k for k in ("exif", "lines") if k in kinds)

    def photo_camera_roll(self) -> float | None:
        """The roll in :class:`~renderer.camera.PhotoCamera`'s convention (sign flipped)."""
        return None if self.roll_deg is None else -self.roll_deg

    def to_json(self, photo: str) -> dict:
        """The JSON object ``neucomp camera --json`` prints for ``photo``."""
        def r(v, nd):
            return None if v is None else round(float(v), nd)
        return {"photo": photo, "fov_y_deg": r(self.fov_y_deg, 3), "pitch_deg": r(self.pitch_deg, 3),
                "roll_deg": r(self.roll_deg, 3), "horizon_y": r(self.horizon_y, 2), "source": self.source,
                "confidence": round(float(self.confidence), 3), "sources": dict(self.sources),
                "reason": dict(self.reasons), "width": self.width, "height": self.height,
                "segments": self.segments, "inliers": self.inliers}


def estimate_camera(rgb: np.ndarray, exif: ExifFov | None = None, *, seed: int = 0) -> CameraEstimate:
    """Estimate the camera of a photo.

    Parameters
    ----------
    rgb : (H, W, 3) float32
        The photo, linear light, as decoded (EXIF orientation applied).
    exif : ExifFov, optional
        Its EXIF reading (:func:`renderer.exif_camera.read_exif_fov`).
    seed : the RANSAC seed (the result is deterministic).

    Returns
    -------
    CameraEstimate
    """
    from .vanishing import detect_segments, fit_camera
    h, w = rgb.shape[:2]
    sources, reasons, conf = {}, {}, []
    values = dict.fromkeys(FIELDS)
    focal = None
    if exif is not None and exif.fov_y_deg is not None:
        values["fov_y_deg"] = float(exif.fov_y_deg)
        sources["fov_y_deg"] = "exif"
        conf.append(EXIF_CONFIDENCE)
        focal = 0.5 * h / math.tan(math.radians(exif.fov_y_deg) / 2.0)
    exif_reason = exif.reason if exif is not None and exif.reason else "no EXIF focal length"
    seg = detect_segments(rgb)
    failed = ""
    try:
        fit = fit_camera(seg, (w, h), focal=focal, seed=seed) if len(seg) else None
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:   # a degenerate fit answers nothing
        fit, failed = None, f"the line fit failed ({type(exc).__name__})"
    inliers = 0 if fit is None else fit.inliers
    if fit is None or inliers < MIN_INLIERS or inliers < MIN_INLIER_FRACTION * len(seg):
        why = failed or (f"too few consistent line segments ({len(seg)} found, {inliers} on vanishing points; "
                         f"at least {MIN_INLIERS} and {MIN_INLIER_FRACTION:.0%} needed)")
        for k in FIELDS:
            if values[k] is None:
                reasons[k] = why if k != "fov_y_deg" else f"{exif_reason}; {why}"
    else:
        sig = {k: SIGMA_INFLATION * v for k, v in fit.sigma.items()}
        support = min(1.0, inliers / 60.0)
        cand = {"pitch_deg": ("pitch", math.degrees(fit.pitch), math.degrees(sig["pitch"]), SIGMA_LIMITS["pitch"]),
                "roll_deg": ("roll", -math.degrees(fit.roll), math.degrees(sig["roll"]), SIGMA_LIMITS["roll"]),
                "horizon_y": ("horizon_row", fit.horizon_row, sig["horizon_row"],
                              SIGMA_LIMITS["horizon_row"] * h)}
        if focal is None:
            cand["fov_y_deg"] = ("fov_y", math.degrees(fit.fov_y), math.degrees(sig["fov_y"]), SIGMA_LIMITS["fov_y"])
        for key, (name, value, s, limit) in cand.items():
            if math.isfinite(value) and math.isfinite(s) and s <= limit:
                values[key] = float(value)
                sources[key] = "lines"
                conf.append(support * math.exp(-s / limit))
            else:
                unit = "px" if name == "horizon_row" else "°"
                spread = "undetermined" if not math.isfinite(s) else f"±{s:.2g}{unit}"
                why = f"the lines do not determine it ({spread}, at most ±{limit:.2g}{unit} is given)"
                reasons[key] = why if key != "fov_y_deg" else f"{exif_reason}; {why}"
    return CameraEstimate(fov_y_deg=values["fov_y_deg"], pitch_deg=values["pitch_deg"],
                          roll_deg=values["roll_deg"], horizon_y=values["horizon_y"], width=w, height=h,
                          sources=sources, reasons=reasons, confidence=float(min(conf)) if conf else 0.0,
                          segments=int(len(seg)), inliers=int(inliers))

"""What the lighting estimate could reach at best: ceilings for issue 15 item 2.

The evaluation of :mod:`nets.light_eval` photographs each panorama at a
random yaw. The photo seldom shows the dominant light (2 % of the 480
photos: the lights are above, the camera looks down 0–45°), so where that
light lies around the camera must come from other cues in the photo. These
ceilings say how much each kind of knowledge is worth, measured on the same
photos as the estimate:

- ``yaw_blind``: the true lighting with its azimuth unknown. It is the
  photo's true SH averaged over every turn about the vertical (only the
  m = 0 terms are left), with the c_0 that knowing the scene but not the yaw
  gives: the photo's brightness times the geometric mean over yaw of the
  scene's mean radiance divided by a crop's mean. It knows the panorama
  exactly, which no estimate does, and it cannot tell where around the
  camera the light is, which is what the issue's targets need. The average
  over yaw is the least-squares best guess for an unknown azimuth, so an
  estimate with no cue to the azimuth of the light should not do better.
- ``estimate_hdr``: the estimate of :mod:`nets.light_prior` fed the crop
  before the phone's processing (no clipping, tone curve, 8 bits or JPEG):
  what the processing costs it.
- ``estimate_turned``: the estimate turned about the vertical so that its
  dominant direction has the truth's azimuth (what SH Lighting's ``yaw_deg``
  alone can do with the azimuth).
- ``azimuth_given``: the estimate with the light's azimuth given, the truth's
  (:func:`nets.light_prior.estimate_from_cells` with an aligned prior, learnt
  without the photo's panorama): what a user who gives it gets (the viewer's
  sun handle, or a line drawn along a shadow in the photo: SH Lighting's
  ``light_azimuth``); ``azimuth_given_20`` the same with an error uniform in
  ±20° on the azimuth given (:data:`USER_AZIMUTH_ERROR_DEG`).
"""
from __future__ import annotations

import numpy as np

from renderer.sh import RGB_TO_LUMA, l1_azimuth, rotate_about_z

__all__ = ["azimuthal_average", "yaw_blind_c0_ratio", "hdr_photo", "turned_to", "azimuth_of", "CEILINGS",
           "CEILING_YAWS", "USER_AZIMUTH_ERROR_DEG"]

#: The methods this module adds to a report (``neucomp lighting eval --ceilings``).
CEILINGS = ("yaw_blind", "estimate_hdr", "estimate_turned", "azimuth_given", "azimuth_given_20")
#: The error of a user's azimuth in ``azimuth_given_20``: uniform in ± this, degrees.
USER_AZIMUTH_ERROR_DEG = 20.0
#: Yaws the scene's brightness is averaged over for ``yaw_blind``'s c_0.
CEILING_YAWS = 32
#: Long side of the small crops whose mean radiance gives ``yaw_blind``'s c_0, pixels.
_CROP_SIDE = 64


def azimuthal_average(c: np.ndarray, turns: int = 8) -> np.ndarray:
    """The mean of SH lighting ``c`` (9,) or (9, C) over ``turns`` equal turns about +Z.

    For order-3 SH, eight or more turns give the average over every azimuth
    exactly (the terms with |m| = 1, 2 cancel); returns float64 of ``c``'s shape.
    """
    if turns < 5:
        raise ValueError(f"azimuthal_average: {turns} turns cannot cancel the |m| = 2 terms (at least 5)")
    return np.mean([rotate_about_z(c, 360.0 * k / turns) for k in range(turns)], axis=0)


def azimuth_of(c: np.ndarray) -> float | None:
    """Azimuth (degrees) of the L1 band of SH ``c`` (9,), None when it has no horizontal part
    (:func:`renderer.sh.l1_azimuth`)."""
    return l1_azimuth(c, 1e-9)


def turned_to(c: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``c`` (9,) turned about +Z so that its dominant direction has ``truth``'s azimuth
    (unchanged when either has none); returns float64 (9,)."""
    a, b = azimuth_of(np.asarray(c)), azimuth_of(np.asarray(truth))
    return np.asarray(c, np.float64).copy() if a is None or b is None else rotate_about_z(c, b - a)


def _crop_mean(pano: np.ndarray, yaw_deg: float, spec) -> float:
    """Mean luminance of a small crop of ``pano`` with ``spec``'s pitch, FOV and aspect at ``yaw_deg``."""
    from renderer.panorama import crop_perspective
    w = _CROP_SIDE
    h = max(1, round(_CROP_SIDE * spec.height / spec.width))
    crop = crop_perspective(pano, yaw_deg=yaw_deg, pitch_deg=spec.pitch_deg, fov_y_deg=spec.fov_y_deg,
                            width=w, height=h)
    return float(np.mean(crop[..., :3] @ RGB_TO_LUMA))


def yaw_blind_c0_ratio(pano: np.ndarray, spec, yaws: int = CEILING_YAWS) -> float:
    """c_0 of a yaw-blind estimate over the truth's, for one photo.

    The estimate knows the scene's mean radiance ``m`` and, for the photo's
    pitch and FOV, the ratio ``ρ(ψ) = m / crop mean`` at every yaw ψ, but not
    the photo's own yaw: it takes the geometric mean of ``ρ`` over ``yaws``
    equal turns. The truth's ratio is ``ρ`` at the photo's yaw (exposure and
    white balance cancel).

    Parameters
    ----------
    pano : (H, W, 3) float32 equirect panorama, linear
    spec : nets.light_eval.PhotoSpec

    Returns
    -------
    float, the ratio (1: exact)
    """
    means = np.array([_crop_mean(pano, 360.0 * k / yaws, spec) for k in range(yaws)])
    own = _crop_mean(pano, spec.yaw_deg, spec)
    if own <= 0.0 or np.any(means <= 0.0):
        return float("nan")
    # ρ = m / crop mean; geometric mean of ρ over yaw divided by ρ at the photo's yaw
    return float(own * np.exp(-np.mean(np.log(means))))


def hdr_photo(pano: np.ndarray, spec, exposure: float) -> np.ndarray:
    """The photo of :func:`nets.light_eval.make_photo` before the phone's processing.

    Returns
    -------
    (spec.height, spec.width, 3) float32, linear, exposed and white balanced, unclipped
    """
    from nets.inference import resize
    from renderer.panorama import crop_perspective
    raw = crop_perspective(pano, yaw_deg=spec.yaw_deg, pitch_deg=spec.pitch_deg, fov_y_deg=spec.fov_y_deg,
                           width=2 * spec.width, height=2 * spec.height)
    raw = resize(raw, spec.width, spec.height)[..., :3]
    return (raw * np.float32(exposure) * np.asarray(spec.wb_gains, np.float32)).astype(np.float32)

"""Lighting estimation measured on photos of panoramas it never learnt from.

Protocol (issue 15, item 2):

- **Photos.** Each evaluation panorama is photographed ``views`` times by a
  pinhole camera from its centre (:func:`make_photo`): yaw uniform, pitch
  uniform in [0°, 45°], vertical field of view uniform in [35°, 75°], 4:3 or
  16:9, rendered at twice the size and area-averaged as a sensor integrates.
  Then what a phone does to it: an auto exposure that puts the photo's mean
  luminance at 0.18 × 2^U(−1, 1), a white-balance error (each channel
  × e^N(0, 0.08), luminance kept), clipping at 1, the sRGB curve, 8 bits and
  JPEG at quality 60–95; the estimator reads it back to linear as the app's
  Load Image does.  The truth is the panorama's SH (exposure and white
  balance applied) rotated into the photo's world frame, unwindowed (the
  best order-3 fit of the panorama's irradiance); estimates and baselines
  are windowed as the SH Lighting node renders them (the weakest window
  that keeps the irradiance non-negative, :func:`renderer.sh.window_for`).
- **Leave-panorama-out.** The prior that estimates a panorama's photos is
  learnt from every *other* panorama; no photo is ever a crop of a panorama
  its prior saw.
- **Figures per photo** (:func:`photo_figures`): the diffuse-sphere
  scale-invariant RMSE over the whole sphere of normals (relative to the RMS
  of the true irradiance), the angle between the dominant directions of the
  L1 bands, and the ratio of the c_0 terms.
- **Baselines**: *ambient only* (a constant lighting) and *mean SH* (the
  mean normalised lighting of the training panoramas, symmetric in
  azimuth), both scaled to the photo's mean radiance (c_0 = 4π·Y_0·mean,
  as if the photo showed an average part of the sphere).
- Photos whose top edge is below the horizon are *ground only*; the others
  show the horizon.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from renderer.sh import RGB_TO_LUMA, SH_COUNT, eval_irradiance, fibonacci_sphere, rotate_sh, window_for

from .light_prior import (C0_PER_MEAN, Hyper, LightPrior, PanoramaSample, bin_photo, estimate_from_cells,
                          estimate_lighting, fit_prior)

#: Targets of issue 15 item 2.
TARGET_SI_GAIN = 0.30         # median si-RMSE at least 30 % below both baselines
TARGET_ANGLE_DEG = 25.0       # median angle at most 25° ...
TARGET_ANGLE_GAIN = 0.30      # ... and 30 % below the mean-SH baseline's
TARGET_C0_FACTOR = 1.5        # c_0 within × 1.5 ...
TARGET_C0_SHARE = 0.80        # ... for at least 80 % of the photos
METHODS = ("estimate", "ambient", "mean_sh")
#: An extra method reported when the shipped light net is given (the paper's, for comparison).
LIGHT_NET = "light_net"
#: Methods reported only when asked for, in the order the tables list them (nets.light_ceilings).
OPTIONAL_METHODS = (LIGHT_NET, "yaw_blind", "estimate_hdr", "estimate_turned", "azimuth_given", "azimuth_given_20")
_NORMALS = fibonacci_sphere(2048)


@dataclass(frozen=True)
class PhotoSpec:
    """The camera and the phone processing of one synthetic photo."""

    yaw_deg: float
    pitch_deg: float
    fov_y_deg: float
    width: int
    height: int
    exposure_grey: float       # the photo's mean luminance after auto exposure
    wb_gains: tuple[float, float, float]
    jpeg_quality: int

    @property
    def ground_only(self) -> bool:
        """True when the photo's top edge is below the horizon."""
        return self.pitch_deg - 0.5 * self.fov_y_deg > 0.0

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["wb_gains"] = list(self.wb_gains)
        d["ground_only"] = self.ground_only
        return d


def random_spec(rng: np.random.Generator, long_side: int = 320) -> PhotoSpec:
    """A random :class:`PhotoSpec` (module docstring's distribution)."""
    aspect = 4.0 / 3.0 if rng.random() < 0.5 else 16.0 / 9.0
    w, h = long_side, int(round(long_side / aspect))
    gains = np.exp(rng.normal(0.0, 0.08, 3))
    gains /= float(gains @ RGB_TO_LUMA)
    return PhotoSpec(float(rng.uniform(0, 360)), float(rng.uniform(0, 45)), float(rng.uniform(35, 75)), w, h,
                     float(0.18 * 2.0 ** rng.uniform(-1, 1)), tuple(float(g) for g in gains),
                     int(rng.integers(60, 96)))


def make_photo(pano: np.ndarray, spec: PhotoSpec) -> tuple[np.ndarray, float]:
    """An 8-bit phone photo of a panorama, read back to linear.

    Parameters
    ----------
    pano : (H, W, 3) float32 equirect panorama, linear (renderer.panorama's convention)
    spec : PhotoSpec

    Returns
    -------
    photo : (spec.height, spec.width, 3) float32, linear, in [0, 1]
    exposure : float, the factor the panorama was multiplied by (before the white balance)
    """
    import cv2
    from nets.inference import resize
    from renderer.colour import linear_to_srgb, srgb_to_linear
    from renderer.panorama import crop_perspective
    raw = crop_perspective(pano, yaw_deg=spec.yaw_deg, pitch_deg=spec.pitch_deg, fov_y_deg=spec.fov_y_deg,
                           width=2 * spec.width, height=2 * spec.height)
    raw = resize(raw, spec.width, spec.height)
    mean = float(np.mean(raw[..., :3] @ RGB_TO_LUMA))
    exposure = spec.exposure_grey / max(mean, 1e-12)
    img = np.clip(raw[..., :3] * exposure * np.asarray(spec.wb_gains, np.float32), 0.0, 1.0)
    code = np.round(linear_to_srgb(img) * 255.0).astype(np.uint8)
    ok, jpg = cv2.imencode(".jpg", code[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg_quality])
    back = cv2.imdecode(jpg, cv2.IMREAD_COLOR)[..., ::-1]
    return srgb_to_linear(back.astype(np.float32) / 255.0).astype(np.float32), exposure


def true_lighting(pano_sh_rgb: np.ndarray, spec: PhotoSpec, exposure: float) -> np.ndarray:
    """The luminance SH (9,) of a photo's world (unwindowed): panorama SH (9, 3) in its frame."""
    from renderer.panorama import photo_frame_rotation
    c = pano_sh_rgb * exposure * np.asarray(spec.wb_gains)[None, :]
    return rotate_sh(c @ RGB_TO_LUMA, photo_frame_rotation(spec.yaw_deg))


def rendered(c: np.ndarray) -> np.ndarray:
    """``c`` windowed as the SH Lighting node renders it (for irradiance)."""
    return window_for(c, "irradiance")[0]


def dominant_direction(c: np.ndarray) -> np.ndarray:
    """Unit direction (3,) of the L1 band of SH ``c`` (9,): (c_3, c_1, c_2) = (x, y, z)."""
    d = np.array([c[3], c[1], c[2]], dtype=np.float64)
    n = np.linalg.norm(d)
    return d / n if n > 0 else np.array([0.0, 0.0, 1.0])


def photo_figures(est: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Figures of one estimate (9,) against the truth (9,) (module docstring).

    Returns ``si_rmse`` (relative), ``angle_deg`` and ``c0_ratio``.
    """
    e = eval_irradiance(np.asarray(est, np.float64), _NORMALS)
    t = eval_irradiance(np.asarray(truth, np.float64), _NORMALS)
    scale = float(e @ t / max(e @ e, 1e-30))
    si = math.sqrt(float(np.mean((scale * e - t) ** 2))) / max(math.sqrt(float(np.mean(t * t))), 1e-30)
    cos = float(np.clip(dominant_direction(est) @ dominant_direction(truth), -1.0, 1.0))
    return {"si_rmse": si, "angle_deg": math.degrees(math.acos(cos)),
            "c0_ratio": float(est[0] / truth[0]) if truth[0] > 0 else float("nan")}


def colour_error(est_rgb0: np.ndarray, truth_rgb0: np.ndarray) -> float:
    """RMS over R, G, B of the log ratio of the chromaticities (each colour
    divided by its luminance) of two light colours (3,), e.g. the c_0 terms."""
    e = np.maximum(np.asarray(est_rgb0, np.float64), 1e-9)
    t = np.maximum(np.asarray(truth_rgb0, np.float64), 1e-9)
    return float(np.sqrt(np.mean(np.log((e / (e @ RGB_TO_LUMA)) / (t / (t @ RGB_TO_LUMA))) ** 2)))


def baselines(prior: LightPrior, photo: np.ndarray) -> dict[str, np.ndarray]:
    """The two baselines' SH (9,) for a photo (module docstring)."""
    c0 = C0_PER_MEAN * float(np.mean(photo[..., :3] @ RGB_TO_LUMA))
    ambient = np.zeros(SH_COUNT)
    ambient[0] = c0
    mean_sh = prior.mean_sh().copy()
    for i in (1, 3, 4, 5, 7, 8):          # symmetric in azimuth: only the m = 0 terms stay
        mean_sh[i] = 0.0
    return {"ambient": ambient, "mean_sh": rendered(mean_sh * (c0 / C0_PER_MEAN))}


def reported_methods(rows: Sequence[dict]) -> tuple[str, ...]:
    """The methods of photo rows: METHODS and those of OPTIONAL_METHODS any row holds (a
    panorama's light with no azimuth has no ``azimuth_given`` rows)."""
    return METHODS + tuple(m for m in OPTIONAL_METHODS if any(m in r for r in rows))


def summarise(rows: Sequence[dict]) -> dict:
    """Medians and shares over photo rows (each with ``<method>`` figure dicts; an optional method
    over the rows that have it, ``photos`` of its own when they are fewer)."""
    out = {"photos": len(rows)}
    methods = reported_methods(rows)
    for m in methods:
        have = [r for r in rows if m in r]
        si = np.array([r[m]["si_rmse"] for r in have])
        ang = np.array([r[m]["angle_deg"] for r in have])
        c0 = np.array([r[m]["c0_ratio"] for r in have])
        within = np.abs(np.log(c0)) <= math.log(TARGET_C0_FACTOR)
        out[m] = {"median_si_rmse": float(np.median(si)) if len(have) else float("nan"),
                  "median_angle_deg": float(np.median(ang)) if len(have) else float("nan"),
                  "median_c0_ratio": float(np.median(c0)) if len(have) else float("nan"),
                  "c0_within_1_5": float(np.mean(within)) if len(have) else float("nan")}
        if len(have) != len(rows):
            out[m]["photos"] = len(have)
    if rows and "colour_err" in rows[0]["estimate"]:
        out["estimate"]["median_colour_err"] = float(np.median([r["estimate"]["colour_err"] for r in rows]))
        out["white_median_colour_err"] = float(np.median([r["white_colour_err"] for r in rows]))
    if rows:
        e, a, s = out["estimate"], out["ambient"], out["mean_sh"]
        out["targets"] = {
            "si_rmse_30pct_below_both": bool(e["median_si_rmse"] <= (1 - TARGET_SI_GAIN) * min(
                a["median_si_rmse"], s["median_si_rmse"])),
            "angle_at_most_25": bool(e["median_angle_deg"] <= TARGET_ANGLE_DEG),
            "angle_30pct_below_mean_sh": bool(e["median_angle_deg"] <= (1 - TARGET_ANGLE_GAIN) *
                                              s["median_angle_deg"]),
            "c0_within_1_5_for_80pct": bool(e["c0_within_1_5"] >= TARGET_C0_SHARE)}
    return out


def evaluate_panorama(prior: LightPrior, pano: np.ndarray, name: str, specs: Sequence[PhotoSpec],
                      pano_sh_rgb: np.ndarray | None = None, light_net=None,
                      assumed_camera: tuple[float, float] | None = None, ceilings: bool = False,
                      aligned_prior: LightPrior | None = None, seed: int = 0) -> list[dict]:
    """Figure rows for the photos ``specs`` of one panorama under ``prior``
    (and of the light net, a :class:`nets.inference.NetModel`, when given).
    ``assumed_camera`` (vertical FOV, pitch in degrees) replaces each photo's
    true camera in the estimate, as when a user leaves the camera node alone.
    ``ceilings`` adds :mod:`nets.light_ceilings`' methods (``azimuth_given*`` need
    ``aligned_prior``, learnt without this panorama; ``seed`` draws their azimuth errors)."""
    from renderer.sh import project_equirect
    sh_rgb = project_equirect(pano[..., :3]) if pano_sh_rgb is None else pano_sh_rgb
    rows = []
    for spec in specs:
        photo, exposure = make_photo(pano, spec)
        truth = true_lighting(sh_rgb, spec, exposure)
        fov, pitch = assumed_camera or (spec.fov_y_deg, spec.pitch_deg)
        cells = bin_photo(prior.grid, photo, fov_y_deg=fov, pitch_deg=pitch)    # estimate_lighting's binning,
        estimate = estimate_from_cells(prior, cells)                            # kept for the aligned prior
        est = rendered(estimate.sh)
        base = baselines(prior, photo)
        truth_rgb0 = sh_rgb[0] * np.asarray(spec.wb_gains)
        rows.append({"panorama": name, "spec": spec.as_dict(), "truth": truth.tolist(),
                     "estimate": photo_figures(est, truth) | {
                         "colour_err": colour_error(estimate.sh_rgb[0], truth_rgb0)},
                     "white_colour_err": colour_error(np.ones(3), truth_rgb0), "estimate_sh": est.tolist(),
                     "ambient": photo_figures(base["ambient"], truth),
                     "mean_sh": photo_figures(base["mean_sh"], truth)})
        if light_net is not None:
            from .inference import estimate_light
            net = rendered(estimate_light(light_net, photo))
            rows[-1][LIGHT_NET] = photo_figures(net, truth)
        if ceilings:
            from .light_ceilings import azimuth_of, azimuthal_average, hdr_photo, turned_to, yaw_blind_c0_ratio
            blind = rendered(azimuthal_average(truth) * yaw_blind_c0_ratio(pano, spec))
            rows[-1]["yaw_blind"] = photo_figures(blind, truth)
            hdr = estimate_lighting(prior, hdr_photo(pano, spec, exposure), fov_y_deg=fov, pitch_deg=pitch,
                                    clip_level=math.inf)
            rows[-1]["estimate_hdr"] = photo_figures(rendered(hdr.sh), truth)
            rows[-1]["estimate_turned"] = photo_figures(turned_to(est, truth), truth)
            phi = azimuth_of(truth)
            if aligned_prior is not None and phi is not None:
                from .light_ceilings import USER_AZIMUTH_ERROR_DEG
                if aligned_prior.grid != prior.grid:
                    cells = bin_photo(aligned_prior.grid, photo, fov_y_deg=fov, pitch_deg=pitch)
                error = float(np.random.default_rng([seed, len(rows)]).uniform(-1.0, 1.0)) * USER_AZIMUTH_ERROR_DEG
                for method, az in (("azimuth_given", phi), ("azimuth_given_20", phi + error)):
                    rows[-1][method] = photo_figures(rendered(estimate_from_cells(aligned_prior, cells, az).sh), truth)
    return rows


def leave_one_out(samples: Sequence[PanoramaSample], panoramas: dict[str, np.ndarray],
                  evaluate: Sequence[str], *, views: int = 16, seed: int = 0, hyper: Hyper | None = None,
                  groups: dict[str, str] | None = None, light_net=None,
                  assumed_camera: tuple[float, float] | None = None, ceilings: bool = False,
                  progress: bool = False) -> list[dict]:
    """Leave-panorama-out rows: each panorama of ``evaluate`` is photographed
    ``views`` times and estimated by a prior fit on every other sample.

    Parameters
    ----------
    samples : the reduced panoramas (training material), names unique
    panoramas : name → (H, W, 3) float32 panorama, for every name in ``evaluate``
    evaluate : names of the panoramas to photograph
    groups : name → scene; samples of the evaluated panorama's scene (the
        same place in two packages) are left out of its prior too
    ceilings : add :mod:`nets.light_ceilings`' methods to every row
    """
    groups = groups or {}
    scene = lambda n: groups.get(n, n)   # noqa: E731
    from renderer.sh import project_equirect
    it = list(evaluate)
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="leave-panorama-out", unit="pano", leave=False)
    rows = []
    for k, name in enumerate(it):
        train = [s for s in samples if scene(s.name) != scene(name)]
        prior = fit_prior(train, hyper=hyper)
        aligned = fit_prior(train, hyper=hyper, aligned=True) if ceilings else None
        rng = np.random.default_rng([seed, k])
        specs = [random_spec(rng) for _ in range(views)]
        pano = panoramas[name]
        rows += evaluate_panorama(prior, pano, name, specs, project_equirect(pano[..., :3]), light_net,
                                  assumed_camera, ceilings, aligned, seed=seed * 1000 + k)
    return rows


def report(rows: Sequence[dict]) -> dict:
    """The JSON report: totals, ground-only and horizon views, per panorama."""
    names = sorted({r["panorama"] for r in rows})
    return {"all": summarise(rows),
            "ground_only": summarise([r for r in rows if r["spec"]["ground_only"]]),
            "horizon": summarise([r for r in rows if not r["spec"]["ground_only"]]),
            "per_panorama": {n: summarise([r for r in rows if r["panorama"] == n]) for n in names}}


def format_markdown(result: dict) -> str:
    """A Markdown table of :func:`report`'s result."""
    lines = ["| photos | method | median si-RMSE | median angle ° | median c0 ratio | c0 within ×1.5 |",
             "|---|---|---|---|---|---|"]
    for key, title in (("all", "all"), ("ground_only", "ground only"), ("horizon", "with horizon")):
        s = result[key]
        for m in METHODS + tuple(m for m in OPTIONAL_METHODS if m in s):
            f = s[m]
            lines.append(f"| {title} ({s['photos']}) | {m} | {f['median_si_rmse']:.3f} | "
                         f"{f['median_angle_deg']:.1f} | {f['median_c0_ratio']:.2f} | "
                         f"{100 * f['c0_within_1_5']:.0f} % |")
    if "white_median_colour_err" in result["all"]:
        a = result["all"]
        lines += ["", f"Colour of the light (c_0's chromaticity, RMS log error over R, G, B): estimate "
                      f"{a['estimate']['median_colour_err']:.3f}, white {a['white_median_colour_err']:.3f} (medians)."]
    return "\n".join(lines)

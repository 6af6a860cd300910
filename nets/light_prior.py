"""Lighting from one photo: the pixels it shows, completed by a learnt prior.

A photo shows a small part of the sphere of light around the camera.  Where
it looks, its pixels *are* that radiance (a crop of a panorama is exactly
the panorama there); everywhere else the light has to be guessed from what
lighting is usually like given what is seen.  This module makes that guess
with a Gaussian model learnt from real and synthetic panoramas (lognormal
kriging on the sphere):

- A panorama is reduced to the mean radiance of each cell of a coarse grid
  in the photo's world frame (:class:`renderer.sky_grid.SkyGrid`, 16 × 32
  cells), divided by its mean radiance over the sphere, and taken in logs:
  ``y = log(x / mean + δ)``.  Its SH lighting divided by the same mean is
  ``c_n`` (``c_n[0] = 4π·Y_0`` always).
- The prior is the joint Gaussian of ``v = [y, c_n[1:]]`` over the training
  panoramas turned about +Z by every whole cell and mirrored (the yaw of a
  photo in its panorama is arbitrary): mean ``μ``, covariance ``Σ`` shrunk
  towards its diagonal.
- A photo gives ``y`` on the cells it sees, up to an unknown offset
  ``m = log(k · mean)`` (its exposure times the scene's mean radiance):
  ``y_o = m + w_o``.  The offset is the generalised-least-squares fit of the
  seen cells against the prior; the rest of the lighting is the Gaussian
  conditional mean ``c_n = μ_c + Σ_co K⁻¹ (y_o − μ_o − m)`` with
  ``K = Σ_oo + R`` (``R``: per-cell noise, larger for cells the photo only
  grazes), and ``c = e^m · c_n``.

**When the light's azimuth is known** (the user gives it: the viewer's sun
handle, or a line drawn along a shadow in the photo), an *aligned* prior is
used instead: the same Gaussian over the panoramas each turned so that its
dominant direction (the L1 band) is at azimuth 0, not over every yaw.  The
photo's cells are turned by the given azimuth into that frame, conditioned on,
and the lighting turned back (:func:`estimate_from_cells` ``azimuth_deg``):
the prior then knows where the light is, not only how high.

Everything is linear algebra on a few hundred numbers: an estimate takes
about a millisecond after the photo is binned.  Clipped pixels (an 8-bit
photo's highlights) are lower bounds; a cell that is mostly clipped counts
as seen with its clipped value (it is bright there) but with more noise.
"""
from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from renderer.errors import InputError
from renderer.sh import RGB_TO_LUMA, SH_COUNT, project_equirect, rotate_about_z
from renderer.sky_grid import CLIP_LEVEL, PhotoCells, SkyGrid, panorama_cells, photo_cells

__all__ = ["LightPrior", "PanoramaSample", "panorama_sample", "fit_prior", "load_prior", "save_prior",
           "estimate_lighting", "bin_photo", "estimate_from_cells", "PRIOR_FILE", "ALIGNED_PRIOR_FILE",
           "PRIOR_VERSION"]

PRIOR_VERSION = 1
PRIOR_FILE = "light_prior.npz"
#: The shipped aligned prior (``neucomp lighting fit --aligned``), for a given light azimuth.
ALIGNED_PRIOR_FILE = "light_prior_aligned.npz"
#: Y_0 · 4π: c_0 of a lighting whose mean radiance over the sphere is 1.
C0_PER_MEAN = 0.28209479177387814 * 4.0 * np.pi
#: SH coefficients that change sign when the world is mirrored y → −y (Y ∝ y, xy, yz).
MIRROR_Y = np.array([1, -1, 1, 1, -1, -1, 1, 1, 1], dtype=np.float64)
#: Size the panoramas are area-averaged to before binning (a multiple of every grid used).
PANORAMA_SIZE = (256, 512)
#: Rec. 709 luminance weights (renderer.sh.RGB_TO_LUMA).
LUMA = RGB_TO_LUMA


@dataclass(frozen=True)
class Hyper:
    """Settings of the prior and of the estimate (chosen by leave-panorama-out
    validation on the training panoramas, :mod:`nets.light_eval`)."""

    delta: float = 1e-3        # floor of the normalised radiance before the log
    shrink: float = 0.2        # share of the covariance moved to its diagonal
    noise: float = 0.4         # std of a fully seen cell's log radiance (JPEG, tone curve, blur)
    censor_share: float = 0.2  # cells with at least this share of clipped pixels are lower bounds
    min_coverage: float = 0.02  # cells seen over less of their solid angle are ignored
    tint_strength: float = 0.3  # power of the photo's grey-world colour in the light's colour (0: white)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class PanoramaSample:
    """One training panorama reduced for the prior.

    Attributes
    ----------
    name : str
    cells : (rows, cols) float64, mean luminance per grid cell, panorama units
    sh : (9,) float64, luminance SH of the whole panorama (unwindowed), panorama frame
    weight : float, the panorama's weight in the prior
    """

    name: str
    cells: np.ndarray
    sh: np.ndarray
    weight: float = 1.0


@dataclass
class LightPrior:
    """The joint Gaussian of a panorama's log cells and normalised SH (module docstring).

    Attributes
    ----------
    grid : SkyGrid
    mean : (N + 8,) float64, ``μ`` of ``[y (N cells, row-major), c_n[1:]]``
    cov : (N + 8, N + 8) float64, ``Σ`` (shrunk)
    hyper : Hyper
    info : dict, provenance (panoramas, weights, command)
    aligned : bool, learnt from panoramas turned so that their dominant direction is at azimuth 0
        (for a light azimuth that is given); else from every yaw
    """

    grid: SkyGrid
    mean: np.ndarray
    cov: np.ndarray
    hyper: Hyper = field(default_factory=Hyper)
    info: dict = field(default_factory=dict)
    aligned: bool = False

    @property
    def cells(self) -> int:
        return self.grid.size

    def mean_sh(self) -> np.ndarray:
        """(9,) the prior's mean normalised lighting (mean radiance 1), symmetric in azimuth."""
        return np.concatenate([[C0_PER_MEAN], self.mean[self.cells:]])


def panorama_sample(name: str, pano: np.ndarray, grid: SkyGrid, weight: float = 1.0) -> PanoramaSample:
    """Reduce an equirect panorama (H, W, 3) or (H, W) float, linear, for the prior."""
    import cv2
    p = np.asarray(pano, dtype=np.float32)
    if p.ndim == 3:
        p = p[..., :3] @ LUMA.astype(np.float32) if p.shape[2] >= 3 else p[..., 0]
    if not np.all(np.isfinite(p)):
        raise InputError(f"panorama {name}: holds non-finite values")
    p = np.maximum(p, 0.0)
    h, w = PANORAMA_SIZE
    if p.shape != (h, w):
        p = cv2.resize(p, (w, h), interpolation=cv2.INTER_AREA)
    return PanoramaSample(name, panorama_cells(p, grid), project_equirect(p), float(weight))


def _normalised(sample: PanoramaSample, grid: SkyGrid, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """``y`` (rows, cols), the log cells over the mean radiance, and ``c_n`` (9,), the SH over it."""
    sa = grid.solid_angles()
    mean = float(np.sum(sample.cells * sa) / (4.0 * np.pi))
    if not mean > 0.0:
        raise InputError(f"panorama {sample.name}: is black")
    return np.log(sample.cells / mean + delta), sample.sh / mean


def _augmented(sample: PanoramaSample, grid: SkyGrid, delta: float) -> np.ndarray:
    """(2·cols, N + 8) rows ``[y, c_n[1:]]`` of every whole-cell yaw, plain and mirrored."""
    y, cn = _normalised(sample, grid, delta)
    rows = []
    for mirrored in (False, True):
        yy, cc = (y[:, ::-1], cn * MIRROR_Y) if mirrored else (y, cn)
        for k in range(grid.cols):
            # Rolling the columns by k turns the panorama by −k cells about +Z.
            rows.append(np.concatenate([np.roll(yy, k, axis=1).ravel(),
                                        rotate_about_z(cc, -360.0 * k / grid.cols)[1:]]))
    return np.asarray(rows)


def _aligned(sample: PanoramaSample, grid: SkyGrid, delta: float) -> np.ndarray:
    """(6, N + 8) rows ``[y, c_n[1:]]`` of the panorama turned by the whole cell that brings its
    dominant azimuth nearest 0, and by one cell either side, plain and mirrored (y → −y keeps
    azimuth 0)."""
    y, cn = _normalised(sample, grid, delta)
    k = int(round(np.degrees(np.arctan2(cn[1], cn[3])) / (360.0 / grid.cols)))
    rows = []
    for kk in (k - 1, k, k + 1):
        # rolling the columns by kk turns the panorama by −kk cells about +Z (as _augmented)
        yy, cc = np.roll(y, kk, axis=1), rotate_about_z(cn, -360.0 * kk / grid.cols)
        for mirrored in (False, True):
            y2, c2 = (yy[:, ::-1], cc * MIRROR_Y) if mirrored else (yy, cc)
            rows.append(np.concatenate([y2.ravel(), c2[1:]]))
    return np.asarray(rows)


def fit_prior(samples: Sequence[PanoramaSample], grid: SkyGrid | None = None, hyper: Hyper | None = None,
              info: dict | None = None, aligned: bool = False) -> LightPrior:
    """The prior of :class:`LightPrior` from reduced panoramas.

    Parameters
    ----------
    samples : sequence of PanoramaSample (made with the same grid)
    grid : SkyGrid, default the samples' grid (16 × 32)
    hyper : Hyper
    info : dict stored with the prior
    aligned : bool
        Learn the aligned prior (each panorama turned to put its dominant direction at azimuth
        0, :attr:`LightPrior.aligned`) instead of the one over every yaw.

    Returns
    -------
    LightPrior
    """
    if not samples:
        raise InputError("light prior: no panoramas to learn from")
    hyper = hyper or Hyper()
    grid = grid or SkyGrid(*samples[0].cells.shape)
    rows, weights = [], []
    for s in samples:
        if s.cells.shape != (grid.rows, grid.cols):
            raise InputError(f"panorama {s.name}: reduced on another grid {s.cells.shape}")
        a = (_aligned if aligned else _augmented)(s, grid, hyper.delta)
        rows.append(a)
        weights.append(np.full(len(a), s.weight / len(a)))
    x, w = np.concatenate(rows), np.concatenate(weights)
    w = w / w.sum()
    mean = w @ x
    d = x - mean
    cov = (d * w[:, None]).T @ d
    cov = (1.0 - hyper.shrink) * cov + hyper.shrink * np.diag(np.diag(cov))
    meta = dict(info or {})
    meta.setdefault("panoramas", [{"name": s.name, "weight": s.weight} for s in samples])
    return LightPrior(grid, mean, cov, hyper, meta, aligned)


def save_prior(prior: LightPrior, path: str | os.PathLike) -> Path:
    """Write a prior as a compressed ``.npz`` (atomically); returns the path."""
    import io
    from renderer.atomic import atomic_write_bytes
    meta = {"version": PRIOR_VERSION, "grid": [prior.grid.rows, prior.grid.cols],
            "hyper": prior.hyper.as_dict(), "info": prior.info, "aligned": prior.aligned}
    buf = io.BytesIO()
    np.savez_compressed(buf, mean=prior.mean.astype(np.float64), cov=prior.cov.astype(np.float32),
                        meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    p = Path(path)
    atomic_write_bytes(p, buf.getvalue())
    return p


def load_prior(path: str | os.PathLike | None = None) -> LightPrior:
    """Read a prior written by :func:`save_prior` (default: the shipped one).

    Raises
    ------
    InputError
        The file is missing, not a prior, or of a newer version.
    """
    if path is None:
        from resources import RESOURCES_DIR
        path = Path(RESOURCES_DIR) / "models" / PRIOR_FILE
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            mean, cov = np.asarray(z["mean"], np.float64), np.asarray(z["cov"], np.float64)
    except FileNotFoundError:
        raise InputError(f"light prior {p}: file not found") from None
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise InputError(f"light prior {p}: not a light prior file ({exc})") from None
    if meta.get("version", 0) > PRIOR_VERSION:
        raise InputError(f"light prior {p}: version {meta.get('version')} is newer than this build "
                         f"({PRIOR_VERSION})")
    grid = SkyGrid(*meta["grid"])
    if mean.shape != (grid.size + SH_COUNT - 1,) or cov.shape != (mean.size, mean.size):
        raise InputError(f"light prior {p}: arrays do not match its {grid.rows}×{grid.cols} grid")
    known = {f.name for f in dataclasses.fields(Hyper)}
    hyper = Hyper(**{k: v for k, v in meta.get("hyper", {}).items() if k in known})
    return LightPrior(grid, mean, cov, hyper, meta.get("info", {}), bool(meta.get("aligned", False)))


@dataclass(frozen=True)
class Estimate:
    """A lighting estimate.

    Attributes
    ----------
    sh : (9,) float64, luminance SH, the photo's world frame, the photo's linear units (unwindowed)
    sh_rgb : (9, 3) float64, the same with the photo's mean colour of light (see :func:`estimate_lighting`)
    seen_cells : int, cells of the grid the photo shows
    clipped_share : float, share of the seen solid angle whose pixels clip
    log_offset : float, ``m``: log of exposure × mean radiance
    """

    sh: np.ndarray
    sh_rgb: np.ndarray
    seen_cells: int
    clipped_share: float
    log_offset: float

    def as_dict(self) -> dict:
        return {"sh": [float(x) for x in self.sh], "seen_cells": self.seen_cells,
                "clipped_share": self.clipped_share, "log_offset": self.log_offset}


def _truncated_mean(mu: np.ndarray, sd: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """E[y | y ≥ lower] for y ~ N(mu, sd²), elementwise (float64 arrays)."""
    from scipy.special import erfcx
    alpha = (lower - mu) / sd
    # φ(α) / (1 − Φ(α)) = sqrt(2/π) / erfcx(α/√2), stable for large α
    hazard = np.sqrt(2.0 / np.pi) / erfcx(alpha / np.sqrt(2.0))
    return np.maximum(mu + sd * hazard, lower)


def estimate_from_cells(prior: LightPrior, seen: PhotoCells, azimuth_deg: float | None = None) -> Estimate:
    """:func:`estimate_lighting` from a photo already binned on the prior's grid (:func:`bin_photo`).

    ``azimuth_deg``: the light's azimuth in the photo's world frame (degrees counter-clockwise
    from +X), when it is given; ``prior`` must then be aligned (:func:`fit_prior` ``aligned``).
    The cells are turned by the nearest whole cell into the prior's frame and the lighting back.
    """
    if azimuth_deg is not None and not prior.aligned:
        raise InputError(f"lighting estimate: a given light azimuth needs an aligned prior ({ALIGNED_PRIOR_FILE}, "
                         f"made by neucomp lighting fit --aligned); this one was learnt over every yaw")
    if azimuth_deg is None and prior.aligned:
        raise InputError("lighting estimate: this prior is aligned (neucomp lighting fit --aligned): it needs "
                         "the light's azimuth given")
    shift = 0
    if azimuth_deg is not None:
        if not np.isfinite(azimuth_deg):
            raise InputError(f"lighting estimate: the light azimuth {azimuth_deg} is not a number")
        g = prior.grid
        shift = int(round(float(azimuth_deg) / (360.0 / g.cols)))

        def roll(a):
            # rolling the columns by `shift` turns the world by −shift cells: the light to azimuth ≈ 0
            a = np.asarray(a)
            return np.roll(a.reshape(g.rows, g.cols, *a.shape[1:]), shift, axis=1).reshape(a.shape)
        seen = PhotoCells(roll(seen.radiance), roll(seen.coverage), roll(seen.clipped))
    est = _conditional(prior, seen)
    if shift:
        turn = 360.0 * shift / prior.grid.cols
        est = dataclasses.replace(est, sh=rotate_about_z(est.sh, turn), sh_rgb=rotate_about_z(est.sh_rgb, turn))
    return est


def _conditional(prior: LightPrior, seen: PhotoCells) -> Estimate:
    """The Gaussian conditional of the module docstring, in the prior's frame."""
    h = prior.hyper
    n = prior.cells
    rad = np.asarray(seen.radiance, np.float64)
    lum = rad[:, :3] @ LUMA if rad.shape[1] >= 3 else rad[:, 0]
    obs = np.flatnonzero(seen.coverage >= h.min_coverage)
    if obs.size == 0:
        raise InputError("lighting estimate: the photo shows no part of the sphere (check the camera)")
    x_o = np.maximum(lum[obs], 0.0)
    censored = seen.clipped[obs] >= h.censor_share
    var = h.noise ** 2 / np.maximum(seen.coverage[obs], 1e-6)
    mu_o, mu_c = prior.mean[obs], prior.mean[n:]
    k_oo = prior.cov[np.ix_(obs, obs)] + np.diag(var)
    s_co = prior.cov[np.ix_(np.arange(n, prior.mean.size), obs)]
    chol = np.linalg.cholesky(k_oo)

    def solve(b):
        return np.linalg.solve(chol.T, np.linalg.solve(chol, b))

    ones_k = solve(np.ones(obs.size))
    k_inv_diag = np.diag(solve(np.eye(obs.size))) if censored.any() else None
    scale = max(float(np.sum(x_o * seen.coverage[obs]) / max(np.sum(seen.coverage[obs]), 1e-12)), 1e-12)
    m = np.log(scale)
    y_o = np.log(x_o + h.delta * scale)
    lower = y_o.copy()
    for _ in range(4):
        # δ is relative to the unknown mean radiance e^m
        lower = np.log(x_o + h.delta * np.exp(m))
        y_o = np.where(censored, np.maximum(y_o, lower), lower)
        m = float(ones_k @ (y_o - mu_o) / ones_k.sum())
        if k_inv_diag is not None:
            # A mostly clipped cell only says "at least this bright": its value
            # becomes the mean of its leave-one-out prediction truncated below
            # at what it shows (a Tobit step).
            a = solve(y_o - mu_o - m)
            loo_mu = y_o - a / k_inv_diag
            loo_sd = 1.0 / np.sqrt(k_inv_diag)
            y_o = np.where(censored, _truncated_mean(loo_mu, loo_sd, lower), y_o)
    resid = y_o - mu_o - m
    cn = mu_c + s_co @ solve(resid)
    sh = np.exp(m) * np.concatenate([[C0_PER_MEAN], cn])
    # Colour of the light: the photo's mean colour (grey-world on what it shows)
    # shrunk towards white: the photo's colour is partly its surfaces' (grass,
    # brick), and on held-out photos the power 0.3 halved the error of full
    # grey-world (median RMS log chromaticity error 0.100 against 0.174; white: 0.128).
    w = seen.coverage[obs]
    colour = (rad[obs, :3].T @ w) / max(w.sum(), 1e-12) if rad.shape[1] >= 3 else np.ones(3)
    lum_c = float(colour @ LUMA)
    tint = np.maximum(colour / lum_c, 1e-6) ** h.tint_strength if lum_c > 0 else np.ones(3)
    tint = tint / float(tint @ LUMA)
    clipped = float(np.sum(seen.clipped[obs] * w) / max(w.sum(), 1e-12))
    return Estimate(sh, sh[:, None] * tint[None, :], int(obs.size), clipped, m)


def estimate_lighting(prior: LightPrior, photo: np.ndarray, *, fov_y_deg: float, pitch_deg: float,
                      roll_deg: float = 0.0, clip_level: float | None = None,
                      max_side: int = 256, azimuth_deg: float | None = None) -> Estimate:
    """SH lighting of a photo (module docstring): :func:`bin_photo`, then :func:`estimate_from_cells`.

    Parameters
    ----------
    prior : LightPrior
    photo : (H, W, 3) float array
        Linear light, row 0 at the top (as :func:`renderer.image_io.read_image` gives).
    fov_y_deg, pitch_deg, roll_deg : float
        The photo's camera (SPEC §1), degrees.
    clip_level : float or None
        Linear value at which the photo clips; default: renderer.sky_grid.CLIP_LEVEL (0.995) for a photo
        whose maximum is at most 1 (an 8-bit photo), none for an HDR one.
    max_side : int
        The photo is area-averaged to at most this many pixels on its long side first.
    azimuth_deg : float or None
        The light's azimuth when it is given (an aligned prior; :func:`estimate_from_cells`).

    Returns
    -------
    Estimate
        ``sh`` is in the photo's world frame (Z up, +Y away from the camera)
        and units; ``sh_rgb`` scales it by the mean colour of what the photo
        shows, normalised to luminance 1 (a grey-world guess of the light's
        colour).
    """
    seen = bin_photo(prior.grid, photo, fov_y_deg=fov_y_deg, pitch_deg=pitch_deg, roll_deg=roll_deg,
                     clip_level=clip_level, max_side=max_side)
    return estimate_from_cells(prior, seen, azimuth_deg)


def bin_photo(grid: SkyGrid, photo: np.ndarray, *, fov_y_deg: float, pitch_deg: float, roll_deg: float = 0.0,
              clip_level: float | None = None, max_side: int = 256) -> PhotoCells:
    """The photo's mean radiance, coverage and clipped share on ``grid``'s cells (the slow part of an
    estimate; the conditional after it takes about a millisecond).  Arguments as
    :func:`estimate_lighting`'s; returns :class:`renderer.sky_grid.PhotoCells`."""
    import cv2
    img = np.asarray(photo, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] < 3:
        raise InputError(f"lighting estimate: expected an (H, W, 3) photo, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise InputError("lighting estimate: the photo holds non-finite values")
    if clip_level is None and float(img.max()) <= 1.0 + 1e-6:
        clip_level = CLIP_LEVEL
    h, w = img.shape[:2]
    # The clip mask rides along as a fourth channel: one resize and one binning
    # give the radiance and the clipped share of every cell.
    clip = (img[..., :3] >= clip_level).any(axis=2) if clip_level is not None else np.zeros((h, w), bool)
    both = np.concatenate([img[..., :3], clip[..., None].astype(np.float32)], axis=2)
    f = min(1.0, max_side / max(h, w))
    if f < 1.0:
        size = (max(1, round(w * f)), max(1, round(h * f)))
        both = cv2.resize(both, size, interpolation=cv2.INTER_AREA)
    seen = photo_cells(both, grid, fov_y_deg=fov_y_deg, pitch_deg=pitch_deg, roll_deg=roll_deg,
                       clip_level=None)
    return PhotoCells(seen.radiance[:, :3], seen.coverage, np.clip(seen.radiance[:, 3], 0.0, 1.0))


def samples_from_files(entries: Iterable[tuple[str, str]], grid: SkyGrid, weights: dict | None = None,
                       progress: bool = False) -> list[PanoramaSample]:
    """Read and reduce panoramas: ``entries`` of (name, path); returns PanoramaSample list."""
    from renderer.image_io import read_image
    entries = list(entries)
    it = entries
    if progress:
        from tqdm import tqdm
        it = tqdm(entries, desc="panoramas", unit="pano", leave=False)
    out = []
    for name, path in it:
        pano = read_image(path, max_pixels=64_000_000).rgb
        out.append(panorama_sample(name, pano, grid, (weights or {}).get(name, 1.0)))
    return out

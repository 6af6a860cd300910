"""Perspective crops of real panoramas as light-net samples.

The training scenes are synthetic tabletops; a photo is not.  A crop of a
real equirectangular panorama is a real photo whose lighting is known
exactly (the panorama's windowed SH rotated into the crop's world frame,
:func:`renderer.panorama.crop_lighting`), so crops of the dataset's
*training* panoramas can join the light stage's batches
(``neucomp train --stage light --real-crops N``), while the held-out
panoramas stay for the real-photo check of :mod:`nets.evaluate`.

A horizontally mirrored crop is the photo of the mirrored world (X → −X in
the photo's frame, SPEC §1), whose lighting has the coefficients odd in x
negated (:data:`MIRROR_X_SIGNS`); crops are drawn mirrored half the time.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from renderer.errors import InputError

from .inference import resize
from .layout import LIGHT_SIZE

#: Signs of the 9 SH coefficients (i = l(l+1)+m) of a lighting mirrored X → −X:
#: Y_1,1 ∝ x, Y_2,−2 ∝ xy and Y_2,1 ∝ xz change sign.
MIRROR_X_SIGNS = np.array([1, 1, 1, -1, -1, 1, 1, -1, 1], dtype=np.float32)
#: Crop cameras of the bank: yaws per panorama, pitches and vertical fields of view (degrees).
BANK_YAWS = 48
BANK_PITCHES = (15.0, 28.44)
BANK_FOV_DEG = 47.0


def crop_view(pano: np.ndarray, *, yaw_deg: float, pitch_deg: float, fov_y_deg: float,
              size: int = LIGHT_SIZE) -> np.ndarray:
    """A square photo of ``pano`` as the light net sees it: rendered at twice
    ``size`` and area-averaged down, as a camera's pixels integrate.

    Returns (size, size, C) float32, the panorama's linear units.
    """
    from renderer.panorama import crop_perspective
    crop = crop_perspective(pano, yaw_deg=yaw_deg, pitch_deg=pitch_deg, fov_y_deg=fov_y_deg,
                            width=2 * size, height=2 * size)
    return resize(crop, size, size)


def manifest_panoramas(manifest: dict, key: str) -> list[str]:
    """Files of the real equirectangular panoramas listed under ``key`` of a
    dataset manifest (``sources``: those its scenes were lit with;
    ``holdout_sources``: those kept out of training) whose file exists.
    Cube-map sources are left out: crops need a panorama."""
    files = []
    for e in manifest.get(key) or []:
        if isinstance(e, dict) and e.get("kind") == "equirect":
            path = e.get("path")
            if isinstance(path, str) and os.path.isfile(path) and path not in files:
                files.append(path)
    return files


def training_panoramas(manifest: dict) -> list[str]:
    """:func:`manifest_panoramas` of ``sources``: the panoramas the training scenes were lit with."""
    return manifest_panoramas(manifest, "sources")


@dataclass
class RealCropBank:
    """Light-net samples cut from real panoramas.

    Attributes
    ----------
    views : (K, 3, size, size) float32, linear crops (NCHW, as ``B`` batches are).
    sh : (K, 9) float32, their true windowed lighting in the crop's world frame.
    names : list of K str, ``<panorama stem>@<yaw>/<pitch>``.
    """

    views: np.ndarray
    sh: np.ndarray
    names: list

    def __len__(self) -> int:
        return len(self.sh)

    def draw(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` samples (with replacement), each mirrored with probability ½.

        Returns views (n, 3, size, size) and sh (n, 9), float32.
        """
        pick = rng.integers(0, len(self), size=n)
        mirror = rng.random(n) < 0.5
        views, sh = self.views[pick].copy(), self.sh[pick].copy()
        views[mirror] = views[mirror][..., ::-1]
        sh[mirror] *= MIRROR_X_SIGNS
        return views, sh


def build_bank(panoramas: Sequence[str], *, yaws: int = BANK_YAWS, pitches: Sequence[float] = BANK_PITCHES,
               fov_y_deg: float = BANK_FOV_DEG, size: int = LIGHT_SIZE, progress: bool = False) -> RealCropBank:
    """Crops of every panorama at ``yaws`` evenly spaced yaws and each pitch.

    Raises
    ------
    InputError
        No panorama given, or one that cannot be read (named).
    """
    from renderer.image_io import read_image
    from renderer.panorama import crop_coefficients, panorama_coefficients
    from renderer.sh import window_lighting
    if not panoramas:
        raise InputError("--real-crops: the dataset's manifest lists no real equirectangular panorama "
                         "that exists on this machine")
    views, coeffs, names = [], [], []
    for path in panoramas:
        pano = read_image(path, max_pixels=64_000_000).rgb
        projected = panorama_coefficients(pano)      # once; each crop's lighting is a rotation of it
        for k in range(yaws):
            yaw = 360.0 * k / yaws
            c, _ = window_lighting(crop_coefficients(projected, yaw))    # = crop_lighting(pano, yaw)
            for pitch in pitches:
                views.append(np.moveaxis(crop_view(pano, yaw_deg=yaw, pitch_deg=pitch, fov_y_deg=fov_y_deg,
                                                   size=size), -1, 0))
                coeffs.append(c)
                names.append(f"{os.path.splitext(os.path.basename(path))[0]}@{yaw:g}/{pitch:g}")
        if progress:
            print(f"real crops: {len(names)} from {os.path.basename(path)}", flush=True)
    return RealCropBank(np.ascontiguousarray(views, dtype=np.float32), np.asarray(coeffs, dtype=np.float32), names)

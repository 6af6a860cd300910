"""A coarse equirectangular grid of directions: what a photo shows of its sphere.

The lighting estimate (:mod:`nets.light_prior`) reasons about the radiance
of the whole sphere around the camera on a coarse grid of cells in the
photo's world frame (SPEC §1: Z up, the camera looks along +Y).  The grid
uses the panorama convention of :mod:`renderer.sh` (row 0 at the zenith,
the centre column along +X, azimuth growing to the left), so a panorama
turned about +Z by a whole number of cells is a roll of its columns.

Two maps fill the grid:

- :func:`panorama_cells`: the solid-angle weighted mean radiance of an
  equirect panorama over each cell (it keeps every cell's energy, a sun
  included);
- :func:`photo_cells`: the mean radiance a pinhole photo shows of each cell,
  with the share of the cell it covers and the share of its pixels that are
  clipped (a lower bound, not a value).

:func:`cell_basis` integrates the SH basis over each cell, so
``cell_basis(grid).T @ cells.ravel()`` is the SH projection of the cells.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .panorama import camera_rays, camera_rotation
from .sh import SH_COUNT, equirect_directions, equirect_solid_angles, sh_basis

__all__ = ["SkyGrid", "panorama_cells", "photo_cells", "cell_basis", "PhotoCells"]

#: Linear value at or above which an 8-bit photo's channel counts as clipped.
CLIP_LEVEL = 0.995


@dataclass(frozen=True)
class SkyGrid:
    """A ``rows × cols`` equirect grid of cells (cols = 2·rows usually)."""

    rows: int = 16
    cols: int = 32

    def __post_init__(self):
        if self.rows < 2 or self.cols < 2:
            raise InputError(f"sky grid: needs at least 2×2 cells, got {self.rows}×{self.cols}")

    @property
    def size(self) -> int:
        """Number of cells, ``rows·cols``."""
        return self.rows * self.cols

    def directions(self) -> np.ndarray:
        """(rows, cols, 3) float64 unit directions of the cell centres."""
        return equirect_directions(self.rows, self.cols)

    def solid_angles(self) -> np.ndarray:
        """(rows, cols) float64 solid angles of the cells (steradians, sum 4π)."""
        return equirect_solid_angles(self.rows, self.cols)

    def cell_of(self, dirs: np.ndarray) -> np.ndarray:
        """Flat cell index (row·cols + col) of unit directions (..., 3): int64 (...)."""
        d = np.asarray(dirs, dtype=np.float64)
        phi = np.arctan2(d[..., 1], d[..., 0])
        elev = np.arcsin(np.clip(d[..., 2], -1.0, 1.0))
        col = np.floor(np.mod(0.5 - phi / (2.0 * np.pi), 1.0) * self.cols).astype(np.int64) % self.cols
        row = np.clip(np.floor((0.5 - elev / np.pi) * self.rows).astype(np.int64), 0, self.rows - 1)
        return row * self.cols + col


def cell_basis(grid: SkyGrid, supersample: int = 8) -> np.ndarray:
    """∫ Y_i dω over each cell, by a ``supersample²`` midpoint rule per cell.

    Returns
    -------
    (rows·cols, 9) float64: ``B.T @ x`` projects cell radiances ``x``
    (rows·cols,) onto the SH basis (the coefficients ``c`` of SPEC §1).
    """
    h, w = grid.rows * supersample, grid.cols * supersample
    y = sh_basis(equirect_directions(h, w).reshape(-1, 3)) * equirect_solid_angles(h, w).reshape(-1, 1)
    y = y.reshape(grid.rows, supersample, grid.cols, supersample, SH_COUNT)
    return y.sum(axis=(1, 3)).reshape(grid.size, SH_COUNT)


def panorama_cells(pano: np.ndarray, grid: SkyGrid) -> np.ndarray:
    """Mean radiance of an equirect panorama over each grid cell.

    Parameters
    ----------
    pano : (H, W) or (H, W, C) float array
        Equirect panorama (the module's convention), linear light.  H and W
        must be multiples of the grid's rows and cols.
    grid : SkyGrid

    Returns
    -------
    (rows, cols) or (rows, cols, C) float64: each cell's solid-angle
    weighted mean, in the panorama's units.
    """
    p = np.asarray(pano, dtype=np.float64)
    h, w = p.shape[:2]
    if h % grid.rows or w % grid.cols:
        raise InputError(f"panorama of {w}×{h} does not divide into a {grid.cols}×{grid.rows} grid")
    flat = p.ndim == 2
    p = p[..., None] if flat else p
    sa = equirect_solid_angles(h, w)[..., None]
    sh, sw = h // grid.rows, w // grid.cols
    num = (p * sa).reshape(grid.rows, sh, grid.cols, sw, -1).sum(axis=(1, 3))
    den = sa.reshape(grid.rows, sh, grid.cols, sw, 1).sum(axis=(1, 3))
    out = num / den
    return out[..., 0] if flat else out


@dataclass(frozen=True)
class PhotoCells:
    """What a photo shows of each cell of a :class:`SkyGrid` (flat arrays of rows·cols).

    Attributes
    ----------
    radiance : (N, C) float64
        Mean linear radiance of the photo's pixels in the cell, weighted by
        their solid angles (0 where the cell is not seen).
    coverage : (N,) float64
        Share of the cell's solid angle that the photo covers, in [0, 1].
    clipped : (N,) float64
        Share (by solid angle) of the cell's photo pixels with a clipped channel.
    """

    radiance: np.ndarray
    coverage: np.ndarray
    clipped: np.ndarray


def photo_cells(photo: np.ndarray, grid: SkyGrid, *, fov_y_deg: float, pitch_deg: float,
                roll_deg: float = 0.0, clip_level: float | None = CLIP_LEVEL) -> PhotoCells:
    """Bin a photo's pixels into the grid cells of the photo's world frame.

    Parameters
    ----------
    photo : (H, W, C) float array
        The photo, linear light, row 0 at the top.
    grid : SkyGrid
    fov_y_deg, pitch_deg, roll_deg : float
        The photo's camera (SPEC §1): vertical field of view, pitch below the
        horizontal and roll, degrees.  The camera looks along world +Y.
    clip_level : float or None
        Linear value at or above which a channel is clipped (None: nothing is).

    Returns
    -------
    PhotoCells
    """
    img = np.asarray(photo, dtype=np.float64)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"photo: expected an (H, W, C) image, got shape {np.shape(photo)}")
    h, w = img.shape[:2]
    rot = camera_rotation(yaw_deg=90.0, pitch_deg=pitch_deg, roll_deg=roll_deg)
    rays = camera_rays(fov_y_deg=fov_y_deg, width=w, height=h, rotation=rot)
    focal = 0.5 * h / np.tan(0.5 * np.radians(fov_y_deg))
    # Solid angle of a pixel: cos³ of its angle off the axis over focal².
    cos_axis = np.abs(rays @ rot[:, 2])
    pix_sa = (cos_axis ** 3 / focal ** 2).ravel()
    cells = grid.cell_of(rays).ravel()
    n = grid.size
    area = np.bincount(cells, weights=pix_sa, minlength=n)
    flat = img.reshape(-1, img.shape[2])
    rad = np.stack([np.bincount(cells, weights=pix_sa * flat[:, k], minlength=n)
                    for k in range(flat.shape[1])], axis=1)
    rad = np.divide(rad, area[:, None], out=np.zeros_like(rad), where=area[:, None] > 0)
    clip = np.zeros(n)
    if clip_level is not None:
        hit = (flat >= clip_level).any(axis=1)
        clip = np.divide(np.bincount(cells, weights=pix_sa * hit, minlength=n), area,
                         out=np.zeros(n), where=area > 0)
    coverage = np.clip(area / grid.solid_angles().ravel(), 0.0, 1.0)
    return PhotoCells(radiance=rad, coverage=coverage, clipped=clip)

"""Procedural solid wood with exaggerated distortion and saturated colours.

After the "Procedural solid wood" Shadertoy shader the paper cites (3.5):
growth rings around an axis through the object, pushed about by fractal
value noise, with a fine grain, two colours blended across each ring.  As
the paper does, the distortion is exaggerated and the two colours are
random, saturated ones rather than wood browns.

The texture is solid (a function of the 3-D point).  It is evaluated with
3-D value noise on a voxel grid spanning the object (or floor patch) once
per scene and looked up with trilinear interpolation at every hit point:
evaluating the fractal noise itself at the millions of hit points of a
scene would cost more than the ray casting.  The grid (default 32³ over the
object's bounding box) is finer than the rings it has to hold.

Coordinates are "texture units": the object's bounding box scaled to its
largest extent 1 and centred at 0.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: Voxels along each axis of an object's texture grid.
GRID_SIZE = 32
#: Lattice cells of the value-noise table along each axis (periodic).
NOISE_LATTICE = 16


@dataclass(frozen=True)
class WoodParams:
    """Random parameters of one wood texture (all plain floats, JSON-friendly).

    Attributes
    ----------
    colour_a, colour_b : tuple of 3 floats
        Linear RGB albedos of the two ring colours.
    axis : tuple of 3 floats
        Unit ring axis (texture frame).
    centre : tuple of 3 floats
        A point on the ring axis, texture units.
    ring_frequency : float
        Rings per texture unit of radius.
    distortion : float
        Amplitude of the noise displacement, texture units (exaggerated: up to 0.6).
    distortion_frequency : float
        Frequency of that noise (cycles per texture unit).
    grain : float
        Amplitude of the fine grain darkening, 0..1.
    sharpness : float
        Width of the ring transition, 0..0.5 of a ring.
    noise_seed : int
        Seed of the value-noise lattice.
    """

    colour_a: tuple
    colour_b: tuple
    axis: tuple
    centre: tuple
    ring_frequency: float
    distortion: float
    distortion_frequency: float
    grain: float
    sharpness: float
    noise_seed: int

    def as_dict(self) -> dict:
        """JSON-ready dict of the parameters."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def saturated_colour(rng: np.random.Generator, value_range=(0.25, 0.9)) -> tuple:
    """A random saturated linear RGB albedo: hue U(0,1), saturation U(0.6,1), value in ``value_range``."""
    h, s, v = rng.random(), rng.uniform(0.6, 1.0), rng.uniform(*value_range)
    srgb = np.array(colorsys.hsv_to_rgb(h, s, v))
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return tuple(float(x) for x in lin)


def random_wood(rng: np.random.Generator, value_range=(0.25, 0.9)) -> WoodParams:
    """Draw one wood texture's parameters from ``rng``."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return WoodParams(
        colour_a=saturated_colour(rng, value_range),
        colour_b=saturated_colour(rng, value_range),
        axis=tuple(float(x) for x in axis),
        centre=tuple(float(x) for x in rng.uniform(-0.6, 0.6, size=3)),
        ring_frequency=float(rng.uniform(3.0, 12.0)),
        distortion=float(rng.uniform(0.1, 0.6)),
        distortion_frequency=float(rng.uniform(1.0, 4.0)),
        grain=float(rng.uniform(0.0, 0.4)),
        sharpness=float(rng.uniform(0.05, 0.4)),
        noise_seed=int(rng.integers(0, 2**31 - 1)),
    )


def _lattice(seed: int, channels: int) -> np.ndarray:
    return np.random.default_rng(seed).random((NOISE_LATTICE,) * 3 + (channels,)).astype(np.float32)


def value_noise(points: np.ndarray, lattice: np.ndarray) -> np.ndarray:
    """Smooth (C1) periodic 3-D value noise in [0, 1].

    Parameters
    ----------
    points : (M, 3) float, lattice units (period :data:`NOISE_LATTICE`).
    lattice : (L, L, L, C) float32 random values at the lattice points.

    Returns
    -------
    (M, C) float32: trilinear interpolation of the lattice with smoothstep weights.
    """
    n = lattice.shape[0]
    flat = lattice.reshape(n * n * n, -1)
    p = np.asarray(points, dtype=np.float32)
    fl = np.floor(p)
    f = p - fl
    w1 = f * f * (3.0 - 2.0 * f)
    w0 = 1.0 - w1
    i0 = fl.astype(np.int64) % n
    i1 = (i0 + 1) % n
    xs = (i0[:, 0] * (n * n), i1[:, 0] * (n * n))
    ys = (i0[:, 1] * n, i1[:, 1] * n)
    zs = (i0[:, 2], i1[:, 2])
    ws = ((w0[:, 0], w1[:, 0]), (w0[:, 1], w1[:, 1]), (w0[:, 2], w1[:, 2]))
    out = np.zeros((len(p), flat.shape[1]), dtype=np.float32)
    for dx in (0, 1):
        for dy in (0, 1):
            xy = xs[dx] + ys[dy]
            wxy = ws[0][dx] * ws[1][dy]
            for dz in (0, 1):
                out += (wxy * ws[2][dz])[:, None] * np.take(flat, xy + zs[dz], axis=0)
    return out


def _fbm(points: np.ndarray, lattice: np.ndarray, octaves: int = 3) -> np.ndarray:
    total, amp, freq, norm = 0.0, 1.0, 1.0, 0.0
    for k in range(octaves):
        total = total + amp * (value_noise(points * freq + 5.3 * k, lattice) - 0.5)
        norm += amp
        amp *= 0.5
        freq *= 2.0
    return total / norm


def wood_albedo(points: np.ndarray, params: WoodParams) -> np.ndarray:
    """Evaluate the wood texture at points (texture units).

    Parameters
    ----------
    points : (M, 3) float, texture units.
    params : WoodParams

    Returns
    -------
    (M, 3) float32 linear RGB albedo in [0, 1).
    """
    p = np.asarray(points, dtype=np.float32)
    lat_d = _lattice(params.noise_seed, 3)
    lat_g = _lattice(params.noise_seed + 1, 1)
    q = p + params.distortion * 2.0 * _fbm(p * params.distortion_frequency, lat_d)
    q = q - np.asarray(params.centre, dtype=np.float32)
    axis = np.asarray(params.axis, dtype=np.float32)
    along = q @ axis
    radius = np.linalg.norm(q - along[:, None] * axis, axis=1)
    ring = radius * params.ring_frequency + 0.35 * (value_noise(q * 4.0, lat_g)[:, 0] - 0.5)
    x = ring - np.floor(ring)
    s = max(params.sharpness, 1e-3)
    t = np.clip(x / s, 0.0, 1.0) * np.clip((1.0 - x) / s, 0.0, 1.0)
    t = t * t * (3.0 - 2.0 * t)
    ca = np.asarray(params.colour_a, dtype=np.float32)
    cb = np.asarray(params.colour_b, dtype=np.float32)
    colour = ca[None, :] * (1.0 - t[:, None]) + cb[None, :] * t[:, None]
    grain = 1.0 - params.grain * value_noise(q * np.float32(10.0), lat_g)[:, 0]
    return np.clip(colour * grain[:, None], 0.0, 0.95).astype(np.float32)


@dataclass
class TextureGrid:
    """A texture sampled on a regular grid for trilinear lookup.

    Attributes
    ----------
    values : (G0, G1, G2, 3) float32 albedo at the grid points (G2 = 1 for a 2-D texture).
    lower : (3,) float32, coordinate of grid point (0, 0, 0), mm (world frame for
        objects, patch-local for patches).
    step : (3,) float32, spacing of the grid, mm.

    :meth:`lookup` is the numpy form; the path tracer reads ``values``
    through :mod:`datagen.surface_kernels`, which the tests compare with it.
    """

    values: np.ndarray
    lower: np.ndarray
    step: np.ndarray

    @cached_property
    def _cells(self) -> np.ndarray:
        """Per cell, the 8 (3-D) or 4 (2-D) corner values side by side: a lookup is one gather of rows."""
        v = np.asarray(self.values, dtype=np.float32)
        g0, g1, g2 = v.shape[:3]
        c0, c1, c2 = self._cell_shape
        corners = []
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in ((0, 1) if g2 > 1 else (0,)):
                    corners.append(v[min(dx, g0 - 1):min(dx, g0 - 1) + c0,
                                     min(dy, g1 - 1):min(dy, g1 - 1) + c1,
                                     min(dz, g2 - 1):min(dz, g2 - 1) + c2])
        return np.ascontiguousarray(np.stack(corners, axis=3)).reshape(c0 * c1 * c2, len(corners) * 3)

    @property
    def _cell_shape(self) -> np.ndarray:
        return np.array([max(n - 1, 1) for n in np.shape(self.values)[:3]])

    @property
    def _three_d(self) -> bool:
        return np.shape(self.values)[2] > 1

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Trilinearly interpolated albedo at points (M, 3) in the grid's frame (mm): (M, 3) float32.

        Points outside the grid take the value of the nearest face (clamped).
        """
        g = (np.asarray(points, dtype=np.float32) - self.lower) / self.step
        cs = self._cell_shape
        i = np.floor(g)
        i = np.clip(i, 0, cs - 1)
        f = np.clip(g - i, 0.0, 1.0).astype(np.float32)
        ii = i.astype(np.int64)
        cell = (ii[:, 0] * cs[1] + ii[:, 1]) * cs[2] + ii[:, 2]
        vals = np.take(self._cells, cell, axis=0)
        gx, gy, gz = (1.0 - f[:, 0], f[:, 0]), (1.0 - f[:, 1], f[:, 1]), (1.0 - f[:, 2], f[:, 2])
        nz = 2 if self._three_d else 1
        w = np.empty((len(g), 4 * nz), dtype=np.float32)
        k = 0
        for dx in (0, 1):
            for dy in (0, 1):
                wxy = gx[dx] * gy[dy]
                for dz in range(nz):
                    w[:, k] = wxy * gz[dz] if nz == 2 else wxy
                    k += 1
        return np.matmul(w[:, None, :], vals.reshape(len(g), 4 * nz, 3))[:, 0]


def bake_object_texture(params: WoodParams, lower: np.ndarray, upper: np.ndarray,
                        size: int = GRID_SIZE) -> TextureGrid:
    """Sample the wood texture on a size³ grid over the box [lower, upper] (mm, any frame).

    The box is mapped to texture units by centring it and dividing by its
    largest extent, so the pattern scales with the object.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    extent = max(float(np.max(upper - lower)), 1e-6)
    pad = 0.02 * extent
    lo, hi = lower - pad, upper + pad
    axes = [np.linspace(lo[k], hi[k], size) for k in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    tex = (pts - 0.5 * (lower + upper)) / extent
    values = wood_albedo(tex, params).reshape(size, size, size, 3)
    return TextureGrid(values, lo.astype(np.float32), ((hi - lo) / (size - 1)).astype(np.float32))


def bake_patch_texture(params: WoodParams, half_size: np.ndarray, size: int = 64) -> TextureGrid:
    """Sample the wood texture on a size² grid over a floor patch's local rectangle.

    Parameters
    ----------
    params : WoodParams
    half_size : (2,) float, half width and half depth of the patch, mm.

    Returns
    -------
    TextureGrid over patch-local (u, v, 0) coordinates in mm (third axis of size 1).
    """
    hs = np.asarray(half_size, dtype=np.float64)
    extent = 2.0 * float(hs.max())
    axes = [np.linspace(-hs[k], hs[k], size) for k in range(2)]
    uu, vv = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([uu, vv, np.zeros_like(uu)], axis=-1).reshape(-1, 3)
    values = wood_albedo(pts / extent, params).reshape(size, size, 1, 3)
    lower = np.array([-hs[0], -hs[1], 0.0], dtype=np.float32)
    step = np.array([2 * hs[0] / (size - 1), 2 * hs[1] / (size - 1), 1.0], dtype=np.float32)
    return TextureGrid(values, lower, step)

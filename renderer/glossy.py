"""The glossy reference floor's reflection layers (paper 3.3, after Eq. 12).

The paper projects the mirror image onto a camera-facing billboard standing
on the floor and samples the billboard's GGX reflection in a shader.  This
module does the same thing as an image-space gather: the glossy layers are
the (unoccluded) mirror layers blurred per pixel, by the image-space
footprint of the GGX lobe on that billboard.

Glossy reference material (SPEC section 3): GGX with the fixed roughness
:data:`GLOSSY_ALPHA` (the GGX ``α``, the square of the perceptual roughness
of Disney/Unreal materials: 0.25 is roughness 0.5; the dataset generator
uses the same constant) and albedo 0.5: the blur kernels
are normalised, so the glossy layers carry the energy of the mirror layers,
which already include the 0.5.

Footprint of the lobe, per floor pixel x (camera ray ``d``, view angle
``θ_o`` from the floor normal, reflected ray ``ω_r``):

1. Half-vector slopes ``s`` (microfacet normal ``(−s_x, −s_y, 1)``) follow
   the GGX slope distribution ``P(s) = 1 / (π α² (1 + |s|²/α²)²)``.  It is
   replaced by the two-Gaussian mixture :data:`GGX_GAUSSIAN_MIXTURE`
   (weights and standard deviations in units of α), the minimax fit of the
   radial CDF ``|s|² / (α² + |s|²)`` on ``|s| <= 10α`` (largest CDF error
   0.020; one Gaussian cannot do better than 0.10).
2. To first order a slope ``s`` turns the reflected ray by ``2 s_par``
   within the plane of incidence and by ``2 cos θ_o s_perp`` across it, so
   the lobe is narrower across than along (the familiar vertical streaks
   of glossy floors seen at grazing angles).
3. ``t`` is the distance along ``ω_r`` from x to the billboard: the vertical
   plane through the centre of the object's placed bounding box whose normal
   is the horizontal direction towards the camera (``t = 0`` for floor points
   behind the billboard).  A turn δ of the reflected ray moves its hit on the
   billboard by ``t δ``; the camera sees that point in the mirror world at
   distance ``D = |camera − x| + t`` along the (straight) unfolded ray, i.e.
   at ``f t δ / D`` pixels.
4. Hence per mixture component j the blur's standard deviations in pixels are
   ``σ_x = f_x · 2 cos θ_o · t / D · α s_j`` (across) and
   ``σ_y = f_y · 2 · t / D · α s_j`` (along).

Limits, by design cheap: first order in the slope (wide lobes are
straightened); the plane of incidence is taken as the image's vertical
(good for small camera roll, the streak does not follow a strong roll);
the asymmetry of the lobe (the ``(ω_o·h)/cos θ_o`` Jacobian, masking and
the cut at the horizon) and Fresnel are ignored; the billboard is one plane
for the whole object; the blur is separable (horizontal then vertical) and
spatially varying, so where σ changes quickly the kernel is only roughly
Gaussian.

Blur implementation: per image axis, a 1-D pyramid ([1 2 1]/4 then pair
averaging, i.e. a [1 3 3 1]/8 filter and decimation by 2, the length padded
to a multiple of 2^K), each level upsampled back bilinearly; level k is a
blur of variance :data:`LEVEL_VARIANCES` ``[k]`` (px², σ up to 41 px).
Each pixel mixes the two levels bracketing its σ², with weights that give
exactly its variance.  Each mixture component is evaluated only in the
bounding box of the pixels whose 3 σ reach meets the mirror image's
rectangle; the wide
component on a grid of half the resolution (its σ² reduced by what the
2 x 2 averaging and the bilinear upsampling add; its centroid then moves
by up to 0.5 px with the sub-pixel phase).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .numba_cache import compiled_at_first_call

#: GGX α of the glossy reference floor (dimensionless; 0 = mirror).
GLOSSY_ALPHA = 0.25
#: (weight, standard deviation / α) of the Gaussians replacing the GGX slope
#: distribution (see the module notes); the weights sum to 1.
GGX_GAUSSIAN_MIXTURE = ((0.706, 0.666), (0.294, 2.216))
#: Number of pyramid levels above the image: σ up to 41 px.
PYRAMID_LEVELS = 6
#: Blur variance of pyramid level k in pixels², k = 0..PYRAMID_LEVELS:
#: decimation adds 0.75 · 4^j per level j < k, bilinear upsampling from
#: spacing 2^k adds 4^k / 6 + 1/12 (the mean of φ(1 − φ) 4^k over the 2^k
#: sub-sample phases φ = (2i + 1) / 2^(k+1)).
LEVEL_VARIANCES = np.array([0.0] + [(4.0 ** k - 1.0) / 4.0 + 4.0 ** k / 6.0 + 1.0 / 12.0
                                    for k in range(1, PYRAMID_LEVELS + 1)])
_LEVEL_VARIANCES32 = LEVEL_VARIANCES.astype(np.float32)
#: Mixture components this wide (σ / α) are blurred on a grid of half the
#: resolution: only the wide one, whose σ exceeds a few pixels except right
#: at the contact with the floor.
HALF_RESOLUTION_WIDTH = 1.5
#: Variance (px²) that halving by 2 x 2 area averaging and bilinear
#: upsampling add per axis: 1/12 · 2² and the mean of φ(1 − φ) 2² over the
#: phases 1/4 and 3/4; subtracted from the σ² blurred at half resolution.
HALF_RESOLUTION_VARIANCE = 4.0 / 12.0 + 0.75
_TAP = np.array([[0.25, 0.5, 0.25]], np.float32)
_ONE = np.ones((1, 1), np.float32)


def _as_hwc(a: np.ndarray, shape) -> np.ndarray:
    return np.asarray(a, np.float32).reshape(shape)


def _halve(a: np.ndarray, axis: int) -> np.ndarray:
    """[1 2 1]/4 blur along ``axis`` (1 = columns, 0 = rows), then pair averages."""
    shape = a.shape
    if axis == 1:
        b = cv2.sepFilter2D(a, -1, _TAP, _ONE, borderType=cv2.BORDER_REPLICATE)
        b = _as_hwc(b, shape)
        return 0.5 * (b[:, 0::2] + b[:, 1::2])
    b = cv2.sepFilter2D(a, -1, _ONE, _TAP.T, borderType=cv2.BORDER_REPLICATE)
    b = _as_hwc(b, shape)
    return 0.5 * (b[0::2] + b[1::2])


def axis_levels(image: np.ndarray, axis: int, top: int, out: np.ndarray | None = None) -> list[np.ndarray]:
    """Pyramid levels 0..``top`` of ``image`` along one axis, at full size.

    Parameters
    ----------
    image : (H, W, C) float32
    axis : int
        1 blurs along rows (horizontally), 0 along columns (vertically).
    top : int
        Highest level, 0..:data:`PYRAMID_LEVELS`.
    out : (top + 1, H, W, C) float32, optional
        Written with the levels (and the returned list holds its slices).

    Returns
    -------
    list of (H, W, C) float32: level k blurred with variance
    :data:`LEVEL_VARIANCES` ``[k]`` px² along ``axis``.
    """
    img = np.ascontiguousarray(image, np.float32)
    h, w, c = img.shape
    if out is None:
        out = np.empty((top + 1, h, w, c), np.float32)
    out[0] = img
    levels = [out[0]]
    if top <= 0:
        return levels
    n = img.shape[axis]
    step = 1 << top
    padded_n = -(-n // step) * step
    cur = img
    if padded_n != n:
        extra = padded_n - n
        cur = cv2.copyMakeBorder(img, 0, extra if axis == 0 else 0, 0, extra if axis == 1 else 0,
                                 cv2.BORDER_REPLICATE).reshape((padded_n, w, c) if axis == 0 else (h, padded_n, c))
    full = (padded_n, w) if axis == 0 else (h, padded_n)
    for k in range(1, top + 1):
        cur = np.ascontiguousarray(_halve(cur, axis))
        up = cv2.resize(cur, (full[1], full[0]), interpolation=cv2.INTER_LINEAR)
        up = _as_hwc(up, full + (c,))
        out[k] = up[:n] if axis == 0 else up[:, :n]
        levels.append(out[k])
    return levels


def variable_blur_axis(image: np.ndarray, sigma: np.ndarray, axis: int) -> np.ndarray:
    """Spatially varying Gaussian-like blur along one image axis.

    Parameters
    ----------
    image : (H, W, C) float32
    sigma : (H, W) float
        Standard deviation in pixels wanted at each output pixel (clamped to
        [0, sqrt(LEVEL_VARIANCES[-1])]).
    axis : int
        1 horizontal, 0 vertical.

    Returns
    -------
    (H, W, C) float32: each pixel is the mix of the two pyramid levels that
    bracket its σ², weighted so the kernel's variance is σ²: the levels of
    :func:`axis_levels` (the pyramid as deep as the largest σ needs), but built
    one line at a time in one compiled pass (:func:`_variable_blur_lines`,
    numba, without the GIL), and each pixel's two levels sampled at that pixel
    only instead of enlarged whole.  The per-pixel arithmetic is that of
    :func:`axis_levels`' OpenCV calls (its [1 2 1]/4 filter, its bilinear
    enlargement) to float rounding.
    """
    img = np.ascontiguousarray(image, np.float32)
    var = np.clip(np.asarray(sigma, np.float32) ** 2, 0.0, _LEVEL_VARIANCES32[-1])
    if not np.any(var > 0):
        return img.copy()
    out = np.empty_like(img)
    _variable_blur_lines(img, np.ascontiguousarray(var, np.float32), int(axis), _LEVEL_VARIANCES32, out)
    return out


@compiled_at_first_call
def _variable_blur_lines(img, var, axis, lv, out):  # pragma: no cover - compiled
    """:func:`variable_blur_axis` of ``img`` (H, W, C) float32 with variances ``var`` (H, W)
    float32 (clipped to ``lv[-1]``) into ``out``; ``lv`` the level variances (float32)."""
    h, w, c = img.shape
    top_levels = lv.shape[0] - 1
    # the level below each σ² (how many level variances above 0 it reaches), and the deepest needed
    below = np.zeros((h, w), np.int64)
    deepest = 0
    for y in range(h):
        for x in range(w):
            k = 0
            for j in range(1, top_levels):
                if var[y, x] >= lv[j]:
                    k += 1
            below[y, x] = k
            if k > deepest:
                deepest = k
    top = deepest + 1
    n = h if axis == 0 else w
    lines = w if axis == 0 else h
    step = 1 << top
    padded = -(-n // step) * step
    sizes = np.empty(top + 1, np.int64)
    offsets = np.empty(top + 1, np.int64)
    total = 0
    for j in range(top + 1):
        sizes[j] = padded >> j
        offsets[j] = total
        total += sizes[j]
    pyr = np.empty((total, c), np.float32)      # level j of the line: pyr[offsets[j]:offsets[j] + sizes[j]]
    quarter, half = np.float32(0.25), np.float32(0.5)
    one = np.float32(1.0)
    for li in range(lines):
        for i in range(padded):                 # the line, its end repeated to the padded length
            src = i if i < n else n - 1
            for ch in range(c):
                pyr[i, ch] = img[src, li, ch] if axis == 0 else img[li, src, ch]
        for j in range(1, top + 1):             # [1 2 1]/4 with the ends repeated, then pair means
            m, a, b = sizes[j - 1], offsets[j - 1], offsets[j]
            for i in range(sizes[j]):
                i0 = 2 * i
                im = i0 - 1 if i0 > 0 else 0
                ip = i0 + 2 if i0 + 2 < m else m - 1
                for ch in range(c):
                    s0, s1, s2, s3 = pyr[a + im, ch], pyr[a + i0, ch], pyr[a + i0 + 1, ch], pyr[a + ip, ch]
                    f0 = s0 * quarter + s1 * half + s2 * quarter
                    f1 = s1 * quarter + s2 * half + s3 * quarter
                    pyr[b + i, ch] = half * (f0 + f1)
        for i in range(n):
            y, x = (i, li) if axis == 0 else (li, i)
            k = below[y, x]
            f = (var[y, x] - lv[k]) / (lv[k + 1] - lv[k])
            for ch in range(c):
                lo = np.float32(0.0)
                hi = np.float32(0.0)
                for level in range(k, k + 2):
                    if level == 0:
                        value = pyr[i, ch]
                    else:           # level ``level`` enlarged bilinearly to the padded length, at i
                        m = sizes[level]
                        pos = (i + 0.5) / (1 << level) - 0.5
                        s = int(np.floor(pos))
                        t = np.float32(pos - s)
                        if s < 0:
                            s, t = 0, np.float32(0.0)
                        s1 = s + 1 if s + 1 < m else m - 1
                        base = offsets[level]
                        value = pyr[base + s, ch] * (one - t) + pyr[base + s1, ch] * t
                    if level == k:
                        lo = value
                    else:
                        hi = value
                out[y, x, ch] = lo + f * (hi - lo)


@dataclass(frozen=True, eq=False)
class LobeGeometry:
    """The per-pixel parts of :func:`lobe_scales` that depend on the camera only.

    Arrays (H, W) float64 unless noted; built once per view by
    :meth:`from_view_arrays` and reused while the object (the billboard) moves.
    """

    px: np.ndarray          #: floor point x, mm
    py: np.ndarray          #: floor point y, mm
    ray_x: np.ndarray       #: camera ray x (unit direction)
    ray_y: np.ndarray       #: camera ray y
    camera_distance: np.ndarray  #: |camera - floor point|, mm
    cos_view: np.ndarray    #: cos θ_o, clipped to [0, 1]
    on_floor: np.ndarray    #: (H, W) bool
    camera_position: np.ndarray  #: (3,) mm
    rays_mean_xy: np.ndarray     #: (2,) mean horizontal ray, for a camera right above the object
    fx: float
    fy: float

    @classmethod
    def from_view_arrays(cls, floor_points: np.ndarray, on_floor: np.ndarray, camera_position: np.ndarray,
                         rays: np.ndarray, fx: float, fy: float) -> "LobeGeometry":
        """Precompute from the arguments of :func:`lobe_scales` (all but the centre)."""
        cam = np.asarray(camera_position, np.float64)
        px, py, pz = floor_points[..., 0], floor_points[..., 1], floor_points[..., 2]
        dist = np.sqrt((px - cam[0]) ** 2 + (py - cam[1]) ** 2 + (pz - cam[2]) ** 2)
        return cls(px=np.ascontiguousarray(px), py=np.ascontiguousarray(py),
                   ray_x=np.ascontiguousarray(rays[..., 0]), ray_y=np.ascontiguousarray(rays[..., 1]),
                   camera_distance=dist, cos_view=np.clip(-rays[..., 2], 0.0, 1.0),
                   on_floor=np.asarray(on_floor, bool), camera_position=cam,
                   rays_mean_xy=np.array([rays[..., 0].mean(), rays[..., 1].mean()]),
                   fx=float(fx), fy=float(fy))

    def scales(self, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(kx, ky)`` of :func:`lobe_scales` for the billboard through ``centre`` (3,) mm."""
        cam, c = self.camera_position, np.asarray(centre, np.float64)
        normal = np.array([cam[0] - c[0], cam[1] - c[1]])
        if np.linalg.norm(normal) < 1e-6:     # camera right above the object
            normal = -self.rays_mean_xy
        nx, ny = normal / max(np.linalg.norm(normal), 1e-12)
        # The billboard's normal is horizontal: only x and y enter, and the
        # reflected ray has the camera ray's horizontal part.
        denom = self.ray_x * nx + self.ray_y * ny
        num = (c[0] - self.px) * nx + (c[1] - self.py) * ny
        ok = self.on_floor & (denom < -1e-9)
        t = np.maximum(np.where(ok, num, 0.0) / np.where(ok, denom, -1.0), 0.0)
        ratio = t / np.maximum(self.camera_distance + t, 1e-9)
        return 2.0 * self.fx * self.cos_view * ratio, 2.0 * self.fy * ratio


def lobe_scales(floor_points: np.ndarray, on_floor: np.ndarray, camera_position: np.ndarray,
                rays: np.ndarray, centre: np.ndarray, fx: float, fy: float) -> tuple[np.ndarray, np.ndarray]:
    """Image-space size of the reflected lobe per unit half-vector slope.

    Parameters
    ----------
    floor_points : (H, W, 3) float
        World floor points seen by each pixel, mm (any value where not on floor).
    on_floor : (H, W) bool
        Pixels whose ray meets the floor.
    camera_position : (3,) float
        Camera centre, world mm.
    rays : (H, W, 3) float
        Unit camera-ray directions, world frame.
    centre : (3,) float
        Billboard centre (the object's placed bounding-box centre), world mm.
    fx, fy : float
        Focal lengths of the image in pixels.

    Returns
    -------
    kx, ky : (H, W) float64
        Pixels per unit slope across (``2 f_x cos θ_o t / D``) and along
        (``2 f_y t / D``) the plane of incidence; 0 off the floor and where
        the billboard is not in front of the reflected ray.  A caller that
        moves the billboard under a fixed camera keeps a
        :class:`LobeGeometry` and calls its :meth:`~LobeGeometry.scales`.
    """
    return LobeGeometry.from_view_arrays(floor_points, on_floor, camera_position, rays, fx, fy).scales(centre)


def _blur_component(img: np.ndarray, sx: np.ndarray, sy: np.ndarray, half: bool,
                    rows: tuple[int, int]) -> np.ndarray:
    """Separable variable blur (σ maps in px), optionally on a half-resolution grid.

    ``img`` is zero outside its rows ``rows = (r0, r1)``: the horizontal pass
    leaves zero rows zero, so it runs on those rows only (the same numbers).
    """
    h, w, c = img.shape
    if not half:
        r0, r1 = rows
        across = np.zeros_like(img)
        across[r0:r1] = variable_blur_axis(img[r0:r1], sx[r0:r1], axis=1)
        return variable_blur_axis(across, sy, axis=0)
    ph, pw = h + h % 2, w + w % 2

    def _halved(a):
        if a.shape[:2] != (ph, pw):     # the last row and column repeated (np.pad's "edge", faster)
            a = cv2.copyMakeBorder(np.ascontiguousarray(a), 0, ph - h, 0, pw - w,
                                   cv2.BORDER_REPLICATE).reshape((ph, pw) + a.shape[2:])
        return cv2.resize(np.ascontiguousarray(a, np.float32), (pw // 2, ph // 2), interpolation=cv2.INTER_AREA)

    def _half_sigma(sig):
        return np.sqrt(np.maximum(_halved(sig) ** 2 - HALF_RESOLUTION_VARIANCE, 0.0)) / 2.0

    small = _halved(img).reshape(ph // 2, pw // 2, c)
    # Half-resolution rows holding the image's rows (2 x 2 averaging pairs rows 2i, 2i + 1).
    s0, s1 = rows[0] // 2, min(-(-rows[1] // 2), ph // 2)
    across = np.zeros_like(small)
    across[s0:s1] = variable_blur_axis(small[s0:s1], _half_sigma(sx)[s0:s1], axis=1)
    small = variable_blur_axis(across, _half_sigma(sy), axis=0)
    up = cv2.resize(small, (pw, ph), interpolation=cv2.INTER_LINEAR).reshape(ph, pw, c)
    return up[:h, :w]


def glossy_blur(image: np.ndarray, kx: np.ndarray, ky: np.ndarray, rect=None,
                alpha: float = GLOSSY_ALPHA) -> np.ndarray:
    """Blur mirror layers into glossy ones (mixture of separable blurs).

    Parameters
    ----------
    image : (H, W, C) float32
        Unoccluded mirror layers (premultiplied by the mirror coverage).
    kx, ky : (H, W) float
        From :func:`lobe_scales`.
    rect : (x0, y0, x1, y1) ints, optional
        Where ``image`` is non-zero.  Each mixture component is then only
        evaluated in the bounding box of the pixels whose 3 σ reach (per
        axis, σ capped at the top pyramid level) meets ``rect``; it is 0
        beyond, where it would gather almost nothing.
    alpha : float
        GGX α.

    Returns
    -------
    (H, W, C) float32, linear in ``image``.  A component at least
    :data:`HALF_RESOLUTION_WIDTH` α wide is blurred on a 2x coarser grid, its
    σ² reduced by the variance the resampling adds (:data:`HALF_RESOLUTION_VARIANCE`):
    4x cheaper, and the same blur except where its σ is under ~1 px (right
    at the contact), where it is up to ~1 px too wide.
    """
    img = np.ascontiguousarray(image, np.float32)
    h, w = img.shape[:2]
    rect = (0, 0, w, h) if rect is None else rect
    cap = level_sigma(PYRAMID_LEVELS)
    out = np.zeros_like(img)
    x0, y0, x1, y1 = (int(v) for v in rect)
    kx64, ky64 = np.ascontiguousarray(kx, np.float64), np.ascontiguousarray(ky, np.float64)
    for weight, s in GGX_GAUSSIAN_MIXTURE:
        scale = alpha * s
        # the bounding box of the output pixels whose 3-σ reach meets the rectangle
        cx0, cy0, cx1, cy1 = _reach_box(kx64, ky64, scale, cap, x0, y0, x1, y1)
        sxc, syc = kx64[cy0:cy1, cx0:cx1] * scale, ky64[cy0:cy1, cx0:cx1] * scale
        half = s >= HALF_RESOLUTION_WIDTH
        rows_in_box = (max(y0, cy0) - cy0, min(y1, cy1) - cy0)
        out[cy0:cy1, cx0:cx1] += np.float32(weight) * _blur_component(img[cy0:cy1, cx0:cx1], sxc, syc, half,
                                                                      rows_in_box)
    return out


@compiled_at_first_call
def _reach_box(kx, ky, scale, cap, x0, y0, x1, y1):  # pragma: no cover - compiled
    """``(cx0, cy0, cx1, cy1)``: the box of the pixels whose 3-σ reach (σ = ``k · scale``, capped
    at ``cap``, per axis) meets the rectangle ``[x0, x1) × [y0, y1)``, the rectangle included."""
    h, w = kx.shape
    cx0, cy0, cx1, cy1 = x0, y0, x1, y1
    for y in range(h):
        dy = max(max(y0 - y, y - (y1 - 1)), 0)
        for x in range(w):
            dx = max(max(x0 - x, x - (x1 - 1)), 0)
            if dx <= 3.0 * min(kx[y, x] * scale, cap) and dy <= 3.0 * min(ky[y, x] * scale, cap):
                cx0, cy0 = min(cx0, x), min(cy0, y)
                cx1, cy1 = max(cx1, x + 1), max(cy1, y + 1)
    return cx0, cy0, cx1, cy1


def level_sigma(level: int) -> float:
    """Standard deviation in pixels of pyramid ``level`` (see :data:`LEVEL_VARIANCES`)."""
    return math.sqrt(LEVEL_VARIANCES[level])

"""Line segments, their vanishing points, and the camera angles they give.

Frames and units (SPEC section 1, :mod:`renderer.camera`): pixel coordinates
are continuous ``(col, row)`` with pixel centres at ``+0.5``, row 0 at the
top; the principal point is the image centre.  The camera frame is OpenGL's
(looks down -Z, +Y up).  The world is Z up; the camera looks along world +Y at
yaw 0.  ``pitch`` is the angle of the optical axis below the horizontal and
``roll`` is :class:`~renderer.camera.PhotoCamera`'s (positive turns the
horizon counter-clockwise in the image).  Angles are radians inside this
module; :mod:`renderer.camera_estimate` reports degrees.

The method: line segments from OpenCV contrib's Fast Line Detector (:func:`detect_segments`;
LSD on request); sequential RANSAC over
segment pairs finds the dominant vanishing points in the image without a
focal length (:func:`find_vanishing_points`); then, for each way of calling one
of them the vertical one and for a few starting focal lengths, a robust least
squares fit of (pitch, roll, focal length, the azimuth of each horizontal
direction) to every segment's angle to its vanishing point
(:func:`fit_camera`).  Horizontal directions 90 degrees apart are held
orthogonal (Manhattan); others keep their own azimuth (Atlanta world).  The
fit's covariance says how well the lines determine each value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: a segment belongs to a vanishing point when its angle to the line from its
#: midpoint to the point is below this (sine of 1.5 degrees)
INLIER_SIN = math.sin(math.radians(1.5))
#: a vanishing point needs this many segments ...
MIN_FAMILY_SEGMENTS = 4
#: ... and this much total segment length, as a fraction of the image diagonal
MIN_FAMILY_LENGTH = 0.4
#: the camera is taken to be roughly upright: hypotheses outside these are refused
ROLL_LIMIT = math.radians(30.0)
PITCH_RANGE = (math.radians(-40.0), math.radians(85.0))
FOV_RANGE = (math.radians(10.0), math.radians(130.0))


#: the line detector: ``"fld"`` (OpenCV contrib's Fast Line Detector: Canny edges
#: fitted by lines) or ``"lsd"`` (the Line Segment Detector)
DETECTOR = "fld"
#: FLD's distance threshold (pixels): a point this far from a segment's line ends it
FLD_DISTANCE = 1.41


def detect_segments(rgb: np.ndarray, *, max_side: int = 1024, min_length: float = 0.03,
                    detector: str | None = None) -> np.ndarray:
    """Straight line segments of a photo (OpenCV's FLD or LSD, :data:`DETECTOR`).

    Parameters
    ----------
    rgb : (H, W, 3) or (H, W) float32
        Linear light (SPEC section 1), any exposure: scaled so that its 99th
        percentile is 1, then encoded to 8-bit sRGB for the detector.
    max_side : int
        The photo is area-downscaled so that its long side is at most this
        before detection (the segments then hardly depend on the photo's size).
    min_length : float
        Shorter segments are dropped, as a fraction of the image diagonal.
    detector : ``"fld"`` or ``"lsd"``; None: :data:`DETECTOR`.

    Returns
    -------
    (N, 4) float64 ``[col1, row1, col2, row2]`` in pixels of ``rgb``.
    """
    import cv2
    from renderer.image_io import to_srgb8
    img = np.asarray(rgb, dtype=np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    h, w = img.shape[:2]
    scale = min(1.0, max_side / max(h, w))
    if scale < 1.0:
        img = cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    # exposure does not matter: the 99th percentile is put at 1 before the sRGB encoding
    img = np.clip(img[..., :3], 0.0, None)
    top = float(np.percentile(img, 99.0)) if img.size else 0.0
    if top > 0.0 and np.isfinite(top):
        img = img / np.float32(top)
    gray = cv2.cvtColor(to_srgb8(img), cv2.COLOR_RGB2GRAY)
    if (detector or DETECTOR) == "lsd":
        lines = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD).detect(gray)[0]
    else:
        # FLD's own merge (do_merge) is 145 ms of a 1024 px photo's 150: renderer.segment_merge
        # does the same merge of the same unmerged segments in a few milliseconds
        from .segment_merge import merge_segments
        fld = cv2.ximgproc.createFastLineDetector(length_threshold=10, distance_threshold=FLD_DISTANCE,
                                                  canny_th1=20.0, canny_th2=50.0, canny_aperture_size=3,
                                                  do_merge=False)
        lines = fld.detect(gray)
        if lines is not None:
            lines = merge_segments(lines, gray, FLD_DISTANCE)
    if lines is None:
        return np.zeros((0, 4))
    seg = lines.reshape(-1, 4).astype(np.float64)
    sx, sy = gray.shape[1] / w, gray.shape[0] / h
    seg = (seg + 0.5) / np.array([sx, sy, sx, sy])   # the detectors put pixel centres at integers
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    return seg[length >= min_length * math.hypot(w, h)]


def segment_residuals(seg: np.ndarray, vps: np.ndarray) -> np.ndarray:
    """Sine of the angle between each segment and the line from its midpoint to each point.

    Parameters
    ----------
    seg : (N, 4) float64 segments in pixels.
    vps : (K, 3) float64 homogeneous image points ``(col, row, 1)``-like; the
        last coordinate 0 is a point at infinity (a direction).

    Returns
    -------
    (N, K) float64 in [0, 1]; 1 where the midpoint coincides with the point.
    """
    p1 = np.column_stack([seg[:, :2], np.ones(len(seg))])
    mid = np.column_stack([0.5 * (seg[:, :2] + seg[:, 2:]), np.ones(len(seg))])
    half = 0.5 * np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    lines = np.cross(mid[:, None, :], np.asarray(vps, dtype=np.float64)[None, :, :])      # (N, K, 3)
    norm = np.hypot(lines[..., 0], lines[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(np.einsum("nkc,nc->nk", lines, p1)) / (norm * half[:, None])
    return np.where(norm > 1e-12 * (1.0 + np.abs(lines[..., 2])), np.minimum(r, 1.0), 1.0)


def find_vanishing_points(seg: np.ndarray, size: tuple[int, int], *, max_points: int = 4,
                          iterations: int = 400, seed: int = 0) -> list[np.ndarray]:
    """Dominant vanishing points by sequential RANSAC over segment pairs.

    Parameters
    ----------
    seg : (N, 4) float64 segments in pixels.
    size : (width, height) of the image in pixels.
    max_points : at most this many points.
    iterations : pairs tried per point.
    seed : random seed (the result is deterministic for a given seed).

    Returns
    -------
    list of (M,) int64 arrays: the indices into ``seg`` of each point's
    segments, strongest first; a point needs :data:`MIN_FAMILY_SEGMENTS`
    segments of total length :data:`MIN_FAMILY_LENGTH` diagonals.
    """
    rng = np.random.default_rng(seed)
    diag = math.hypot(*size)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    homog = np.cross(np.column_stack([seg[:, :2], np.ones(len(seg))]),
                     np.column_stack([seg[:, 2:], np.ones(len(seg))]))
    free = np.ones(len(seg), bool)
    families = []
    for _ in range(max_points):
        idx = np.flatnonzero(free)
        if len(idx) < MIN_FAMILY_SEGMENTS:
            break
        p = length[idx] / length[idx].sum()
        a = rng.choice(idx, size=iterations, p=p)
        b = rng.choice(idx, size=iterations, p=p)
        ok = a != b
        hyp = np.cross(homog[a[ok]], homog[b[ok]])
        hyp /= np.linalg.norm(hyp, axis=1, keepdims=True) + 1e-300
        inl = segment_residuals(seg[idx], hyp) < INLIER_SIN                 # (n, K)
        score = length[idx] @ inl
        best = int(np.argmax(score))
        members = idx[inl[:, best]]
        if len(members) < MIN_FAMILY_SEGMENTS or length[members].sum() < MIN_FAMILY_LENGTH * diag:
            break
        families.append(members)
        free[members] = False
    return families


def world_to_camera(pitch: float, roll: float) -> np.ndarray:
    """(3, 3) rotation taking world directions into the camera frame of a
    camera at yaw 0 (``PhotoCamera(...).pose()[:3, :3].T``)."""
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    rot0 = np.array([[1.0, 0.0, 0.0], [0.0, sp, -cp], [0.0, cp, sp]])     # columns right, up, back
    rz = np.array([[cr, sr, 0.0], [-sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return (rot0 @ rz).T


def project_direction(d_cam: np.ndarray, f: float, cx: float, cy: float) -> np.ndarray:
    """Homogeneous image point ``(K, 3)`` of camera-frame directions ``(K, 3)`` (f in pixels)."""
    d = np.atleast_2d(d_cam)
    return np.column_stack([-cx * d[:, 2] + f * d[:, 0], -cy * d[:, 2] - f * d[:, 1], -d[:, 2]])


@dataclass
class LineFit:
    """The camera a set of segments gives (radians, pixels).

    ``sigma`` holds the standard deviation of ``pitch``, ``roll``, ``fov_y``
    and ``horizon_row`` from the fit's covariance (inf where the lines do not
    determine it); ``families`` the indices of each direction's segments
    (``kinds`` ``"vertical"`` or ``"horizontal"``).
    """

    pitch: float
    roll: float
    focal: float
    fov_y: float
    horizon_row: float
    sigma: dict
    families: list
    kinds: list
    inliers: int
    segments: int
    cost: float
    focal_fixed: bool = False
    notes: list = field(default_factory=list)


class _Model:
    """Families: ``("v", None, 0)`` or ``("h", alpha index, offset)``."""

    def __init__(self, seg, size, families, kinds, focal_fixed):
        self.seg, self.families, self.kinds = seg, families, kinds
        self.w, self.h = size
        self.cx, self.cy = 0.5 * size[0], 0.5 * size[1]
        self.focal_fixed = focal_fixed
        length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        self.weight = np.sqrt(length / math.hypot(*size))
        self.n_alpha = 1 + max([k[1] for k in kinds if k[0] == "h"], default=-1)
        # the segments of every family, flattened once for the residuals
        idx = np.concatenate([np.asarray(m, dtype=np.int64) for m in families]) if families else np.zeros(0, int)
        self._which = np.concatenate([np.full(len(m), k) for k, m in enumerate(families)]) if families \
            else np.zeros(0, int)
        s = seg[idx]
        self._p1 = s[:, :2]
        self._mid = 0.5 * (s[:, :2] + s[:, 2:])
        self._half = 0.5 * np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1])
        self._w = self.weight[idx]

    def unpack(self, x):
        pitch, roll = x[0], x[1]
        # log focal length kept within e^+-8 of the height (FOV 0.04 to 179.9 degrees): a diverging
        # fit stays finite and is then refused by the FOV range
        f = self.focal_fixed if self.focal_fixed else self.h * math.exp(min(max(x[2], -8.0), 8.0))
        alphas = x[2 if self.focal_fixed else 3:]
        return pitch, roll, f, alphas

    def vps(self, x) -> np.ndarray:
        """Homogeneous image points (K, 3) of the families' directions at parameters ``x``."""
        return self._vps_batch(np.asarray(x, np.float64)[None])[0]

    def _vps_batch(self, xs: np.ndarray) -> np.ndarray:
        """:meth:`vps` of each row of ``xs`` (k, n): (k, K, 3)."""
        pitch, roll = xs[:, 0], xs[:, 1]
        if self.focal_fixed:
            f, alphas = np.full(len(xs), float(self.focal_fixed)), xs[:, 2:]
        else:
            f, alphas = self.h * np.exp(np.clip(xs[:, 2], -8.0, 8.0)), xs[:, 3:]
        k = len(xs)
        dirs = np.zeros((k, len(self.kinds), 3))
        for j, (kind, ai, off) in enumerate(self.kinds):
            if kind == "v":
                dirs[:, j, 2] = 1.0
            else:
                a = alphas[:, ai] + off
                dirs[:, j, 0], dirs[:, j, 1] = np.cos(a), np.sin(a)
        cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
        m = np.zeros((k, 3, 3))             # world_to_camera(pitch, roll).T for every row of xs
        m[:, 0, 0], m[:, 0, 1] = cr, sr
        m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = -sp * sr, sp * cr, -cp
        m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = -cp * sr, cp * cr, sp
        d = dirs @ m                        # (k, K, 3) camera-frame directions
        out = np.empty_like(d)
        fk = f[:, None]
        out[..., 0] = -self.cx * d[..., 2] + fk * d[..., 0]
        out[..., 1] = -self.cy * d[..., 2] - fk * d[..., 1]
        out[..., 2] = -d[..., 2]
        return out

    def residuals(self, x):
        """:func:`segment_residuals` of each family's segments to its point, weighted, flat."""
        return self._residuals_batch(np.asarray(x, np.float64)[None])[0]

    def _residuals_batch(self, xs: np.ndarray) -> np.ndarray:
        """:meth:`residuals` of each row of ``xs`` (k, n): (k, M [+ 1])."""
        v = self._vps_batch(xs)[:, self._which]              # (k, M, 3)
        mx, my = self._mid[:, 0], self._mid[:, 1]
        l0 = my * v[..., 2] - v[..., 1]                      # the line through the midpoint and the point
        l1 = v[..., 0] - mx * v[..., 2]
        l2 = mx * v[..., 1] - my * v[..., 0]
        norm = np.hypot(l0, l1)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.abs(l0 * self._p1[:, 0] + l1 * self._p1[:, 1] + l2) / (norm * self._half)
        r = np.where(norm > 1e-12 * (1.0 + np.abs(l2)), np.minimum(r, 1.0), 1.0) * self._w
        if not self.focal_fixed:   # a faint pull keeps an undetermined focal length finite
            return np.concatenate([r, 1e-3 * xs[:, 2:3]], axis=1)
        return r

    def jacobian(self, x):
        """The forward-difference Jacobian (M [+ 1], n) of :meth:`residuals` at ``x``, with
        scipy's ``'2-point'`` steps (``sqrt(eps)·max(1, |x_i|)``, signed like ``x_i``), every
        step evaluated in one batch instead of a call each."""
        x = np.asarray(x, np.float64)
        n = x.size
        sign = (x >= 0).astype(float) * 2 - 1
        h = np.finfo(np.float64).eps ** 0.5 * sign * np.maximum(1.0, np.abs(x))
        xs = np.repeat(x[None], n + 1, axis=0)
        xs[np.arange(1, n + 1), np.arange(n)] += h
        f = self._residuals_batch(xs)
        dx = xs[np.arange(1, n + 1), np.arange(n)] - x
        return ((f[1:] - f[0]) / dx[:, None]).T


def _init_angles(model: _Model, f: float) -> np.ndarray | None:
    """Starting parameters from each family's own vanishing point, at focal ``f``."""
    kinv = np.array([[1.0 / f, 0.0, -model.cx / f], [0.0, -1.0 / f, model.cy / f], [0.0, 0.0, -1.0]])
    rays = []
    for m in model.families:
        homog = np.cross(np.column_stack([model.seg[m, :2], np.ones(len(m))]),
                         np.column_stack([model.seg[m, 2:], np.ones(len(m))]))
        homog /= np.linalg.norm(homog[:, :2], axis=1, keepdims=True)
        vp = np.linalg.svd(homog * model.weight[m, None])[2][-1]
        r = kinv @ vp
        rays.append(r / (np.linalg.norm(r) + 1e-300))
    vert = [r for r, k in zip(rays, model.kinds) if k[0] == "v"]
    hor = [r for r, k in zip(rays, model.kinds) if k[0] == "h"]
    if vert:
        up = vert[0]
    elif len(hor) >= 2:
        up = np.cross(hor[0], hor[1])
    else:
        return None
    up = up / np.linalg.norm(up)
    if up[1] < 0:
        up = -up
    pitch = math.asin(np.clip(up[2], -1, 1))
    roll = math.atan2(-up[0], up[1])
    m = world_to_camera(pitch, roll)
    alphas = np.zeros(model.n_alpha)
    for r, (kind, ai, off) in zip(rays, model.kinds):
        if kind == "h" and off == 0.0:
            wd = m.T @ r
            alphas[ai] = math.atan2(wd[1], wd[0])
    head = [pitch, roll] + ([] if model.focal_fixed else [math.log(f / model.h)])
    return np.concatenate([head, alphas])


def _kind_variants(n_families: int, vertical: int | None) -> list[list]:
    """The direction models to try: every horizontal family free (Atlanta world), and
    the two strongest horizontal families held 90 degrees apart (Manhattan)."""
    hor = [k for k in range(n_families) if k != vertical]
    free = [("v", None, 0.0) if k == vertical else ("h", hor.index(k), 0.0) for k in range(n_families)]
    if len(hor) < 2:
        return [free]
    tied = list(free)
    tied[hor[1]] = ("h", 0, math.pi / 2)
    # the later families keep their own azimuths, renumbered after the tie
    for k in hor[2:]:
        tied[k] = ("h", hor.index(k) - 1, 0.0)
    return [tied, free]


def _derived(model: _Model, x) -> np.ndarray:
    pitch, roll, f, _ = model.unpack(x)
    fov = 2.0 * math.atan(0.5 * model.h / f)
    c = math.cos(roll)
    row = model.cy - f * math.tan(pitch) / c if abs(c) > 1e-9 else math.inf
    return np.array([pitch, roll, fov, row])


def fit_camera(seg: np.ndarray, size: tuple[int, int], *, focal: float | None = None,
               seed: int = 0) -> LineFit | None:
    """The camera that best explains the segments' vanishing points.

    Parameters
    ----------
    seg : (N, 4) float64 segments in pixels (:func:`detect_segments`).
    size : (width, height) in pixels.
    focal : focal length in pixels when known (EXIF); None fits it.
    seed : RANSAC seed.

    Returns
    -------
    LineFit, or None when the segments hold no usable vanishing point
    (no vertical one and fewer than two horizontal ones; sky, foliage).
    """
    from scipy.optimize import least_squares
    families = find_vanishing_points(seg, size, seed=seed)
    if not families:
        return None
    h = size[1]
    starts = [focal] if focal else [0.5 * h / math.tan(math.radians(a) / 2) for a in (40.0, 60.0, 85.0)]
    best = None
    for vertical in list(range(len(families))) + [None]:
        if vertical is None and len(families) < 2:
            continue
        for variant, kinds in enumerate(_kind_variants(len(families), vertical)):
            for f0 in starts:
                model = _Model(seg, size, families, kinds, focal)
                x0 = _init_angles(model, f0)
                # a start far outside the upright-camera range does not fit into it: skip it
                if x0 is None or abs(x0[1]) > ROLL_LIMIT + math.radians(15.0) or not (
                        PITCH_RANGE[0] - math.radians(15.0) <= x0[0] <= PITCH_RANGE[1] + math.radians(15.0)):
                    continue
                res = least_squares(model.residuals, x0, jac=model.jacobian, loss="soft_l1", f_scale=0.01,
                                    method="trf", x_scale="jac", max_nfev=200)
                pitch, roll, fov, _ = _derived(model, res.x)
                if not (abs(roll) <= ROLL_LIMIT and PITCH_RANGE[0] <= pitch <= PITCH_RANGE[1]
                        and FOV_RANGE[0] <= fov <= FOV_RANGE[1]):
                    continue
                # how well the model explains every segment, as a truncated quadratic; a free
                # (Atlanta) model must do clearly better than the Manhattan one to be taken
                r = segment_residuals(seg, model.vps(res.x)).min(axis=1)
                score = float(np.sum(model.weight ** 2 * np.minimum(r, INLIER_SIN) ** 2))
                score *= 1.0 if variant == 0 else 1.1
                if best is None or score < best[0] - 1e-12:
                    best = (score, model, res)
    if best is None:
        return None
    score, model, res = best
    # re-assign every segment to the model's nearest direction and refit once
    r = segment_residuals(seg, model.vps(res.x))
    nearest, ok = r.argmin(axis=1), r.min(axis=1) < INLIER_SIN
    families = [np.flatnonzero(ok & (nearest == k)) for k in range(len(model.kinds))]
    keep = [k for k, m in enumerate(families) if len(m) >= 2]
    model = _Model(seg, size, [families[k] for k in keep], [model.kinds[k] for k in keep], focal)
    if not any(k[0] == "v" for k in model.kinds) and sum(1 for k in model.kinds if k[0] == "h") < 2:
        return None
    res = least_squares(model.residuals, res.x[:len(res.x)], jac=model.jacobian, loss="soft_l1", f_scale=0.01,
                        method="trf", x_scale="jac", max_nfev=200)
    values = _derived(model, res.x)
    sigma = _sigmas(model, res)
    inliers = int(sum(len(m) for m in model.families))
    return LineFit(pitch=float(values[0]), roll=float(values[1]), focal=float(model.unpack(res.x)[2]),
                   fov_y=float(values[2]), horizon_row=float(values[3]), sigma=sigma,
                   families=model.families, kinds=[k[0] for k in model.kinds], inliers=inliers,
                   segments=len(seg), cost=float(score), focal_fixed=bool(focal))


def _sigmas(model: _Model, res) -> dict:
    """Standard deviations of pitch, roll, fov_y (radians) and horizon_row (pixels)."""
    names = ("pitch", "roll", "fov_y", "horizon_row")
    J = res.jac
    m, n = J.shape
    dof = max(m - n, 1)
    s2 = 2.0 * res.cost / dof
    try:
        cov = np.linalg.pinv(J.T @ J, rcond=1e-12) * s2
    except np.linalg.LinAlgError:
        return {k: math.inf for k in names}
    eps = 1e-6
    base = _derived(model, res.x)
    grads = np.zeros((4, n))
    for j in range(n):
        x = res.x.copy()
        x[j] += eps
        grads[:, j] = (_derived(model, x) - base) / eps
    var = np.einsum("in,nm,im->i", grads, cov, grads)
    # an undetermined focal length: the faint pull is all that holds it
    jtj = J.T @ J
    out = {k: float(math.sqrt(max(v, 0.0))) for k, v in zip(names, var)}
    if not model.focal_fixed:
        jf = J[:-1, 2]
        if float(jf @ jf) < 1e-8 * max(float(np.trace(jtj)), 1e-300):
            out["fov_y"] = math.inf
    return out

"""The Fast Line Detector's segment merging, compiled (:func:`merge_segments`).

OpenCV contrib's FLD (``cv2.ximgproc.createFastLineDetector``, Lee et al. 2014)
joins nearly collinear neighbouring segments when asked (``do_merge``).  Its
loop tests every pair of segments and builds four small ``cv::Mat`` objects
for each test: on a 1024-pixel photo the merge took 145 ms of the detector's
150 ms, most of the camera estimate of a new photo (``neucomp bench photo``).
:func:`merge_segments` runs the same loop over FLD's unmerged output
(``do_merge=False``: the same segments, in the same order) without the
allocations:

- two segments merge when the second one's midpoint is within twice the
  distance threshold of the first one's line, their midpoints are at most
  half their lengths plus 20 px apart, and their directions differ by at most
  5 degrees (directed angles, not wrapped: OpenCV 4.14's rule, so opposite
  segments never merge);
- the merged segment runs along their length-weighted mean direction through
  their length-weighted centroid, between the extreme projections of the
  four end points;
- it is then oriented as FLD orients every segment: the brighter side on
  its left, sampled one pixel to each side at 10 points;
- the pairs are visited from the last segment backwards, as FLD does.

Angles use OpenCV's ``fastAtan2`` polynomial (degrees, about 0.01 degree
from the true angle), as FLD does, so the merge decisions are FLD's.
"""
from __future__ import annotations

import math

import numpy as np

from .numba_cache import njit

_JIT = dict(cache=True, nogil=True, error_model="numpy")
#: The helpers are compiled into the one kernel (no dispatchers of their own to load).
_INLINE = dict(inline="always", nogil=True, error_model="numpy")

#: ``fastAtan2``'s odd polynomial in ``c = min/max`` of the components, degrees.
_P1 = 0.9997878412794807 * 180.0 / math.pi
_P3 = -0.3258083974640975 * 180.0 / math.pi
_P5 = 0.1555786518463281 * 180.0 / math.pi
_P7 = -0.04432655554792128 * 180.0 / math.pi


def merge_segments(lines: np.ndarray, gray: np.ndarray, distance_threshold: float) -> np.ndarray:
    """FLD's merge of its unmerged segments.

    Parameters
    ----------
    lines : (N, 4) float32
        ``[x1, y1, x2, y2]`` of ``FastLineDetector.detect`` with ``do_merge=False``
        (pixels, FLD's order and orientation).
    gray : (H, W) uint8
        The image they were detected on (the merged segments' orientation).
    distance_threshold : float
        The detector's ``distance_threshold``, pixels.

    Returns
    -------
    (M, 4) float32, M <= N: what the detector returns with ``do_merge=True``.
    """
    segs = np.array(np.asarray(lines, np.float32).reshape(-1, 4), order="C")      # merged in place
    count = _merge(segs, np.ascontiguousarray(gray, np.uint8), np.float32(distance_threshold))
    return segs[:count].copy()


@njit(**_INLINE)
def _fast_atan2(y, x):
    """OpenCV's ``fastAtan2(y, x)`` in float32: degrees in [0, 360)."""
    ax, ay = abs(x), abs(y)
    eps = np.float32(2.220446049250313e-16)
    if ax >= ay:
        c = ay / (ax + eps)
        c2 = c * c
        a = (((np.float32(_P7) * c2 + np.float32(_P5)) * c2 + np.float32(_P3)) * c2 + np.float32(_P1)) * c
    else:
        c = ax / (ay + eps)
        c2 = c * c
        a = np.float32(90.0) - (((np.float32(_P7) * c2 + np.float32(_P5)) * c2 + np.float32(_P3)) * c2
                                + np.float32(_P1)) * c
    if x < 0:
        a = np.float32(180.0) - a
    if y < 0:
        a = np.float32(360.0) - a
    return a


@njit(**_INLINE)
def _angle(x1, y1, x2, y2):
    """A segment's direction in radians (float32), as FLD's ``getAngle``."""
    return np.float32(_fast_atan2(np.float32(y2 - y1), np.float32(x2 - x1)) / np.float32(180.0)
                      * np.float32(math.pi))


@njit(**_INLINE)
def _inboard(v, size):
    return 5 if v <= 5 else (size - 5 if v >= size - 5 else v)


@njit(**_INLINE)
def _orient(gray, segs, angles, k):
    """Swap segment ``k``'s ends when its right side is the brighter (FLD's orientation)."""
    x1, y1, x2, y2 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
    if x1 == 0 and x2 == 0 and y1 == 0 and y2 == 0:
        return
    angles[k] = _angle(x1, y1, x2, y2)
    ang = np.float64(angles[k])
    dx = np.float32(np.float64(x2) - np.float64(x1))
    dy = np.float32(np.float64(y2) - np.float64(y1))
    h, w = gray.shape
    cr, sr = math.cos(math.pi / 2.0 + ang), math.sin(math.pi / 2.0 + ang)
    right = 0
    left = 0
    for i in range(10):
        if i == 0:
            px, py = x1, y1
        elif i == 9:
            px, py = x2, y2
        else:
            px = x1 + dx / np.float32(9.0) * np.float32(i)
            py = y1 + dy / np.float32(9.0) * np.float32(i)
        rx, ry = int(np.rint(np.float64(px) + cr)), int(np.rint(np.float64(py) + sr))
        lx, ly = int(np.rint(np.float64(px) - cr)), int(np.rint(np.float64(py) - sr))
        right += gray[_inboard(ry, h), _inboard(rx, w)]
        left += gray[_inboard(ly, h), _inboard(lx, w)]
    if right > left:
        segs[k, 0], segs[k, 2] = x2, x1
        segs[k, 1], segs[k, 3] = y2, y1
        angles[k] = _angle(x2, y2, x1, y1)


@njit(**_INLINE)
def _joinable(s1, a1, s2, a2, threshold):
    """FLD's ``mergeSegments`` test of segment ``s1`` against ``s2``."""
    ox = np.float64(s2[0] + s2[2]) / 2.0
    oy = np.float64(s2[1] + s2[3]) / 2.0
    ax, ay, bx, by = np.float64(s1[0]), np.float64(s1[1]), np.float64(s1[2]), np.float64(s1[3])
    l0, l1, l2 = ay - by, bx - ax, ax * by - ay * bx
    norm = math.sqrt(l0 * l0 + l1 * l1)
    dist = np.float32(l0 / norm * ox + l1 / norm * oy + l2 / norm)
    half = np.float32(2.0)
    m1x, m1y = (s1[0] + s1[2]) / half, (s1[1] + s1[3]) / half
    m2x, m2y = (s2[0] + s2[2]) / half, (s2[1] + s2[3]) / half
    len1 = np.float32(math.sqrt((s1[0] - s1[2]) * (s1[0] - s1[2]) + (s1[1] - s1[3]) * (s1[1] - s1[3])))
    len2 = np.float32(math.sqrt((s2[0] - s2[2]) * (s2[0] - s2[2]) + (s2[1] - s2[3]) * (s2[1] - s2[3])))
    middist = np.float32(math.sqrt((m1x - m2x) * (m1x - m2x) + (m1y - m2y) * (m1y - m2y)))
    angdiff = abs(a1 - a2)
    return (abs(dist) <= threshold * np.float32(2.0) and middist <= len1 / half + len2 / half + np.float32(20.0)
            and angdiff <= math.pi / 180.0 * 5.0)


@njit(**_INLINE)
def _joined(s1, s2, out):
    """FLD's ``mergeLines``: the segment through both (written into ``out``)."""
    ax, ay, bx, by = s1[0], s1[1], s1[2], s1[3]
    cx, cy, dx, dy = s2[0], s2[1], s2[2], s2[3]
    dlix, dliy, dljx, dljy = bx - ax, by - ay, dx - cx, dy - cy
    li = math.sqrt(np.float64(dlix * dlix) + np.float64(dliy * dliy))
    lj = math.sqrt(np.float64(dljx * dljx) + np.float64(dljy * dljy))
    xg = (li * np.float64(ax + bx) + lj * np.float64(cx + dx)) / (2.0 * (li + lj))
    yg = (li * np.float64(ay + by) + lj * np.float64(cy + dy)) / (2.0 * (li + lj))
    thi = math.pi / 2.0 if dlix == 0 else math.atan(np.float64(dliy / dlix))
    thj = math.pi / 2.0 if dljx == 0 else math.atan(np.float64(dljy / dljx))
    if abs(thi - thj) <= math.pi / 2.0:
        thr = (li * thi + lj * thj) / (li + lj)
    else:
        thr = (li * thi + lj * (thj - math.pi * (thj / abs(thj)))) / (li + lj)
    c, s = math.cos(thr), math.sin(thr)
    ta = (np.float64(ay) - yg) * s + (np.float64(ax) - xg) * c
    tb = (np.float64(by) - yg) * s + (np.float64(bx) - xg) * c
    tc = (np.float64(cy) - yg) * s + (np.float64(cx) - xg) * c
    td = (np.float64(dy) - yg) * s + (np.float64(dx) - xg) * c
    lo = min(ta, min(tb, min(tc, td)))
    hi = max(ta, max(tb, max(tc, td)))
    out[0], out[1] = np.float32(lo * c + xg), np.float32(lo * s + yg)
    out[2], out[3] = np.float32(hi * c + xg), np.float32(hi * s + yg)


@njit(**_JIT)
def _merge(segs, gray, threshold):  # pragma: no cover - compiled
    """FLD's merge loop over ``segs`` (N, 4) in place; returns how many are left."""
    n = segs.shape[0]
    angles = np.empty(n, np.float32)
    for i in range(n):
        angles[i] = _angle(segs[i, 0], segs[i, 1], segs[i, 2], segs[i, 3])
    merged = np.empty(4, np.float32)
    ith = n - 1
    jth = ith - 1
    while ith > 1 or jth >= 0:
        if _joinable(segs[ith], angles[ith], segs[jth], angles[jth], threshold):
            _joined(segs[ith], segs[jth], merged)
            segs[ith, :] = merged
            _orient(gray, segs, angles, ith)
            for k in range(jth, n - 1):         # erase jth
                segs[k, :] = segs[k + 1, :]
                angles[k] = angles[k + 1]
            n -= 1
            ith -= 1
            jth = ith - 1
        else:
            jth -= 1
        if jth < 0:
            ith -= 1
            jth = ith - 1
    return n

"""Camera-dependent parts of the real-time layers (:mod:`renderer.realtime`).

Everything here depends on the photo's camera and size only, not on the
object or its placement, so a :class:`View` is computed once per camera and
reused while an object moves.

Two image grids share one camera: the full-resolution photo (W x H, square
pixels, the camera's intrinsics) and the network grid (w x h from
:func:`net_size`), which covers exactly the same field of view: network
pixel (i, j) is the full-resolution rectangle
``[i W/w, (i+1) W/w) x [j H/h, (j+1) H/h)``, so ``cv2.resize`` (bilinear or
area) maps one grid onto the other without a shift.  When ``W/w != H/h``
(1280 x 720 -> 228 x 128: 5.614 and 5.625 px) the network pixels are very
slightly non-square; their intrinsics are the full-resolution ones scaled
per axis.  Pixel coordinates are continuous ``(col, row)``, pixel centres at
``+0.5`` (as :mod:`renderer.camera`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import PhotoCamera, project_points
from .errors import InputError
from .sh import sh_basis

#: Short side of the network grid in pixels (paper 3.4).
NET_SHORT_SIDE = 128
#: Longest network side, in short sides (:func:`net_size`).
MAX_NET_ASPECT = 16


def net_size(width: int, height: int, short_side: int = NET_SHORT_SIDE) -> tuple[int, int]:
    """Network resolution of a ``width`` x ``height`` image.

    The short side becomes ``short_side`` pixels and the long side keeps the
    aspect ratio, rounded to the nearest integer (halves round up), at least
    1: 1280 x 720 -> 228 x 128 (227.56 rounded), 720 x 1280 -> 128 x 228,
    128 x 128 -> 128 x 128.  The long side is at most
    :data:`MAX_NET_ASPECT` x ``short_side``: a more elongated image keeps its
    aspect ratio with a shorter short side (4000 x 2 -> 2048 x 1, not
    256000 x 128), so the grid never has more than
    ``MAX_NET_ASPECT * short_side ** 2`` pixels whatever the aspect ratio.

    Parameters
    ----------
    width, height : int
        The image's size in pixels (positive).
    short_side : int
        Network short side in pixels (positive).

    Returns
    -------
    (net_width, net_height) : ints

    Raises
    ------
    InputError
        A size that is not a positive integer.
    """
    for name, v in (("width", width), ("height", height), ("short_side", short_side)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise InputError(f"image {name}: expected a positive integer, got {v!r}")
    long_in, short_in = max(int(width), int(height)), min(int(width), int(height))
    cap = MAX_NET_ASPECT * int(short_side)
    long_out, short_out = max(1, math.floor(long_in * short_side / short_in + 0.5)), int(short_side)
    if long_out > cap:
        long_out = cap
        short_out = max(1, math.floor(short_in * cap / long_in + 0.5))
    return (long_out, short_out) if width >= height else (short_out, long_out)


def area_weights(n_out: int, n_in: int) -> np.ndarray:
    """(n_out, n_in) float32 box-filter weights from ``n_in`` pixels to ``n_out``.

    Output pixel i covers input ``[i n_in/n_out, (i+1) n_in/n_out)``; each row
    holds the overlap of that interval with the input pixels, normalised to
    sum 1 (exact area averaging, as ``cv2.INTER_AREA``, or bilinear-free
    replication when upsampling).
    """
    edges = np.arange(n_out + 1) * (n_in / n_out)
    lo, hi = edges[:-1, None], edges[1:, None]
    j = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None)
    return (overlap / overlap.sum(axis=1, keepdims=True)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class View:
    """The camera of a photo on both grids, and per network pixel its floor geometry.

    Arrays are per network pixel, (h, w, ...), row 0 at the top, world frame.
    """

    camera: PhotoCamera
    width: int                  #: full resolution W, px
    height: int                 #: full resolution H, px
    net_width: int              #: network grid w, px
    net_height: int             #: network grid h, px
    pose: np.ndarray            #: (4, 4) camera-to-world, OpenGL frame
    position: np.ndarray        #: (3,) camera centre, mm
    intrinsics: tuple           #: (fx, fy, cx, cy) of the full-resolution image, px
    net_intrinsics: tuple       #: (fx, fy, cx, cy) of the network grid, px
    rays: np.ndarray            #: (h, w, 3) float64 unit camera rays through the pixel centres
    on_floor: np.ndarray        #: (h, w) bool, the ray meets the floor (below the horizon)
    floor_points: np.ndarray    #: (h, w, 3) float64 floor points, mm (0 where not on the floor)
    reflected_basis: np.ndarray  #: (h, w, 9) float32 Y_i(ω_r), ω_r the ray mirrored in the floor; 0 off floor
    area_x: np.ndarray          #: (w, W) float32 area weights, full -> network columns
    area_y: np.ndarray          #: (h, H) float32 area weights, full -> network rows

    def world_to_pixel(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`PhotoCamera.world_to_pixel` at full resolution with this view's cached pose.

        Parameters
        ----------
        points : (..., 3) float, world mm

        Returns
        -------
        pixels : (..., 2) float64 ``[col, row]``, NaN not in front of the camera
        depth : (...) float64, mm along the optical axis
        """
        return project_points(points, self.pose, self.intrinsics)

    def to_net_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Full-resolution pixel coordinates (..., 2) to network-grid ones."""
        return np.asarray(pixels, np.float64) * np.array(
            [self.net_width / self.width, self.net_height / self.height])

    def downsample_area(self, image: np.ndarray, rect) -> np.ndarray:
        """Area-average a full-resolution single-channel image onto the network grid.

        Parameters
        ----------
        image : (rh, rw) float
            The full-resolution pixels of ``rect`` (zero outside it).
        rect : (x0, y0, x1, y1) ints
            Where ``image`` lies in the full-resolution image.

        Returns
        -------
        (h, w) float32
        """
        x0, y0, x1, y1 = rect
        out = np.zeros((self.net_height, self.net_width), np.float32)
        # Only the network rows and columns that overlap the rectangle.
        j0, j1 = int(y0 * self.net_height // self.height), -(-y1 * self.net_height // self.height)
        i0, i1 = int(x0 * self.net_width // self.width), -(-x1 * self.net_width // self.width)
        wy = np.ascontiguousarray(self.area_y[j0:j1, y0:y1])
        wx = np.ascontiguousarray(self.area_x[i0:i1, x0:x1].T)
        out[j0:j1, i0:i1] = wy @ np.ascontiguousarray(image, np.float32) @ wx
        return out


def make_view(camera: PhotoCamera, width: int, height: int,
              short_side: int = NET_SHORT_SIDE) -> View:
    """Build the :class:`View` of ``camera`` for a ``width`` x ``height`` photo.

    Raises
    ------
    InputError
        Bad camera or size; the floor is not visible.
    """
    camera.validate()
    nw, nh = net_size(width, height, short_side)
    if not camera.floor_visible(width, height):
        raise InputError("the floor is not visible: the horizon is below the image")
    fx, fy, cx, cy = camera.intrinsics(width, height)
    sx, sy = nw / width, nh / height
    cols = (np.arange(nw) + 0.5) / sx
    rows = (np.arange(nh) + 0.5) / sy
    pixels = np.stack(np.meshgrid(cols, rows, indexing="xy"), axis=-1)
    rays = camera.pixel_rays(pixels, width, height)
    points, valid = camera.pixel_to_floor(pixels, width, height)
    points = np.where(valid[..., None], points, 0.0)
    reflected = rays * np.array([1.0, 1.0, -1.0])
    basis = np.where(valid[..., None], sh_basis(reflected), 0.0).astype(np.float32)
    return View(camera=camera, width=int(width), height=int(height), net_width=nw, net_height=nh,
                pose=camera.pose(), position=camera.position(), intrinsics=(fx, fy, cx, cy),
                net_intrinsics=(fx * sx, fy * sy, cx * sx, cy * sy), rays=rays, on_floor=valid,
                floor_points=points, reflected_basis=basis,
                area_x=area_weights(nw, width), area_y=area_weights(nh, height))


def screen_rect(pixels: np.ndarray, depth: np.ndarray, width: int, height: int,
                pad: int = 2, min_depth: float = 0.0):
    """Pixel rectangle holding projected points, padded and clipped to the image.

    Parameters
    ----------
    pixels : (N, 2) float
        Projected ``[col, row]`` (NaN behind the camera).
    depth : (N,) float
        Depth in front of the camera, mm.
    width, height : int
        Image size, px.
    pad : int
        Margin added on every side, px.
    min_depth : float
        Points at or closer than this count as straddling the camera plane.

    Returns
    -------
    (x0, y0, x1, y1) ints with ``0 <= x0 < x1 <= width`` (half-open), the
    whole image when some points are in front of the camera and some not
    (the projection is unbounded), or None when the rectangle misses the
    image or every point is behind the camera.
    """
    front = depth > min_depth
    if not np.any(front):
        return None
    if not np.all(front):
        return 0, 0, int(width), int(height)
    lo = np.floor(pixels.min(axis=0)).astype(np.int64) - pad
    hi = np.ceil(pixels.max(axis=0)).astype(np.int64) + pad
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1, y1 = min(int(width), int(hi[0])), min(int(height), int(hi[1]))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def disjoint_groups(rects) -> list[tuple[list[int], tuple[int, int, int, int]]]:
    """The rectangles gathered into groups whose bounding rectangles do not overlap.

    Parameters
    ----------
    rects : sequence of (x0, y0, x1, y1) ints or None
        Half-open pixel rectangles (None: nothing to draw; left out).

    Returns
    -------
    list of (indices, (x0, y0, x1, y1))
        Each group's indices into ``rects`` (ascending) and the rectangle
        bounding its members; no two groups' rectangles share a pixel, so
        what is drawn in one cannot hide what is drawn in another.  Ordered by
        their first index.
    """
    groups = [([i], tuple(int(v) for v in r)) for i, r in enumerate(rects) if r is not None]
    merged = True
    while merged:           # a merged rectangle may reach a third one: again until none overlap
        merged = False
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                (ia, ra), (ib, rb) = groups[a], groups[b]
                if ra[0] < rb[2] and rb[0] < ra[2] and ra[1] < rb[3] and rb[1] < ra[3]:
                    groups[a] = (sorted(ia + ib), (min(ra[0], rb[0]), min(ra[1], rb[1]),
                                                   max(ra[2], rb[2]), max(ra[3], rb[3])))
                    del groups[b]
                    merged = True
                    break
            if merged:
                break
    return sorted(groups, key=lambda g: g[0][0])

"""Where the viewer's light handle goes (the light's azimuth: :func:`renderer.sh.l1_azimuth`).

The handle is a sun on the floor beside the selected object, towards the light's dominant
direction (the L1 band of its SH); dragging it turns the light about the vertical
(:class:`app.placement.PlacementController`, mode ``"light"``; docs/app.md, "The light handle").
Plain geometry, no Qt.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["handle_point", "RADIUS_LADDER"]

#: radii tried, in units of the handle's own, when it must be pushed out from the object
RADIUS_LADDER = np.array([1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.4, 8.0, 12.0, 16.0, 24.0, 32.0])


def handle_point(camera, base, azimuth_deg: float, radius_mm: float, width: int, height: int,
                 min_px: float = 0.0) -> tuple[float, float] | None:
    """Photo pixel ``(col, row)`` of the handle.

    Parameters
    ----------
    camera : renderer.camera.PhotoCamera
    base : (x, y, z) mm, world frame: the object's base centre (the handle is at its height)
    azimuth_deg : float, the light's azimuth (:func:`renderer.sh.l1_azimuth`)
    radius_mm : float, the handle's distance from ``base`` on the floor
    width, height : int, the photo's size in pixels
    min_px : float
        Push the handle farther along its line until it is at least this many pixels from
        ``base`` in the photo (a small or far object's handle would sit on it).

    Returns
    -------
    (col, row) float, or None when the handle or the object is behind the camera.  One
    projection of :data:`RADIUS_LADDER`, then linear between the two radii around ``min_px``
    (perspective: the pixel distance is not linear in the radius); a handle that would have to
    go behind the camera stays at the last radius in front of it.
    """
    u = np.array([math.cos(math.radians(azimuth_deg)), math.sin(math.radians(azimuth_deg)), 0.0])
    b = np.asarray(base, dtype=np.float64)
    radii = radius_mm * RADIUS_LADDER
    px, depth = camera.world_to_pixel(np.concatenate([[b], b + radii[:, None] * u]), width, height)
    ok = (depth > 0.0) & np.all(np.isfinite(px), axis=1)
    if not ok[0] or not ok[1]:
        return None
    dist = np.hypot(*(px[1:] - px[0]).T)          # dist[k]: radii[k]'s point, px[k + 1]
    k = 0
    while k + 1 < len(radii) and ok[k + 2] and dist[k] < min_px:
        k += 1
    if k > 0 and dist[k] > dist[k - 1] and dist[k] >= min_px:
        t = (min_px - dist[k - 1]) / (dist[k] - dist[k - 1])
        at = px[k] + t * (px[k + 1] - px[k])
    else:
        at = px[k + 1]
    return float(at[0]), float(at[1])

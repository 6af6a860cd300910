"""Several objects' draws by groups apart on screen, the still ones without GL (:mod:`renderer.realtime`).

:meth:`renderer.realtime.LayerRenderer.render_scene` draws several objects
together in the world frame, so that they hide each other (depth test).  Its
full-resolution colour draw and its mirror image's draw on the network grid
go through :meth:`GroupDraws.draw`, which splits them where that cannot matter
and keeps what a drag leaves unchanged:

* objects whose screen rectangles overlap form a group
  (:func:`renderer.realtime_view.disjoint_groups`); each group is drawn in its
  own rectangle with its own depth range and pasted into their union
  (llvmpipe's cost is the rectangle's pixels: three objects apart in a 1080p
  photo cover about a third of their union);
* a group drawn unchanged in the last frame (the same objects, placements and
  rectangle in the same view: dragging another object leaves it in place, re-lit
  by its shadows) is drawn from its :class:`renderer.group_raster.GroupRaster`
  from then on, without GL;
* a group whose members do not all stay put keeps its still members'
  :class:`renderer.group_raster.SampleRaster`, and GL draws only the moved
  members, in their own rectangle, the nearer winning each sample
  (:func:`renderer.group_raster.composite`).  On the network grid, where
  llvmpipe's cost is the triangles, this saves most of the mirror draw.
"""
from __future__ import annotations

import numpy as np

from . import group_raster
from .bounded_memo import BoundedMemo
from .realtime_view import disjoint_groups

#: Rasters kept (:mod:`renderer.group_raster`), and the largest rectangle given one (px): its
#: matrix holds up to 12 entries a pixel (8 bytes each), about 30 MB at this size, and is made
#: in a few tenths of a second.
GROUP_RASTERS = 8
GROUP_RASTER_MAX_PIXELS = 1 << 18


def _union(rects) -> tuple[int, int, int, int]:
    r = np.array(rects)
    return int(r[:, 0].min()), int(r[:, 1].min()), int(r[:, 2].max()), int(r[:, 3].max())


class GroupDraws:
    """What a layer renderer keeps between frames for its draws of several objects.

    Parameters
    ----------
    draw : callable
        The renderer's own draw, ``draw(which, meshes, pose, intrinsics, rect, values, near,
        far, cull, capacity=None, samples=False, window_depth=False)`` ->
        (premultiplied values, coverage) (:meth:`renderer.realtime.LayerRenderer._draw`).
    ordered : bool
        Whether that draw supersamples 2 x 2 a pixel (the rasters need it; otherwise every
        group is drawn with GL).
    """

    def __init__(self, draw, *, ordered: bool):
        self._draw = draw
        self._ordered = bool(ordered)
        self.rasters = BoundedMemo(GROUP_RASTERS)   # key -> (the objects, for identity; the raster)
        self._drawn_groups: dict = {}               # per draw, the groups the last frame drew
        self._drawn_objects: dict = {}              # per draw, the objects (and placements) it drew

    def draw(self, which: str, geometry: list, values: list, objects, boxes: list, view_key, pose,
             intrinsics, rect, cull) -> tuple[np.ndarray, np.ndarray]:
        """The draw ``which`` ("full" or "net") of several objects in ``rect`` (their union).

        Parameters
        ----------
        geometry, values : lists
            Each object's world-frame triangles and (N_i, K) float32 vertex values.
        objects : sequence of PlacedObject
            The objects (their identity and placement decide what stayed put).
        boxes : list of (rect or None, depths)
            Each object's screen rectangle on this draw's grid and its box corners' depths.
        view_key : hashable
            The view's (camera, sizes): rasters are kept per view.
        pose, intrinsics, rect
            The camera pose (world), the grid's intrinsics and the union rectangle.
        cull : list of bool
            Each object's back-face culling (whether it is closed).

        Returns
        -------
        Premultiplied values (rh, rw, K) and coverage (rh, rw) float32 of ``rect``.
        """
        groups = disjoint_groups([r for r, _ in boxes])
        if len(groups) == 1:        # drawn in the frame's rectangle, which holds it
            groups = [(groups[0][0], tuple(int(v) for v in rect))]
        x0, y0, x1, y1 = rect
        prem = np.zeros((y1 - y0, x1 - x0, values[0].shape[1]), np.float32)
        cov = np.zeros((y1 - y0, x1 - x0), np.float32)
        capacity = (max(g[2] - g[0] for _, g in groups), max(g[3] - g[1] for _, g in groups))
        placed = [(id(o.object), o.placement, bool(c)) for o, c in zip(objects, cull)]
        last_placed = self._drawn_objects.get(which, frozenset())
        drawn = set()
        for members, grect in groups:
            key = (which, view_key, grect, tuple(placed[i] for i in members))
            depth = np.concatenate([boxes[i][1] for i in members])
            near = max(1.0, 0.5 * float(depth[depth > 0].min()))
            far = 2.0 * float(depth.max()) + 10.0
            meshes, member_values = [geometry[i] for i in members], [values[i] for i in members]
            member_cull = [cull[i] for i in members]
            still = [i for i in members if placed[i] in last_placed]
            out = None
            raster = self._group_raster(which, key, [objects[i].object for i in members], meshes, pose,
                                        intrinsics, grect, near, far, member_cull)
            if raster is not None:
                out = raster.draw(member_values)
            elif still and len(still) < len(members):
                out = self._beside_still(which, view_key, members, still, geometry, values, objects, boxes, pose,
                                         intrinsics, grect, near, far, cull, placed, capacity)
            if out is None:
                out = self._draw(which, meshes, pose, intrinsics, grect, member_values, near, far, member_cull,
                                 capacity=capacity)
            drawn.add(key)
            gx0, gy0, gx1, gy1 = grect
            prem[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] = out[0]
            cov[gy0 - y0:gy1 - y0, gx0 - x0:gx1 - x0] = out[1]
        self._drawn_groups[which] = drawn
        self._drawn_objects[which] = frozenset(placed)
        return prem, cov

    def _kept(self, key, members: list):
        """The raster kept for ``key`` if it was made for these very objects, else None."""
        hit = self.rasters.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], members)):
            return hit[1]
        return None

    def _keep(self, key, members: list, raster) -> None:
        self.rasters.put(key, (tuple(members), raster))

    def _group_raster(self, which: str, key, members: list, meshes, pose, intrinsics, grect, near: float,
                      far: float, cull: list):
        """The kept :class:`GroupRaster` of ``key``; made now if the last frame drew that group
        too and its rectangle has at most :data:`GROUP_RASTER_MAX_PIXELS`; else None (draw it
        with GL)."""
        kept = self._kept(key, members)
        if kept is not None:
            return kept
        gx0, gy0, gx1, gy1 = grect
        if (key not in self._drawn_groups.get(which, ()) or not self._ordered
                or (gx1 - gx0) * (gy1 - gy0) > GROUP_RASTER_MAX_PIXELS):
            return None
        exploded_meshes, exploded_values, corners = group_raster.exploded(meshes)
        samples, hit = self._draw(which, exploded_meshes, pose, intrinsics, grect, exploded_values, near, far,
                                  cull, samples=True)
        vertices = sum(len(m.vertices) for m in meshes)
        raster = group_raster.GroupRaster(group_raster.raster_weights(samples, hit, corners, vertices, 2),
                                          group_raster.coverage_from_samples(hit, 2), vertices)
        self._keep(key, members, raster)
        return raster

    def _beside_still(self, which: str, view_key, members: list, still: list, geometry, values, objects, boxes,
                      pose, intrinsics, grect, near: float, far: float, cull, placed, capacity):
        """A group in which the ``still`` members (drawn where they are in the last frame too)
        stand beside moving ones: GL draws the moving members' samples with their window depth,
        and the still ones' come from their kept :class:`SampleRaster` (made now if need be), the
        nearer winning each sample.  None where that does not apply (the still members'
        rectangle over :data:`GROUP_RASTER_MAX_PIXELS`, or no ordered supersampling)."""
        if not self._ordered:
            return None
        srect = _union([boxes[i][0] for i in still])
        if (srect[2] - srect[0]) * (srect[3] - srect[1]) > GROUP_RASTER_MAX_PIXELS:
            return None
        key = ("still", which, view_key, srect, tuple(placed[i] for i in still))
        still_objects = [objects[i].object for i in still]
        raster = self._kept(key, still_objects)
        if raster is None:
            meshes = [geometry[i] for i in still]
            exploded_meshes, exploded_values, corners = group_raster.exploded(meshes)
            exploded_values = [np.concatenate([v, group_raster.vertex_depth(m.vertices, pose)[:, None]], axis=1)
                               for v, m in zip(exploded_values, exploded_meshes)]
            samples, hit = self._draw(which, exploded_meshes, pose, intrinsics, srect, exploded_values,
                                      near, far, [cull[i] for i in still], samples=True)
            raster = group_raster.sample_raster(samples, hit, corners, sum(len(m.vertices) for m in meshes))
            self._keep(key, still_objects, raster)
        moving = [i for i in members if i not in still]
        mrect = _union([boxes[i][0] for i in moving])        # their own rectangle: llvmpipe's cost is pixels
        # the window depth in the coverage slot: a depth value of their own would take a second attachment
        samples, window = self._draw(which, [geometry[i] for i in moving], pose, intrinsics, mrect,
                                     [values[i] for i in moving], near, far, [cull[i] for i in moving],
                                     capacity=capacity, samples=True, window_depth=True)
        gx0, gy0, gx1, gy1 = grect
        return group_raster.composite((2 * (gx1 - gx0), 2 * (gy1 - gy0)), samples, window, (near, far),
                                      (2 * (mrect[0] - gx0), 2 * (mrect[1] - gy0)), raster,
                                      (2 * (srect[0] - gx0), 2 * (srect[1] - gy0)),
                                      np.concatenate([values[i] for i in still]))

"""Real-time layer rendering of one placed object (paper 3.3, Eq. 7-12; SPEC 1-3).

Per frame, for an object with precomputed transfer (:mod:`renderer.prt`), a
placement (:mod:`renderer.placement`), the photo's camera and the world
lighting ``c`` (9 SH coefficients, SPEC section 1):

* full resolution (W x H): the colour ``C`` (straight, not premultiplied)
  ``albedo ∘ Σ_i c_obj,i (T_i + ρ T^b_i)`` per vertex, ``c_obj`` the
  lighting in the object frame, ``T^b`` the floor-bounce transfer
  (:func:`renderer.prt.floor_bounce_transfer`: light the floor sends back
  up to the object, its shadow included) and ρ the floor's albedo
  (``bounce_albedo``, by default the reference floor's 0.5; 0 gives the
  direct light alone); with ``floor_bounce="mirror"`` (a floor known to be
  a mirror or glossy) ``T^b`` is replaced by the mirror-bounce transfer
  ``T^m`` (below), which brings the object's clear-sky brightness on those
  floors from 0.68–0.84 of Mitsuba's to 0.76–0.94; and the anti-aliased alpha ``A``.  With an RGB
  lighting ``c_rgb`` (9 x 3, column k = channel R, G, B) the colour layer
  alone is lit per channel, ``C_k = albedo_k Σ_i c_rgb,obj,ik (T_i + ρ T^b_i)``;
  every other layer (alpha, shadow, mirror and glossy layers, the network
  inputs) keeps the monochrome ``c``, which should be the RGB lighting's
  Rec. 709 luminance (:func:`renderer.sh.luminance`; the networks were
  trained on monochrome lighting).  Without ``c_rgb`` the layers are those
  of ``c`` bit for bit, as before RGB lighting existed.  Only the object's screen
  rectangle is rasterised (its placed bounding box projected, padded by 2 px)
  with an off-centre pinhole, then pasted into zero layers.
* network resolution (w x h, :func:`net_size`), see
  :mod:`renderer.realtime_view` for how the grids align:

  - diffuse shadow (Eq. 11): per pixel the floor point, moved into the object
    frame and looked up in the shadow field: ``N_obj`` (9).  Layers are in
    the world SH basis: with ``c_obj = M c``, ``N_obj·c_obj = (Mᵀ N_obj)·c``,
    so ``S_diff,n^i = (Mᵀ N_obj)_i`` and ``S_diff,d^i = d_i``
    (:data:`renderer.sh.FLOOR_DENOMINATOR`) everywhere (numerator 0 off the
    floor).  ``shadow_inputs = c_i S_n^i / Σ_j c_j S_d^j`` (the shadow net's
    input, Eq. 14) and ``raw_shadow = Σ c·S_n / Σ c·S_d``.  A frame looks
    the fields up in one compiled pass on the helper thread, beside the
    draws (:mod:`renderer.shadow_kernels`: numpy's
    arithmetic, agreeing with it to float32 rounding); ``per_basis`` keeps
    numpy's lookup (:meth:`renderer.prt.ShadowField.sample`).
  - specular reference floor (albedo 0.5): the mirror image of the object
    (z -> -z, faces re-wound) is rasterised with the vertex colour times 0.5
    (the vertex colour of the direct light ``albedo ∘ Σ c_obj,i T_i``,
    without the diffuse floor bounce: the mirror floor sends no diffuse
    light, and the dataset's foreground pass, whose reflection layers the
    reflection net is trained on, has none either);
    with ``mirror_light="floor"`` (for a floor known to be specular) the
    vertex colour is ``albedo ∘ Σ c_obj,i (T_i + 0.5 T^m_i)``, ``T^m`` the
    mirror-bounce transfer (:func:`renderer.prt.mirror_bounce_transfer`:
    the rays below the horizon that reach the floor and, reflected, leave
    free bring ``0.5 L(reflect_z ω)``; a reflected ray that meets the object
    again brings nothing, first order), the light that the path tracer's
    mirror and glossy floors send up to the underside and lower sides they
    show (on the glossy floor the mirror's sky too: its GGX blur of the
    order-3 SH sky is left out); one more (N, 9)
    product per vertex and frame.  It takes the ring's reflection from
    0.3–0.8 of Mitsuba's to 0.5–1.3 (docs/lighting.md).
    Its coverage is ``m``.  The real object hides it where it is in front: in
    the image the real object can only ever be in front of the mirror image
    (it is above the floor, the mirror image below), so its hiding is the
    factor ``1 - A`` with ``A`` the full-resolution alpha area-averaged onto
    the network grid.  This is exact per sample wherever a network pixel is
    entirely covered or uncovered, needs no second rasterisation of the
    object, and keeps the unoccluded mirror image for the glossy floor.
    ``Rspec = 0.5 C_mirror m (1 - A)``, ``SspecB = 0.5 L(ω_r) m (1 - A)`` with
    ``ω_r`` the camera ray reflected in the floor (Eq. 12: the background
    radiance that the mirror image blocks).
  - glossy reference floor: :mod:`renderer.glossy` (GGX α =
    :data:`renderer.glossy.GLOSSY_ALPHA`, albedo 0.5) blurs the unoccluded
    mirror layers by the lobe's footprint, then applies ``(1 - A)`` and the
    floor mask.
  - reflection-net inputs (Eq. 16): ``Rglossy − SglossyB`` and
    ``Rspec − SspecB`` (the monochrome S∘B subtracted from every channel).

With ``per_basis=True`` every layer is also produced under each basis
lighting ``Y_i`` (world basis, index ``l(l+1)+m``) and the combined layers
are their sums ``Σ c_i X^i`` (:func:`renderer.compositing.relight`); without
it the combined layers are rendered directly (3 channels instead of 27).

GL: one :class:`LayerRenderer` owns its float rasterisers
(:class:`renderer.gl_float.VertexDataRenderer`) in the process's shared EGL
context; use it on the thread that made the first GL call.  It also owns one
helper thread: while the GL thread draws the colour and shadow layers, the
helper blurs the mirror image into the glossy layers and then makes the
full-size colour and alpha layers from the colour draw (numpy and OpenCV
release the GIL in their loops, ctypes around the GL calls).  The numbers
are the same as in one thread.

Size: the module notes are a third of it; the rest is one frame's renderer, whose parts (values, view, layers) are in their own modules.
"""
from __future__ import annotations

import time
from concurrent import futures
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pyrender

from . import glossy
from .camera import PhotoCamera
from .compositing import relight
from .errors import InputError
from .frame_buffers import FRAMES
from .gl_float import BUFFER_QUANTUM, GLOwner, VertexDataRenderer, buffer_size
from .group_draws import GroupDraws
from .layer_support import mark_support
from .multi_object import PlacedObject, check_scene, floor_numerator
from .placement import Placement
from .realtime_layers import FLOOR_ALBEDO, RenderedLayers, raw_composite, upsample
from .realtime_object import PreparedObject, _Geometry, prepare_object
from .realtime_view import NET_SHORT_SIDE, View, make_view, net_size, screen_rect
from .real_boxes import box_shadow_layers, scene_problems, split_scene
from .shadow_kernels import floor_shadow_sum
from .sh import FLOOR_DENOMINATOR, SH_COUNT

#: Default albedo of the Lambertian floor whose bounce lights the colour
#: layer (the reference floor's, SPEC section 1).
BOUNCE_ALBEDO = FLOOR_ALBEDO

__all__ = [
    "BOUNCE_ALBEDO",
    "FLOOR_ALBEDO",
    "SUPERSAMPLING",
    "LayerRenderer",
    "PreparedObject",
    "RenderedLayers",
    "net_size",
    "prepare_object",
    "raw_composite",
    "upsample",
]

#: Anti-aliasing of the rasterised layers: "ordered" draws once into a
#: buffer of twice the size and averages 2 x 2 blocks (4 samples per pixel,
#: one pass over the geometry); "rotated" uses gl_float's 4 rotated-grid
#: samples (4 passes, better on near-axis edges, slower when geometry-bound).
SUPERSAMPLING = "ordered"
#: Timing groups of :meth:`LayerRenderer.render` measured on its helper thread
#: (they overlap the GL thread's groups).
HELPER_TIMINGS = ("floor_shadows", "glossy", "colour_layers")
#: Margin of the rasterised rectangles, px.
RECT_PAD = 2

from .realtime_values import (MIRROR_LIGHTS, _ObjectPart, _check_bounce_albedo, _check_lighting,  # noqa: E402,F401
                              _check_floor_bounce, _check_lighting_rgb, _check_mirror_light,
                              _object_values, _placed_geometry, _rgb_vertex_values, _scaled, _vertex_values,
                              sh_yaw_rotation)


def _box_rect(view: View, corners_world: np.ndarray, net: bool):
    """Screen rectangle of world points on the full or network grid, and depths."""
    pix, depth = view.world_to_pixel(corners_world)
    w, h = view.width, view.height
    if net:
        pix, w, h = view.to_net_pixels(pix), view.net_width, view.net_height
    return screen_rect(pix, depth, w, h, pad=RECT_PAD), depth


def _paste(shape, rect, values) -> np.ndarray:
    """``values`` in the rectangle ``rect`` (x0, y0, x1, y1) of a float32 array of zeros of ``shape``
    (a full-frame one from :data:`renderer.frame_buffers.FRAMES`: mark its support once made)."""
    if rect is None:
        return FRAMES.zeros(shape)
    x0, y0, x1, y1 = rect
    out = FRAMES.zeros(shape, filled=(y0, y1, x0, x1))
    out[y0:y1, x0:x1] = values
    return out


class LayerRenderer(GLOwner):
    """Renders :class:`RenderedLayers` frame after frame, reusing GL buffers and views.

    Use as a context manager or call :meth:`delete` to free the GL objects.
    """

    def __init__(self):
        from .blas_threads import limit_blas_threads
        limit_blas_threads()      # numpy's OpenBLAS threads slow a frame down (renderer/__init__.py)
        samples = 1 if SUPERSAMPLING == "ordered" else 4
        self._renderers = {"full": VertexDataRenderer(BUFFER_QUANTUM, BUFFER_QUANTUM, samples),
                           "net": VertexDataRenderer(BUFFER_QUANTUM, BUFFER_QUANTUM, samples)}
        self._pool = None       # the helper thread (numpy work beside the GL draws)
        self._groups = GroupDraws(self._draw, ordered=SUPERSAMPLING == "ordered")   # several objects' draws
        self._reflected = None
        self._view: View | None = None

    # -------------------------------------------------------------- public
    def view(self, camera: PhotoCamera, width: int, height: int, short_side: int = NET_SHORT_SIDE) -> View:
        """The camera-dependent data for this camera and size (cached)."""
        key = (_camera_key(camera), int(width), int(height), net_size(width, height, short_side))
        if self._view is None or self._view_key != key:
            self._view = make_view(camera, width, height, short_side)
            self._view_key = key
            v = self._view
            self._lobe = glossy.LobeGeometry.from_view_arrays(v.floor_points, v.on_floor, v.position, v.rays,
                                                              *v.net_intrinsics[:2])
        return self._view

    def render(self, obj: PreparedObject, placement: Placement, camera: PhotoCamera, c,
               width: int, height: int, **options) -> RenderedLayers:
        """Render every real-time layer of ``obj`` placed in a photo: :meth:`render_scene`
        of the one object, named ``"object"``."""
        return self.render_scene((PlacedObject("object", obj, placement),), camera, c, width, height, **options)

    def render_scene(self, objects, camera: PhotoCamera, c,
                     width: int, height: int, *, short_side: int = NET_SHORT_SIDE,
                     per_basis: bool = False, bounce_albedo: float = BOUNCE_ALBEDO,
                     c_rgb=None, mutual_shadows: bool = True, mirror_light: str = "direct",
                     floor_bounce: str = "lambertian", object_masks: bool = True) -> RenderedLayers:
        """Render every real-time layer of several objects placed in a photo.

        One object renders in its own frame; several are drawn together in the
        world frame (they hide each other and each other's reflections by the
        depth test), each one's vertex light loses what the others block
        (:func:`renderer.multi_object.occlusion_transfer`) and their floor
        shadows add (see :mod:`renderer.multi_object`).

        Parameters
        ----------
        objects : sequence of PlacedObject and RealBox
            The objects (1 to :data:`renderer.multi_object.MAX_OBJECTS`), each
            with its name (its mask layer is ``mask_<name>``), prepared object
            and placement (position (mm), yaw (degrees), scale on the floor);
            and any real boxes of the photo (:class:`renderer.real_boxes.RealBox`:
            never drawn; they hide the objects behind them and the floor, take
            the objects' shadows and shadow the objects).
        camera : PhotoCamera
            The photo's camera.
        c : (9,) float
            World-frame monochrome SH lighting (not clamped): every layer but
            the colour layer when ``c_rgb`` is given, all of them otherwise.
        width, height : int
            Photo size in pixels.
        short_side : int
            Short side of the network grid, px.
        per_basis : bool
            Also return the per-basis layers (``RenderedLayers.basis``).
        bounce_albedo : float
            Albedo ρ in [0, 1] of the Lambertian floor whose bounce lights the
            colour layer: ``C = albedo ∘ Σ c_obj,i (T_i + ρ T^b_i)``; 0 leaves
            the direct light alone.  The mirror and glossy layers are not
            affected.
        c_rgb : (9, 3) float, optional
            World-frame RGB SH lighting of the colour layer ``C`` (row i =
            l(l+1)+m, column k = linear R, G, B; not clamped):
            ``C_k = albedo_k Σ_i c_rgb,obj,ik (T_i + ρ T^b_i)``.  The other
            layers keep ``c`` (pass the luminance of ``c_rgb``, SPEC section
            1).  None (default): ``C`` is lit by ``c``, bit for bit the
            monochrome render; three equal columns ``c`` give the same floats.
            The per-basis ``C`` slices do not depend on the lighting; with
            ``per_basis`` the combined ``C`` is ``Σ_i C^i ∘ c_rgb,i``.
        mutual_shadows : bool
            Several objects: each object's vertex light loses what the others
            block (default); False leaves every object lit as if alone (their
            floor shadows still add, and they still hide each other).
        mirror_light : {"direct", "floor"}
            The mirror image's vertex light (so ``Rspec``, ``Rglossy`` and the
            reflection-net inputs): ``"direct"`` (default) the direct light
            alone, as the dataset's foreground pass; ``"floor"`` adds the light
            the specular reference floor (reflectance 0.5) sends up to the
            object, ``0.5 Σ c_obj,i T^m_i``
            (:func:`renderer.prt.mirror_bounce_transfer`), what lights the
            underside that the floor shows (see the module notes).
        object_masks : bool
            Several objects: also draw each one's coverage (``object_masks``,
            :meth:`RenderedLayers.mask_layers`; default).  False leaves them out
            (None): the colour pass then carries the colour alone (a second
            colour attachment less: a third of a three-object draw), as a drag
            frame that shows only the composite wants.
        floor_bounce : {"lambertian", "mirror"}
            The colour layer's floor bounce: ``"lambertian"`` (default)
            ``ρ T^b``, the Lambertian floor's; ``"mirror"`` ``ρ T^m``, a
            mirror's (:func:`renderer.prt.mirror_bounce_transfer`; also the
            better one on the glossy reference floor), ρ = ``bounce_albedo``.

        Returns
        -------
        RenderedLayers
            ``lighting`` is ``c``, ``lighting_rgb`` ``c_rgb`` (or None);
            ``object_names`` the objects' names, ``object_masks`` (H, W, K)
            their coverage when there are several (None for one: its mask is
            ``alpha``).

        Raises
        ------
        InputError
            Bad lighting, placement, camera or size; the floor not visible;
            the object behind the camera or entirely outside the photo; a
            lighting that gives the floor no light (``Σ c·d <= 0``); a
            ``bounce_albedo`` outside [0, 1]; ``c_rgb`` not 9 x 3 finite
            numbers; no object, too many, or two of one name; an unknown
            ``mirror_light`` or ``floor_bounce``.
        """
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        c = _check_lighting(c)
        c_rgb = _check_lighting_rgb(c_rgb)
        rho = _check_bounce_albedo(bounce_albedo)
        mirror_rho = FLOOR_ALBEDO if _check_mirror_light(mirror_light) == "floor" else 0.0
        mirror_bounce = _check_floor_bounce(floor_bounce) == "mirror"
        objects, boxes = split_scene(objects)
        objects = check_scene(objects)
        camera.validate()
        den = float(FLOOR_DENOMINATOR @ c)
        if not den > 0.0:
            raise InputError(f"the lighting gives the floor no light (Σ c·d = {den:.6g} <= 0)")
        view = self.view(camera, width, height, short_side)
        box_notes = scene_problems(boxes, objects, view.position) if boxes else []
        # Several objects, or one set on another: drawn in the world frame.
        several = len(objects) > 1 or any(o.placement.z_mm != 0.0 for o in objects) or bool(boxes)
        corners = np.concatenate([o.placement.object_to_world_points(o.object.box_corners) for o in objects])
        mirror_corners = corners * np.array([1.0, 1.0, -1.0])
        rect, depth = _box_rect(view, corners, net=False)
        if rect is None:
            what = "the object is" if not several else "every object is"
            if np.all(depth <= 0):
                raise InputError(f"{what} behind the camera")
            raise InputError(f"{what} entirely outside the photo")
        mrect, mdepth = _box_rect(view, mirror_corners, net=True)
        all_depth = np.concatenate([depth, mdepth])
        near = max(1.0, 0.5 * float(all_depth[all_depth > 0].min()))
        far = 2.0 * float(all_depth.max()) + 10.0
        light = np.eye(SH_COUNT) if per_basis else c[:, None]                      # (9, B)
        nb = light.shape[1]
        grounded = [o for o in objects if o.placement.z_mm == 0.0]
        parts = [_object_values(o, objects, k, light, c_rgb, rho, per_basis, several, mutual_shadows, mirror_rho,
                                mirror_bounce, occluders=boxes) for k, o in enumerate(objects)]
        if several:     # world-frame geometry, drawn together; one-hot mask channels
            pose = view.pose
            geometry = [p.geometry for p in parts]
            # per mesh: a closed object's back faces are culled, an open one's drawn (the real
            # boxes' as before: culled when every object is closed)
            cull = [o.object.closed for o in objects] + [all(o.object.closed for o in objects)] * len(boxes)
            # the real boxes: no colour, and one more channel, their coverage (taken off alpha)
            mask_channels = len(objects) if object_masks else 0
            channels = mask_channels + (1 if boxes else 0)
            eye = np.zeros((len(objects) + 1, channels), np.float32)    # rows: the objects, then the boxes
            eye[:mask_channels, :mask_channels] = np.eye(mask_channels, dtype=np.float32)
            if boxes:
                eye[len(objects), -1] = 1.0
            values = [np.concatenate([p.values, np.broadcast_to(eye[k], (len(p.values), channels))], axis=1)
                      for k, p in enumerate(parts)]
            for b in boxes:
                v, f = b.world_triangles()
                geometry.append(_Geometry(v, f))
                values.append(np.concatenate([np.zeros((len(v), parts[0].values.shape[1]), np.float32),
                                              np.broadcast_to(eye[len(objects)], (len(v), channels))], axis=1))
        else:
            obj, placement = objects[0].object, objects[0].placement
            pose = placement.world_to_object() @ view.pose      # object-frame "camera pose"
            geometry, cull, values = obj.geometry, obj.closed, parts[0].values
        timings["setup"] = _ms(t_start)

        h, w = view.net_height, view.net_width
        # ---- specular reference floor, unoccluded (the glossy blur needs it first)
        t = time.perf_counter()
        if mrect is not None:
            mirror = [p.mirror_geometry for p in parts] if several else parts[0].mirror_geometry
            mirror_values = [p.mirror_values for p in parts] if several else parts[0].mirror_values
            mirror_cull = [p.mirror_closed for p in parts] if several else parts[0].mirror_closed
            if several:
                mprem, mcov = self._draw_apart("net", mirror, _scaled(mirror_values, FLOOR_ALBEDO), objects,
                                               view, pose, mrect, near, far, mirror_cull)
            else:
                mprem, mcov = self._draw("net", mirror, pose, view.net_intrinsics, mrect,
                                         _scaled(mirror_values, FLOOR_ALBEDO), near, far, mirror_cull)
        else:
            mprem, mcov = None, None
        rspec_open = _paste((h, w, 3 * nb), mrect, mprem)
        m_open = _paste((h, w), mrect, mcov)
        sspec_open = (self._reflected_light(view, light) * m_open[..., None]).astype(np.float32)  # (h, w, B)
        timings["specular"] = _ms(t)

        shadow_job = glossy_job = colour_job = None
        try:
            # ---- the floor shadows, then the glossy reference floor: on the helper thread while
            # this one draws (the shadows need nothing drawn; submitted now rather than first,
            # they leave both cores to open3d's casts of the vertex light)
            if grounded and not per_basis:
                shadow_job = self._helper().submit(_floor_shadows, [
                    (o.object.prt.shadow, o.placement.world_to_object(), sh_yaw_rotation(o.placement.yaw_deg),
                     self._field_square(o.object, o.placement, view)[1]) for o in grounded],
                    view.floor_points, view.on_floor, c, den)
            if mrect is not None:
                centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
                glossy_job = self._helper().submit(_glossy_open, np.concatenate([rspec_open, sspec_open], axis=-1),
                                                   self._lobe, mrect, centre)

            # ---- full resolution: colour and alpha (and the objects' masks)
            t = time.perf_counter()
            if several and not boxes:
                prem, cov = self._draw_apart("full", geometry, values, objects, view, pose, rect, near, far, cull)
            else:
                prem, cov = self._draw("full", geometry, pose, view.intrinsics, rect, values, near, far, cull)
            masks_prem = None
            if several:
                if mask_channels:
                    masks_prem = np.ascontiguousarray(prem[..., 3 * nb:3 * nb + mask_channels])
                if boxes:       # what the real boxes hide is not the objects' (multiples of 1/4: exact)
                    cov = np.maximum(cov - prem[..., 3 * nb + mask_channels], np.float32(0.0))
                if prem.shape[-1] != 3 * nb:
                    prem = np.ascontiguousarray(prem[..., :3 * nb])
            colour_job = self._helper().submit(_colour_layers, prem, cov, rect, view,
                                               c if c_rgb is None else c_rgb, nb, per_basis)
            timings["colour"] = _ms(t)

            # ---- diffuse shadow: the objects' numerators add
            t = time.perf_counter()
            n_world = sdiffn = None
            raised = [floor_numerator(o, view.floor_points, view.on_floor) for o in objects
                      if o.placement.z_mm != 0.0]                                   # (h, w, 9) each
            if per_basis:
                n_world = sum((self._shadow_numerator(o.object, o.placement, view, sh_yaw_rotation(o.placement.yaw_deg))
                               for o in grounded), np.zeros((h, w, SH_COUNT), np.float32)) + sum(raised)
                shadow_inputs = n_world * (c / den).astype(np.float32)
                raw_shadow = (n_world @ (c / den).astype(np.float32))[..., None]
            else:
                shadow_inputs = raw_shadow = sdiffn = None
                cf = c.astype(np.float32)
                layers_k = []
                if shadow_job is not None:
                    *grounded_layers, timings["floor_shadows"] = shadow_job.result()
                    layers_k.append(grounded_layers)
                layers_k += [(n_k * (cf / np.float32(den)), (n_k @ (cf / np.float32(den)))[..., None],
                              (n_k @ cf)[..., None]) for n_k in raised]
                for si_k, raw_k, num_k in layers_k:
                    if sdiffn is None:
                        shadow_inputs, raw_shadow, sdiffn = si_k, raw_k, num_k
                    else:
                        shadow_inputs += si_k
                        raw_shadow += raw_k
                        sdiffn += num_k
            boxed = None
            if boxes:
                shadow_inputs, raw_shadow, sdiffn, n_world, boxed = box_shadow_layers(
                    boxes, objects, view, c, den, shadow_inputs, raw_shadow, sdiffn, n_world)
            if several:     # overlapping shadows over-count: never darker than no light at all
                np.minimum(raw_shadow, np.float32(1.0), out=raw_shadow)
            timings["shadow"] = _ms(t)
        except BaseException:   # let the helper finish with this frame's arrays first
            futures.wait([job for job in (shadow_job, glossy_job, colour_job) if job is not None])
            raise
        t = time.perf_counter()
        blurred, glossy_ms = glossy_job.result() if glossy_job is not None else (None, 0.0)
        colour, colour_b, alpha, visible, colour_ms = colour_job.result()
        masks = None
        if masks_prem is not None:      # several objects, their masks drawn
            masks = mark_support(_paste((view.height, view.width, len(objects)), rect, np.clip(masks_prem, 0.0, 1.0)),
                                 (rect[1], rect[3], rect[0], rect[2]))
        timings["helper_wait"] = _ms(t)

        # ---- occlusion by the objects (and the floor the real boxes hide)
        t = time.perf_counter()
        if boxed is not None:
            visible = visible * (1.0 - boxed.coverage)[..., None]
        rspec_b = rspec_open * visible
        sspec_b = sspec_open * visible
        mirror_coverage = (m_open[..., None] * visible).astype(np.float32)
        if blurred is None:
            blurred = np.zeros((h, w, 4 * nb), np.float32)
        else:
            blurred *= visible * view.on_floor[..., None]
        if nb == 1:     # contiguous copies at once (strided views cost 10x as much later)
            planes = cv2.split(blurred)
            rglossy_b, sglossy_b = cv2.merge(planes[:3]), planes[3][..., None]
        else:
            rglossy_b, sglossy_b = blurred[..., :3 * nb], blurred[..., 3 * nb:]
        timings["occlusion"] = _ms(t)
        timings["glossy"] = glossy_ms
        timings["colour_layers"] = colour_ms

        # ---- assemble
        t = time.perf_counter()
        basis = None
        if per_basis:
            basis = {"C": colour_b,
                     "Rspec": _split(rspec_b, 3), "Rglossy": _split(rglossy_b, 3),
                     "SspecB": _split(sspec_b, 1), "SglossyB": _split(sglossy_b, 1),
                     "Sdiffn": _split(n_world, 1),
                     "Sdiffd": np.broadcast_to(FLOOR_DENOMINATOR.astype(np.float32)[:, None, None, None],
                                               (SH_COUNT, h, w, 1)).copy() if boxed is None
                     else _split(boxed.denominators, 1)}
            cf = c.astype(np.float32)
            rspec, rglossy = relight(basis["Rspec"], cf), relight(basis["Rglossy"], cf)
            sspec, sglossy = relight(basis["SspecB"], cf), relight(basis["SglossyB"], cf)
        else:
            rspec, rglossy, sspec, sglossy = rspec_b, rglossy_b, sspec_b, sglossy_b
        out = RenderedLayers(
            width=view.width, height=view.height, net_width=w, net_height=h, lighting=c.copy(),
            lighting_rgb=None if c_rgb is None else c_rgb.copy(),
            camera=camera, placement=objects[0].placement, bounce_albedo=rho,
            colour=colour.astype(np.float32, copy=False), alpha=alpha,
            shadow_inputs=shadow_inputs, raw_shadow=raw_shadow,
            sdiffn=(n_world @ c.astype(np.float32))[..., None].astype(np.float32) if sdiffn is None else sdiffn,
            sdiffd=np.full((h, w, 1), den, np.float32) if boxed is None else boxed.den,
            rspec=_contiguous32(rspec), mirror_coverage=mirror_coverage,
            sspecB=_contiguous32(sspec), rglossy=_contiguous32(rglossy), sglossyB=_contiguous32(sglossy),
            refl_spec_input=_minus_mono(rspec, sspec), refl_glossy_input=_minus_mono(rglossy, sglossy),
            basis=basis, timings=timings, notes=box_notes,
            object_names=tuple(o.name for o in objects),
            placements=tuple(o.placement for o in objects), object_masks=masks)
        timings["assemble"] = _ms(t)
        timings["total"] = _ms(t_start)
        return out

    def _reflected_light(self, view: View, light: np.ndarray) -> np.ndarray:
        """``0.5 L(ω_r)`` (h, w, B) float32: the background the mirror image hides, per pixel
        (kept while the camera and the lighting stay, as during a drag)."""
        key = (self._view_key, light.shape, light.tobytes())     # view is self._view, made for that key
        if self._reflected is None or self._reflected[0] != key:
            self._reflected = (key, FLOOR_ALBEDO * (view.reflected_basis @ light.astype(np.float32)))
        return self._reflected[1]

    def delete(self) -> None:
        """Free the GL objects (the shared EGL context stays) and stop the helper thread."""
        for r in self._renderers.values():
            r.delete()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _helper(self) -> ThreadPoolExecutor:
        """One thread for the work of :data:`HELPER_TIMINGS` (the floor shadows, the glossy blur,
        the colour layers), so that it overlaps the vertex light and the GL draws (GL stays on this
        thread); the compiled kernels, numpy and OpenCV release the GIL in their loops, ctypes
        around the GL calls."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="neucomp-render-helper")
        return self._pool

    # ------------------------------------------------------------- helpers
    def _draw(self, which: str, geometry: _Geometry, pose, intrinsics, rect, values, near, far, cull,
              capacity: tuple[int, int] | None = None, samples: bool = False, window_depth: bool = False):
        """Rasterise ``values`` in the image rectangle ``rect`` of a camera with ``intrinsics``.

        ``capacity`` (w, h): the largest rectangle of this frame's draws (the buffers are sized
        for it, not resized between them).  Returns premultiplied values (rh, rw, K) and
        coverage (rh, rw) of the rectangle; with ``samples`` (ordered supersampling only) its
        2 x 2 samples a pixel instead, not averaged: (2 rh, 2 rw, K) and (2 rh, 2 rw), the
        latter each sample's window depth with ``window_depth``.
        """
        fx, fy, cx, cy = intrinsics
        x0, y0, x1, y1 = rect
        rw, rh = x1 - x0, y1 - y0
        f = 2 if SUPERSAMPLING == "ordered" else 1
        r = self._renderers[which]
        cw, ch = capacity or (rw, rh)
        bw, bh = buffer_size(cw * f, ch * f, (r.width, r.height))   # a moving object keeps its buffers
        if (r.width, r.height) != (bw, bh):
            r.resize(bw, bh)
        cam = pyrender.IntrinsicsCamera(f * fx, f * fy, f * (cx - x0), f * (cy - y0), znear=near, zfar=far)
        return r.render(geometry, pose, cam, values, cull_back_faces=cull, region=(rw * f, rh * f),
                        downsample=1 if samples else f, window_depth=window_depth)

    def _draw_apart(self, which: str, geometry: list, values: list, objects, view: View, pose, rect, near, far,
                    cull):
        """The full-resolution draw (``which`` "full") or the mirror image's on the network grid
        ("net") of several objects in ``rect`` (their union), by groups apart on screen, still
        ones without GL (:class:`renderer.group_draws.GroupDraws`).  Premultiplied values
        (rh, rw, K) and coverage (rh, rw) of ``rect``, as :meth:`_draw`."""
        net = which == "net"
        flip = np.array([1.0, 1.0, -1.0]) if net else np.ones(3)
        boxes = [_box_rect(view, o.placement.object_to_world_points(o.object.box_corners) * flip, net=net)
                 for o in objects]
        return self._groups.draw(which, geometry, values, objects, boxes, self._view_key, pose,
                                 view.net_intrinsics if net else view.intrinsics, rect, cull)

    @staticmethod
    def _field_square(obj: PreparedObject, placement: Placement, view: View):
        """The floor square the shadow field covers (4, 3) (object frame, mm) and its network-grid rectangle."""
        field_ = obj.prt.shadow
        gy, gx = field_.shape
        lo = field_.origin_xy - field_.cell_mm           # the field fades to 0 one cell out
        hi = field_.origin_xy + field_.cell_mm * np.array([gx, gy])
        square = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        rect, _ = _box_rect(view, placement.object_to_world_points(square), net=True)
        return square, rect

    @classmethod
    def _shadow_numerator(cls, obj: PreparedObject, placement: Placement, view: View,
                          m_rot: np.ndarray) -> np.ndarray:
        """World-basis numerators ``Mᵀ N_obj`` (h, w, 9) float32, 0 off the floor and the field."""
        h, w = view.net_height, view.net_width
        field_ = obj.prt.shadow
        _, rect = cls._field_square(obj, placement, view)
        out = np.zeros((h, w, SH_COUNT), np.float32)
        if rect is None:
            return out
        x0, y0, x1, y1 = rect
        on = view.on_floor[y0:y1, x0:x1]
        if not np.any(on):
            return out
        pts = placement.world_to_object_points(view.floor_points[y0:y1, x0:x1])
        n_obj = field_.sample(pts[..., :2]) * on[..., None]
        out[y0:y1, x0:x1] = n_obj @ m_rot.astype(np.float32)
        return out


def _floor_shadows(items, floor_points, on_floor, c, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """:func:`renderer.shadow_kernels.floor_shadow_sum` and its milliseconds (on the helper thread)."""
    t = time.perf_counter()
    return (*floor_shadow_sum(items, floor_points, on_floor, c, den), _ms(t))


def _glossy_open(mirror: np.ndarray, lobe: glossy.LobeGeometry, mrect, centre) -> tuple[np.ndarray, float]:
    """The unoccluded mirror layers (h, w, K) blurred into glossy ones (:mod:`renderer.glossy`),
    and the milliseconds it took.  Pure numpy: runs on the renderer's helper thread."""
    t = time.perf_counter()
    kx, ky = lobe.scales(centre)
    return glossy.glossy_blur(mirror, kx, ky, rect=mrect), _ms(t)


def _colour_layers(prem: np.ndarray, cov: np.ndarray, rect, view: View, c: np.ndarray, nb: int,
                   per_basis: bool):
    """The full-size colour layers from the rectangle's draw (premultiplied (rh, rw, 3B) and
    coverage (rh, rw)): straight colour (H, W, 3), its basis slices (B, H, W, 3) with
    ``per_basis`` (else the colour itself), alpha (H, W, 1), the network-grid visibility
    ``1 - A`` (h, w, 1) of the mirror image, and the milliseconds it took.  ``c`` is the
    colour layer's lighting, (9,) or (9, 3) (it relights the basis slices with ``per_basis``).
    Pure numpy: runs on the renderer's helper thread."""
    t = time.perf_counter()
    x0, y0, x1, y1 = rect
    if per_basis:   # relight only the rectangle; the rest is 0
        slices = _straight(prem, cov).reshape(y1 - y0, x1 - x0, nb, 3).transpose(2, 0, 1, 3)
        colour_b = np.zeros((nb, view.height, view.width, 3), np.float32)
        colour_b[:, y0:y1, x0:x1] = slices
        colour = _paste((view.height, view.width, 3), rect, relight(slices, c.astype(np.float32)))
    else:       # divided straight into the frame
        colour = colour_b = FRAMES.zeros((view.height, view.width, 3), filled=(y0, y1, x0, x1))
        _straight(prem, cov, out=colour[y0:y1, x0:x1])
    alpha = _paste((view.height, view.width, 1), rect, cov[..., None])
    for layer in (colour, alpha):   # zero outside the drawn rectangle (renderer.layer_support)
        mark_support(layer, (y0, y1, x0, x1))
    hidden = view.downsample_area(cov, rect)           # A on the network grid
    # Float32 area sums miss 0 and 1 by rounding: snap them, so that fully
    # covered network pixels hide the mirror image exactly.
    hidden[hidden > 1.0 - 1e-5] = 1.0
    hidden[hidden < 1e-5] = 0.0
    return colour, colour_b, alpha, (1.0 - hidden)[..., None], _ms(t)


def _straight(prem: np.ndarray, cov: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Straight colour ``prem / cov`` where ``cov > 0``, 0 elsewhere: (h, w, K) float32.

    Where ``cov`` is 0 no sample was drawn, so ``prem`` is 0 too and is divided
    by 1.  The divisor is repeated over the channels first (``cv2.merge``):
    numpy's broadcast over a short innermost axis, or a masked divide, runs
    10x slower (11 ms for an object filling half the photo).  ``out``: an (h, w, K)
    float32 view to write it into (a frame's rectangle, rows apart), returned.
    """
    den = np.where(cov > 0, cov, np.float32(1.0)).astype(np.float32, copy=False)
    k = prem.shape[-1]
    if k <= 4:
        got = cv2.divide(np.ascontiguousarray(prem), cv2.merge([den] * k), dst=out)
        if out is None:
            return got.reshape(prem.shape)
        if not np.shares_memory(got, out):        # written in place as a rule; a copy if cv2 declines
            out[...] = got.reshape(out.shape)
        return out
    if out is None:
        return prem / den[..., None]
    np.divide(prem, den[..., None], out=out)
    return out


def _contiguous32(a: np.ndarray) -> np.ndarray:
    """``a`` as C-contiguous float32, a copy only when it is not already."""
    return np.ascontiguousarray(a, dtype=np.float32)


def _minus_mono(rgb: np.ndarray, mono: np.ndarray) -> np.ndarray:
    """``rgb - mono`` for (h, w, 3) and (h, w, 1) float32 as a new (h, w, 3) array.

    The same floats as numpy's broadcast, which loops over the innermost axis
    of length 3 several times slower than a subtraction of two (h, w, 3) arrays.
    """
    if rgb.ndim == 3 and rgb.shape[2] == 3 and mono.shape == rgb.shape[:2] + (1,):
        plane = np.ascontiguousarray(mono[..., 0], np.float32)
        return np.subtract(np.ascontiguousarray(rgb, np.float32), cv2.merge((plane, plane, plane)))
    return (rgb - mono).astype(np.float32)


def _split(layer: np.ndarray, channels: int) -> np.ndarray:
    """(h, w, 9·C) basis-major channels to (9, h, w, C)."""
    h, w = layer.shape[:2]
    return np.ascontiguousarray(layer.reshape(h, w, SH_COUNT, channels).transpose(2, 0, 1, 3))


def _camera_key(camera: PhotoCamera) -> tuple:
    return (float(camera.fov_y_deg), float(camera.height_mm), float(camera.pitch_deg),
            float(camera.roll_deg))


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3

"""Wavefront path tracer of the training scenes, on open3d's Embree ray casting.

Every pass traces ``spp`` camera paths per pixel in batches of about
:data:`RAYS_PER_BATCH` rays; a batch is one wavefront: all its rays are
intersected together (Embree for the objects, the floor z = 0 analytically,
:mod:`datagen.geometry`), shaded together and continued together.  numpy
moves the rays between the stages; the per-ray work (hit points, materials,
BRDF samples, per-pixel sums) is done by the compiled kernels of
:mod:`datagen.kernels` and :mod:`datagen.surface_kernels`.

Light transport
---------------
- Materials: :mod:`datagen.brdf` (GGX + Lambertian mixed by Fresnel,
  importance-sampled: the lobe by its Fresnel weight, GGX through its
  visible normals, Lambertian by the cosine).  No light sources other than
  the environment; no next-event estimation: the environment is smooth
  (order-3 SH), so BRDF sampling alone has low variance.
- The environment is evaluated where a path escapes: radiance
  ``L(ω) = Σ c_i Y_i(ω)`` (monochrome), times the path's RGB throughput.
  For per-basis layers the throughput times ``Y_i(ω)`` is accumulated into 9
  slices instead (one pass gives all of them, and ``Σ c_i layer^i`` is the
  layer under ``c`` exactly, with the same random numbers).
- Depth: a fixed maximum of ``max_bounces`` scattering events per path
  (default :data:`DEFAULT_MAX_BOUNCES` = 3), no Russian roulette; light
  that needs more bounces is missing (biased dark by at most
  ``albedo^4``-order terms).  ``max_bounces = 1`` is direct lighting.  A
  reflection on a reference floor of the FG pass counts as a scattering
  event, as the real floor's does in the ALL pass, so reflections need
  ``max_bounces ≥ 2``.
- Pixel filter: box; each camera sample is uniformly jittered in its pixel.
  The same jitter and the same first-bounce random numbers are used in all
  three passes, so the passes agree pixel by pixel up to the differences of
  their scenes.  Work that is identical between passes is done once: the
  camera rays are cast against "all" and only re-cast against "fg" / "bg"
  where an object of the other view is hit first, and a floor sample's first
  bounce (same point, same material, same random numbers in BG and ALL) is
  scattered and cast once for both passes.

Layers (P = pixel, s = camera samples of P, n = ``spp``; paper Table 1,
SPEC section 3)
------------------------------------------------------------------------------
BG pass — background objects and the floor (with its patches):

- ``B``: radiance, ``(1/n) Σ_s`` path contribution: camera → any surfaces →
  environment.

FG pass — the foreground object and a *placeholder* floor (z = 0, no
material).  A camera sample whose first hit is the object is an object
sample; one whose first hit is the floor is a floor sample at point x.
Rays that are not camera rays and hit the placeholder floor are dropped
(contribute 0).

- ``A``: fraction of object samples, ``(#object samples)/n``.
- ``C^i``: straight colour: over object samples, the path radiance under
  ``Y_i`` (object surface → object bounces → environment), divided by the
  number of object samples (0 where there is none).  ``C∘A`` is the
  premultiplied colour.
- ``Rspec^i`` (mirror of albedo 0.5): for floor samples, the ray reflected
  at x, ``ω_r``; if it hits the object, 0.5 × the path radiance under
  ``Y_i`` leaving the object towards x.  ``(1/n) Σ_floor samples``.
- ``SspecB^i``: ``(1/n) Σ_floor samples 0.5 Y_i(ω_r) [ω_r hits the object]``
  (Eq. 9 / 12: the background radiance the foreground blocks).
- ``Rglossy^i`` / ``SglossyB^i``: the same with ω drawn from the GGX lobe of
  the glossy reference floor (α = :data:`GLOSSY_ALPHA`, albedo 0.5, no
  Fresnel) by visible-normal sampling, each sample weighted by
  ``0.5 G2/G1`` (its ``f cosθ / pdf``).
- ``Sdiff,d^i``: ``(1/n) Σ_s Y_i(ω)``, ``Sdiff,n^i``:
  ``(1/n) Σ_s Y_i(ω) [ω hits the object]``, ω cosine-distributed about the
  floor normal at the floor point of sample s: x for a floor sample, and for
  an object sample the point where its camera ray meets the plane z = 0
  behind the object (so the ratio Eq. 11 is defined on every pixel that
  sees the floor plane, as in the real-time renderer, where ``Sdiff,d`` is
  the analytic :data:`renderer.sh.FLOOR_DENOMINATOR` everywhere).  Both
  are estimates of ``∫ Y_i cosθ/π (S_F) dω``, without the albedo, which
  cancels in the ratio.

ALL pass — everything.

- ``I``: radiance, as ``B``.
- ``R``: the part of ``I`` carried by paths camera → floor → foreground
  object → anything (the first hit is the floor, the second the foreground).
- ``S`` (Eq. 6): at the floor point x of each floor sample the first bounce
  ω (the same sample as the path's, drawn from the real floor material, RGB
  weight w) is used to probe the environment directly:
  ``num += lum(w) L(ω) V_B S_F``, ``den += lum(w) L(ω) V_B``, with
  ``V_B = 1`` when no background object is on the ray and ``S_F = 1`` when
  the foreground object is; ``S = num/den`` (0 where den = 0).  lum is the
  Rec. 709 luminance (S is monochrome; the floor is grey except on patches).
- ``M``: ``(1/n) Σ_floor samples (1 − α(x))``, α the GGX roughness of the
  floor material (base or patch) at x; object samples count 0.

Random numbers come from generators seeded by (render seed, stream, batch),
so a render is a function of the scene, its seed and the settings alone.

Datasets are reproduced bit for bit from their command, so the random draws
(streams, shapes, order), the order in which rays are kept and every
floating-point operation that reaches a layer (including the order of the
float64 per-pixel sums) are part of what a render is: a change that alters
any of them is a new generator version (:data:`datagen.dataset.GENERATOR_VERSION`).
Version 1.1 moved the per-ray work from float32 numpy into the float64
kernels; ``tests/test_datagen_kernels.py`` compares them with 1.0's numpy
forms, ``tests/test_datagen_rows.py`` pins the array helpers.

Size: one wavefront tracer of three passes that share their camera rays and first bounces; split, each pass would need the others' shared state passed around.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from renderer.glossy import GLOSSY_ALPHA
from renderer.sh import RGB_TO_LUMA, SH_COUNT

from . import kernels, surface_kernels
from .defaults import DEFAULT_MAX_BOUNCES
from .geometry import (
    FLOOR,
    MISS,
    OBJECT,
    SURFACE_EPSILON_MM,
    Hits,
    TraceGeometry,
    origins,
)
from .rows import take_rows

#: Albedo of the three reference floor materials (paper 3.1).
REFERENCE_ALBEDO = 0.5
#: Camera rays per wavefront batch (rounded to whole samples per pixel).
RAYS_PER_BATCH = 1 << 17

_F32 = np.float32
# An optional array argument of a kernel that is not given (a weight of 1, no
# distances, no light): the kernels read an empty array so.
_NOT_GIVEN = np.zeros(0, dtype=np.float32)
_ONE_THROUGHPUT = np.ones((1, 3), dtype=np.float32)
_LUMA = RGB_TO_LUMA.astype(np.float32)
# Random streams.
_S_CAMERA, _S_BOUNCE1, _S_BG, _S_FG, _S_FG_SDIFF, _S_FG_SPEC, _S_FG_GLOSSY, _S_ALL = range(1, 9)


def _sel(a, idx: np.ndarray):
    """Rows ``idx`` (increasing) of an array or Hits ``a``; ``a`` itself where they are all of them.

    Only for values that are read, never written to, afterwards.
    """
    if len(idx) == len(a):
        return a
    return a.take(idx) if isinstance(a, Hits) else a.take(idx, axis=0)


def _rows_of(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Rows ``idx`` of (M, 3) ``a``; of a broadcast single row (the camera's origins) without a gather."""
    return a[:len(idx)] if a.strides[0] == 0 else take_rows(a, idx)


PER_BASIS_FG = ("C", "Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd")
_FG_CHANNELS = {"C": 3, "Rspec": 3, "Rglossy": 3, "SspecB": 1, "SglossyB": 1, "Sdiffn": 1, "Sdiffd": 1}


@dataclass(frozen=True)
class RenderSettings:
    """How to render a scene.

    Attributes
    ----------
    width, height : int, image size in pixels.
    spp : int, camera paths per pixel per pass.
    max_bounces : int, scattering events per path (≥ 1).
    glossy_alpha : float, GGX α of the glossy reference floor.
    nthreads : int, Embree threads per query (0: all cores).
    """

    width: int = 128
    height: int = 128
    spp: int = 128
    max_bounces: int = DEFAULT_MAX_BOUNCES
    glossy_alpha: float = GLOSSY_ALPHA
    nthreads: int = 1

    def as_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "spp": self.spp, "max_bounces": self.max_bounces,
                "glossy_alpha": self.glossy_alpha, "reference_albedo": REFERENCE_ALBEDO,
                "rays_per_batch": RAYS_PER_BATCH}


class _Acc:
    """Per-pixel sums of several layers, float64, shape (P, K) each.

    ``add_planar`` bins values by pixel; ``add_rows`` takes values of
    camera samples ``rows`` of the current batch (sample j is pixel j % P).  Each
    value is added to its slot in the order given (the order of the
    additions is part of what makes a render reproducible bit for bit).
    """

    def __init__(self, pixels: int):
        self.p = pixels
        self.data: dict[str, np.ndarray] = {}
        self._stacks: dict[tuple, np.ndarray] = {}

    def _slot(self, name: str, k: int) -> np.ndarray:
        if name not in self.data:
            self.data[name] = np.zeros((self.p, k))
        return self.data[name]

    def stacked(self, names: tuple, k: int) -> np.ndarray:
        """(len(names), P, k) float64 whose planes are the slots of the layers ``names``.

        For kernels that add to one of several layers per value (an array of
        arrays would cost them a reference count per value).
        """
        if names not in self._stacks:
            stack = np.zeros((len(names), self.p, k))
            for name, plane in zip(names, stack):
                if name in self.data:
                    raise ValueError(f"layer {name} is already accumulated on its own")
                self.data[name] = plane
            self._stacks[names] = stack
        return self._stacks[names]

    def add_planar(self, name: str, bins: np.ndarray, cols: np.ndarray) -> None:
        """Add values given as columns, ``cols`` (k, M), to pixels ``bins`` (M,)."""
        if len(bins):
            kernels.bin_columns(self._slot(name, len(cols)), bins, np.ascontiguousarray(cols))

    def add_rows(self, name: str, n: int, rows: np.ndarray, cols: np.ndarray) -> None:
        """Add values of the camera samples ``rows`` (int indices into the n samples of the batch).

        ``cols`` is (M,) or, for k channels, (k, M) (one row per channel).
        """
        if len(rows):
            self.add_planar(name, rows % self.p, np.asarray(cols).reshape(-1, len(rows)))

    def get(self, name: str, k: int) -> np.ndarray:
        return self.data.get(name, np.zeros((self.p, k)))


@dataclass
class RayStats:
    """Counts of what a render did (for the benchmark)."""

    rays_cast: int = 0        #: nearest-hit queries sent to Embree
    occlusion_rays: int = 0   #: any-hit (occlusion) queries sent to Embree
    camera_rays: int = 0


class PathTracer:
    """Render the three passes of one scene.

    Parameters
    ----------
    scene : datagen.scene.Scene
    settings : RenderSettings
    seed : int
        Seed of the render's random numbers.
    """

    def __init__(self, scene, settings: RenderSettings, seed: int = 0):
        self.scene = scene
        self.settings = settings
        self.seed = int(seed)
        self.geom = TraceGeometry(scene.objects, scene.foreground, settings.nthreads)
        self.has_floor = scene.floor is not None
        self.pixels = settings.width * settings.height
        self.stats = RayStats()
        pose = scene.camera.pose()
        self.eye = pose[:3, 3].astype(_F32)
        self.cam_rot = pose[:3, :3].astype(_F32)
        self.focal = 0.5 * settings.height / math.tan(math.radians(scene.camera.fov_y_deg) / 2.0)
        spb = max(1, RAYS_PER_BATCH // self.pixels)
        self.batches = [(s, min(settings.spp, s + spb)) for s in range(0, settings.spp, spb)]
        self.c = np.asarray(scene.lighting.sh, dtype=np.float32)
        c = np.asarray(scene.lighting.sh, dtype=np.float64)
        # Σ c_i Y_i(x, y, z) with the constants of renderer.sh.sh_basis, collected per monomial.
        self._poly = np.array([0.282095 * c[0] - 0.315392 * c[6], 0.488603 * c[1], 0.488603 * c[2],
                               0.488603 * c[3], 1.092548 * c[4], 1.092548 * c[5], 3.0 * 0.315392 * c[6],
                               1.092548 * c[7], 0.546274 * c[8]], dtype=np.float32)
        self._tables = surface_kernels.scene_tables(scene.objects, scene.floor)
        self._sample_pixels: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------ helpers ----
    def _rng(self, stream: int, batch: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, batch])

    def _pixels_of_samples(self, samples: int) -> np.ndarray:
        """Pixel index (int64) of camera sample j = pixel j % P, for ``samples`` per pixel."""
        if samples not in self._sample_pixels:
            self._sample_pixels[samples] = np.tile(np.arange(self.pixels, dtype=np.int64), samples)
        return self._sample_pixels[samples]

    def _camera(self, b: int):
        """Camera samples of batch b: pixel index, origins and unit directions (sample j is pixel j % P).

        Pinhole: the ray through image point (col, row), jittered uniformly in
        its pixel, is ``R ((col − w/2)/f, −(row − h/2)/f, −1)``, i.e.
        ``d0 + col ex + row ey`` (:func:`datagen.kernels.camera_directions`).
        """
        s0, s1 = self.batches[b]
        n = (s1 - s0) * self.pixels
        pix = self._pixels_of_samples(s1 - s0)
        u = self._rng(_S_CAMERA, b).random((n, 2), dtype=_F32)
        w, h = self.settings.width, self.settings.height
        r = self.cam_rot.astype(np.float64)
        ex, ey = r[:, 0] / self.focal, -r[:, 1] / self.focal
        d0 = -r[:, 2] - 0.5 * w * ex - 0.5 * h * ey
        d = kernels.camera_directions(u, w, self.pixels, d0, ex, ey)
        o = np.broadcast_to(self.eye, (n, 3))
        self.stats.camera_rays += n
        return pix, o, d

    def _intersect(self, view, o, d, floor):
        return self.geom.intersect(view, o, d, floor)

    def _occluded(self, view, o, d):
        return self.geom.occluded(view, o, d)

    @property
    def ray_stats(self) -> RayStats:
        """Rays queried so far (Embree nearest-hit and occlusion queries, camera rays)."""
        return RayStats(self.geom.cast_count, self.geom.occlusion_count, self.stats.camera_rays)

    def _camera_hits(self, o, d) -> dict:
        """Hits of the camera rays in every view from one cast against "all".

        A ray whose first hit in "all" is the floor or nothing has the same
        first hit in "fg" and "bg"; a ray that first hits a foreground
        (background) object has that hit in "fg" ("bg") and is cast again
        against the other view.
        """
        fg = self.scene.foreground
        h_all = self._intersect("all", o, d, self.has_floor)
        is_obj = h_all.kind == OBJECT
        is_fg = h_all.obj == fg
        out = {"all": h_all}
        # Rays to cast again: in "fg" those that hit a background object, in "bg" the foreground.
        for view, other in (("fg", is_obj & ~is_fg), ("bg", is_obj & is_fg)):
            redo = np.flatnonzero(other)
            h = h_all      # never modified in place: shared where nothing changes
            if len(redo):
                h = h_all.copy()
                h.assign(redo, self._intersect(view, _rows_of(o, redo), take_rows(d, redo), self.has_floor))
            out[view] = h
        return out

    def _scatter(self, hits, rows, o, d, u, thr=None, thr_of_rays=False):
        """Scatter the rays ``rows`` (all at surfaces) with uniforms ``u`` (one row per entry of ``rows``).

        ``thr``: their throughputs, one per entry of ``rows`` or, with
        ``thr_of_rays``, one per ray (row ``rows[i]``); None is 1.  Returns
        o, d, thr of the survivors (floor scatterings first, then object
        ones, each in the order of ``rows``) and their positions in ``rows``
        (int array); see :func:`datagen.surface_kernels.scatter`.
        """
        return self._scatter_with_alpha(hits, rows, o, d, u, thr, thr_of_rays)[:4]

    def _scatter_with_alpha(self, hits, rows, o, d, u, thr=None, thr_of_rays=False):
        """:meth:`_scatter`, and the GGX α (M,) of the material at each of the ``rows``' hits."""
        o_arr, o_stride = origins(o)
        mode = kernels.THR_ONE if thr is None else kernels.THR_OF_RAY if thr_of_rays else kernels.THR_OF_ROW
        thr = _ONE_THROUGHPUT if thr is None else np.ascontiguousarray(thr, dtype=_F32)
        return surface_kernels.scatter(rows, hits.kind, hits.t, hits.obj, hits.face, hits.uv, hits.ng, o_arr,
                                       o_stride, np.ascontiguousarray(d), thr, mode, u, kernels.azimuth_trig(u),
                                       self.geom.corner_normals, *self._tables, _F32(SURFACE_EPSILON_MM))

    def _trace(self, view, drop_floor, o, d, thr, tag, depth, rng, on_escape, hits=None):
        """Follow rays until they escape (``on_escape(rows, tag, d, thr)`` for the escaped rows), are dropped or end.

        ``depth`` is the number of scattering events each ray has had.
        """
        while len(o):
            if hits is None:
                hits = self._intersect(view, o, d, self.has_floor)
            esc = hits.kind == MISS
            on_escape(np.flatnonzero(esc), tag, d, thr)
            surf = (hits.kind == OBJECT) if drop_floor else ~esc
            surf &= depth < self.settings.max_bounces
            rows = np.flatnonzero(surf)
            if not len(rows):
                return
            u = rng.random((len(rows), 3), dtype=_F32)
            o, d, thr, keep = self._scatter(hits, rows, o, d, u, thr, thr_of_rays=True)
            sel = rows.take(keep)
            tag = tag.take(sel)
            depth = depth.take(sel) + 1
            hits = None

    # -------------------------------------------------------- estimators ----
    def _radiance(self, d: np.ndarray) -> np.ndarray:
        """Radiance ``Σ c_i Y_i(d)`` of the scene's lighting along d (M, 3), (M,) float32."""
        return kernels.radiance(self._poly, np.ascontiguousarray(d))

    def _escapes(self, acc, names, basis: bool = False, also_first: bool = False):
        """``on_escape(rows, tag, d, thr, light=None)``: add escaped paths' colour to the layers ``names``.

        Rows ``rows`` of tag, d (M, 3), thr (M, 3) and light (M,) (default: the
        radiance along d) are added as :func:`datagen.kernels.bin_escaped`
        says: category ``tag // P`` picks the layer, ``tag % P`` the pixel.
        """
        slots = acc.stacked(tuple(names), 3 * (SH_COUNT if basis else 1))

        def on_escape(rows, tag, d, thr, light=None):
            if len(rows):
                kernels.bin_escaped(slots, rows, tag, self.pixels, np.ascontiguousarray(d),
                                    np.ascontiguousarray(thr, dtype=_F32), _NOT_GIVEN if light is None else light,
                                    basis, self._poly, also_first)
        return on_escape

    def _bin_light(self, acc, name: str, bins, sel, d, w, basis: bool) -> None:
        """Add ``w Y_i(d)`` (``basis``) or ``w L(d)`` of rows ``sel`` of bins, d and w to layer ``name``."""
        if len(sel):
            kernels.bin_light(acc._slot(name, SH_COUNT if basis else 1), bins, sel, np.ascontiguousarray(d), w,
                              basis, self._poly)

    # ------------------------------------------------------------- passes ----
    def _floor_bounce(self, cam) -> dict:
        """The first bounce of the camera samples whose first hit in "all" is the floor.

        Those samples hit the floor at the same point in "bg" as well, so the
        BG and ALL passes share the scattered ray and its intersection with
        "all" (from which the one with "bg" follows, as for camera rays).
        """
        if "floor_bounce" in cam:
            return cam["floor_bounce"]
        d, u1, hits = cam["d"], cam["u1"], cam["hits"]["all"]
        flo = np.flatnonzero(hits.kind == FLOOR)
        no, nd, nt, alive, alpha_f = self._scatter_with_alpha(hits, flo, cam["o"], d, take_rows(u1, flo))
        frows = flo.take(alive)
        fb = {"flo": flo, "alpha": alpha_f, "rows": frows, "o": no, "d": nd, "thr": nt,
              "light": self._radiance(nd), "hits_all": self._intersect("all", no, nd, False)}
        cam["floor_bounce"] = fb
        return fb

    def _pass_bg(self, b, cam, acc):
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["bg"]
        fg = self.scene.foreground
        rng = self._rng(_S_BG, b)
        esc = hits.kind == MISS
        on_escape = self._escapes(acc, ("B",))
        on_escape(np.flatnonzero(esc), pix, d, cam["ones"])
        if self.settings.max_bounces < 1:
            return

        # Shared first bounce of the floor samples (see _floor_bounce).
        shared = np.zeros(len(pix), dtype=bool)
        if self.has_floor:
            fb = self._floor_bounce(cam)
            shared[fb["flo"]] = True
            h2 = fb["hits_all"]
            redo = np.flatnonzero((h2.kind == OBJECT) & (h2.obj == fg))
            if len(redo):
                h2 = h2.copy()
                h2.assign(redo, self._intersect("bg", take_rows(fb["o"], redo), take_rows(fb["d"], redo), False))
            e2 = h2.kind == MISS
            tag = pix.take(fb["rows"])
            on_escape(np.flatnonzero(e2), tag, fb["d"], fb["thr"], fb["light"])
            keep = np.flatnonzero(~e2)
            if len(keep):
                self._trace("bg", False, _sel(fb["o"], keep), _sel(fb["d"], keep), _sel(fb["thr"], keep),
                            _sel(tag, keep), np.ones(len(keep), np.int64), rng, on_escape, hits=_sel(h2, keep))
        rows = np.flatnonzero(~esc & ~shared)
        if not len(rows):
            return
        no, nd, nt, keep = self._scatter(hits, rows, o, d, take_rows(u1, rows))
        tag = pix.take(rows.take(keep))
        self._trace("bg", False, no, nd, nt, tag, np.ones(len(tag), np.int64), rng, on_escape)

    def _pass_all(self, b, cam, acc):
        P = self.pixels
        fg = self.scene.foreground
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["all"]
        n = len(pix)
        rng = self._rng(_S_ALL, b)
        # Tags: pixel, plus P for paths camera -> floor -> foreground (they add to R as well as I).
        on_escape = self._escapes(acc, ("I", "R"), also_first=True)
        on_escape(np.flatnonzero(hits.kind == MISS), pix, d, cam["ones"])

        if self.settings.max_bounces < 1:
            return
        obj = np.flatnonzero(hits.kind == OBJECT)
        if len(obj):
            no, nd, nt, keep = self._scatter(hits, obj, o, d, take_rows(u1, obj))
            tag = pix.take(obj.take(keep))
            self._trace("all", False, no, nd, nt, tag, np.ones(len(tag), np.int64), rng, on_escape)
        if not self.has_floor:
            return
        fb = self._floor_bounce(cam)
        if not len(fb["flo"]):
            return
        acc.add_rows("M", n, fb["flo"], 1.0 - fb["alpha"])
        frows, no, nd, nt, h2 = fb["rows"], fb["o"], fb["d"], fb["thr"], fb["hits_all"]
        light = (nt @ _LUMA) * fb["light"]
        e2 = h2.kind == MISS
        ei2 = np.flatnonzero(e2)
        acc.add_rows("Sden", n, frows.take(ei2), light.take(ei2))
        hit_fg = (h2.kind == OBJECT) & (h2.obj == fg)
        hi = np.flatnonzero(hit_fg)
        if len(hi):
            vis = ~self._occluded("bg", take_rows(no, hi), take_rows(nd, hi))
            val = light.take(hi) * vis
            acc.add_rows("Snum", n, frows.take(hi), val)
            acc.add_rows("Sden", n, frows.take(hi), val)
        tag = pix.take(frows) + P * hit_fg.astype(np.int64)
        on_escape(ei2, tag, nd, nt, fb["light"])
        keep = np.flatnonzero(~e2)
        if len(keep):
            self._trace("all", False, _sel(no, keep), _sel(nd, keep), _sel(nt, keep), _sel(tag, keep),
                        np.ones(len(keep), np.int64), rng, on_escape, hits=_sel(h2, keep))

    def _pass_fg(self, b, cam, acc, basis: bool):
        P = self.pixels
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["fg"]
        n = len(pix)
        rng = self._rng(_S_FG, b)
        is_obj, is_floor = hits.kind == OBJECT, hits.kind == FLOOR
        obj = np.flatnonzero(is_obj)
        flo = np.flatnonzero(is_floor)
        acc.add_rows("A", n, obj, np.ones(len(obj), _F32))

        # Diffuse shadow: floor points of floor samples and, behind the object, of object samples.
        if self.has_floor:
            sd = np.flatnonzero(is_floor | (is_obj & (d[:, 2] < 0)))
            if len(sd):
                x = kernels.floor_points(self.eye, d, sd, _NOT_GIVEN)
                us = self._rng(_S_FG_SDIFF, b).random((len(sd), 2), dtype=_F32)
                wi = kernels.cosine_directions(us, kernels.azimuth_trig(us, 1))
                occ = np.flatnonzero(self._occluded("fg", x, wi))
                bins = sd % P
                self._bin_light(acc, "Sdiffd", bins, np.arange(len(sd)), wi, _NOT_GIVEN, basis)
                self._bin_light(acc, "Sdiffn", bins, occ, wi, _NOT_GIVEN, basis)

        starts = []
        if len(obj) and self.settings.max_bounces >= 1:
            no, nd, nt, keep = self._scatter(hits, obj, o, d, take_rows(u1, obj))
            tag = pix.take(obj.take(keep))
            starts.append((no, nd, nt, tag, 1))

        if len(flo):
            dflo = take_rows(d, flo)
            x = kernels.floor_points(self.eye, d, flo, hits.t)
            for kind in ("spec", "glossy"):
                if kind == "spec":
                    wi = dflo * np.array([1, 1, -1], _F32)
                    w = np.full(len(flo), REFERENCE_ALBEDO, _F32)
                    rows, xs = flo, x
                else:
                    # The floor's local frame is the world frame (normal +Z).
                    u1f = take_rows(u1, flo)
                    wi, w = surface_kernels.sample_ggx_vndf(-dflo, self.settings.glossy_alpha, u1f, kernels.azimuth_trig(u1f))
                    w = w * _F32(REFERENCE_ALBEDO)
                    ok = np.flatnonzero(w > 0)
                    if len(ok) < len(flo):
                        rows, xs, wi, w = flo.take(ok), take_rows(x, ok), take_rows(wi, ok), w.take(ok)
                    else:
                        rows, xs = flo, x
                h = self._intersect("fg", xs, wi, False)
                hit = np.flatnonzero(h.kind == OBJECT)
                if not len(hit):
                    continue
                name, cat, stream = (("SspecB", 1, _S_FG_SPEC) if kind == "spec" else ("SglossyB", 2, _S_FG_GLOSSY))
                wh = w.take(hit)
                self._bin_light(acc, name, rows % P, hit, wi, w, basis)
                if self.settings.max_bounces >= 2:
                    u = self._rng(stream, b).random((len(hit), 3), dtype=_F32)
                    thr = np.repeat(wh[:, None], 3, axis=1)
                    no, nd, nt, keep = self._scatter(h, hit, xs, wi, u, thr)
                    tag = pix.take(rows.take(hit.take(keep))) + cat * P
                    starts.append((no, nd, nt, tag, 2))

        on_escape = self._escapes(acc, ("C", "Rspec", "Rglossy"), basis=basis)

        if starts:
            cat = lambda k: np.concatenate([s[k] for s in starts])
            depth = np.concatenate([np.full(len(s[3]), s[4], np.int64) for s in starts])
            self._trace("fg", True, cat(0), cat(1), cat(2), cat(3), depth, rng, on_escape)

    # ---------------------------------------------------------- interface ----
    def render(self, passes=("BG", "FG", "ALL"), basis: bool = True) -> dict[str, np.ndarray]:
        """Render the passes and return their layers.

        Parameters
        ----------
        passes : iterable of "BG", "FG", "ALL"
        basis : bool
            FG layers per SH basis (True, Table 1) or directly under the
            scene's lighting (False; same random numbers).

        Returns
        -------
        dict of layer name to float32 array: ``B``, ``I``, ``R`` (H, W, 3),
        ``S``, ``M``, ``A`` (H, W, 1); FG layers with ``basis`` as
        (9, H, W, C) (C = 3 for ``C``, ``Rspec``, ``Rglossy``, 1 for the
        shadow layers), else (H, W, C).
        """
        s = self.settings
        h, w, n = s.height, s.width, float(s.spp)
        passes = tuple(passes)
        for name in passes:
            if name not in ("BG", "FG", "ALL"):
                raise ValueError(f"unknown pass {name!r}")
        accs = {name: _Acc(self.pixels) for name in passes}
        for b in range(len(self.batches)):
            pix, o, d = self._camera(b)
            u1 = self._rng(_S_BOUNCE1, b).random((len(pix), 3), dtype=_F32)
            cam = {"pix": pix, "o": o, "d": d, "u1": u1, "hits": self._camera_hits(o, d),
                   "ones": np.ones((len(pix), 3), _F32)}
            if "BG" in accs:
                self._pass_bg(b, cam, accs["BG"])
            if "FG" in accs:
                self._pass_fg(b, cam, accs["FG"], basis)
            if "ALL" in accs:
                self._pass_all(b, cam, accs["ALL"])
        out: dict[str, np.ndarray] = {}
        if "BG" in accs:
            out["B"] = (accs["BG"].get("B", 3) / n).reshape(h, w, 3)
        if "FG" in accs:
            acc = accs["FG"]
            count = acc.get("A", 1)
            out["A"] = (count / n).reshape(h, w, 1)
            for lname in PER_BASIS_FG:
                ch = _FG_CHANNELS[lname]
                k = ch * SH_COUNT if basis else ch
                arr = acc.get(lname, k)
                arr = arr / np.maximum(count, 1.0) if lname == "C" else arr / n
                if basis:
                    arr = arr.reshape(h, w, SH_COUNT, ch).transpose(2, 0, 1, 3)
                else:
                    arr = arr.reshape(h, w, ch)
                out[lname] = arr
        if "ALL" in accs:
            acc = accs["ALL"]
            out["I"] = (acc.get("I", 3) / n).reshape(h, w, 3)
            out["R"] = (acc.get("R", 3) / n).reshape(h, w, 3)
            num, den = acc.get("Snum", 1), acc.get("Sden", 1)
            out["S"] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0).reshape(h, w, 1)
            out["M"] = (acc.get("M", 1) / n).reshape(h, w, 1)
        return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}

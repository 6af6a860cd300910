"""Wavefront path tracer of the training scenes, on open3d's Embree ray casting.

Every pass traces ``spp`` camera paths per pixel in batches of about
:data:`RAYS_PER_BATCH` rays; a batch is one wavefront: all its rays are
intersected together (Embree for the objects, the floor z = 0 analytically,
:mod:`datagen.geometry`), shaded together with numpy, and continued together.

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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from renderer.glossy import GLOSSY_ALPHA
from renderer.sh import RGB_TO_LUMA, SH_COUNT, sh_basis

from .brdf import sample_ggx_vndf, sample_material, tangent_frames, to_local, to_world
from .geometry import FLOOR, MISS, OBJECT, SURFACE_EPSILON_MM, Hits, TraceGeometry

#: Albedo of the three reference floor materials (paper 3.1).
REFERENCE_ALBEDO = 0.5
DEFAULT_MAX_BOUNCES = 3
#: Camera rays per wavefront batch (rounded to whole samples per pixel).
RAYS_PER_BATCH = 1 << 17

_F32 = np.float32
_LUMA = RGB_TO_LUMA.astype(np.float32)
# Random streams.
_S_CAMERA, _S_BOUNCE1, _S_BG, _S_FG, _S_FG_SDIFF, _S_FG_SPEC, _S_FG_GLOSSY, _S_ALL = range(1, 9)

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

    ``add`` bins values by pixel (np.bincount); ``add_rows`` takes values of
    camera samples ``rows`` of the current batch (sample j is pixel j % P,
    rows unique) and sums them over the batch's samples, which is cheaper.
    """

    def __init__(self, pixels: int):
        self.p = pixels
        self.data: dict[str, np.ndarray] = {}

    def _slot(self, name: str, k: int) -> np.ndarray:
        if name not in self.data:
            self.data[name] = np.zeros((self.p, k))
        return self.data[name]

    def add(self, name: str, bins: np.ndarray, vals: np.ndarray) -> None:
        if not len(bins):
            return
        vals = vals.reshape(len(bins), -1)
        k = vals.shape[1]
        slot = self._slot(name, k)
        if k == 1:
            slot[:, 0] += np.bincount(bins, weights=vals[:, 0], minlength=self.p)
        else:
            idx = (bins[:, None] * k + np.arange(k)).ravel()
            slot += np.bincount(idx, weights=vals.ravel(), minlength=self.p * k).reshape(self.p, k)

    def add_rows(self, name: str, n: int, rows, vals: np.ndarray) -> None:
        """Add values of the camera samples ``rows`` (index or mask into the n samples of the batch)."""
        if not len(vals):
            return
        k = vals.reshape(len(vals), -1).shape[1]
        if len(vals) == n:      # every sample (rows is then a permutation-free arange)
            dense = vals.reshape(n, k)
        else:
            dense = np.zeros((n, k), dtype=np.float32)
            dense[rows] = vals.reshape(len(vals), k)
        self._slot(name, k)[:] += dense.reshape(-1, self.p, k).sum(axis=0, dtype=np.float64)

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
        self._materials = [o.material for o in scene.objects]

    # ------------------------------------------------------------ helpers ----
    def _rng(self, stream: int, batch: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, batch])

    def _camera(self, b: int):
        """Camera samples of batch b: pixel index, origins and unit directions (sample j is pixel j % P).

        Pinhole: the ray through image point (col, row) is
        ``R ((col − w/2)/f, −(row − h/2)/f, −1)``, i.e. ``d0 + col ex + row ey``.
        """
        s0, s1 = self.batches[b]
        n = (s1 - s0) * self.pixels
        pix = np.tile(np.arange(self.pixels, dtype=np.int64), s1 - s0)
        u = self._rng(_S_CAMERA, b).random((n, 2), dtype=_F32)
        w, h = self.settings.width, self.settings.height
        col = np.tile(np.tile(np.arange(w, dtype=_F32), h), s1 - s0) + u[:, 0]
        row = np.tile(np.repeat(np.arange(h, dtype=_F32), w), s1 - s0) + u[:, 1]
        r = self.cam_rot.astype(np.float64)
        ex, ey = r[:, 0] / self.focal, -r[:, 1] / self.focal
        d0 = -r[:, 2] - 0.5 * w * ex - 0.5 * h * ey
        d = np.empty((n, 3), dtype=_F32)
        for k in range(3):
            d[:, k] = _F32(d0[k]) + col * _F32(ex[k]) + row * _F32(ey[k])
        d *= (1.0 / np.sqrt(np.einsum("ij,ij->i", d, d)))[:, None]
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
        out = {"all": h_all}
        for view, mine in (("fg", is_obj & (h_all.obj == fg)), ("bg", is_obj & (h_all.obj != fg))):
            h = h_all.copy()
            redo = np.flatnonzero(is_obj & ~mine)
            if len(redo):
                h.assign(redo, self._intersect(view, o[redo], d[redo], self.has_floor))
            out[view] = h
        return out

    def floor_material(self, p: np.ndarray):
        """Albedo (M, 3), GGX α (M,) and f0 (M,) of the floor at points p (M, 3)."""
        m = len(p)
        mat = self.scene.floor.material
        albedo = np.empty((m, 3), dtype=_F32)
        albedo[:] = np.asarray(mat.albedo, dtype=_F32)
        alpha = np.full(m, mat.alpha, dtype=_F32)
        f0 = np.full(m, mat.f0, dtype=_F32)
        for patch in self.scene.floor.patches:
            ca, sa = math.cos(patch.angle), math.sin(patch.angle)
            dx, dy = p[:, 0] - _F32(patch.centre[0]), p[:, 1] - _F32(patch.centre[1])
            lu, lv = _F32(ca) * dx + _F32(sa) * dy, _F32(ca) * dy - _F32(sa) * dx
            inside = (np.abs(lu) < patch.half_size[0]) & (np.abs(lv) < patch.half_size[1])
            idx = np.flatnonzero(inside)
            if not len(idx):
                continue
            pm = patch.material
            if pm.texture is not None:
                local = np.zeros((len(idx), 3), _F32)
                local[:, 0], local[:, 1] = lu[idx], lv[idx]
                albedo[idx] = pm.texture.lookup(local)
            else:
                albedo[idx] = np.asarray(pm.albedo, dtype=_F32)
            alpha[idx] = pm.alpha
            f0[idx] = pm.f0
        return albedo, alpha, f0

    def _object_material(self, obj: np.ndarray, p: np.ndarray):
        m = len(p)
        albedo = np.empty((m, 3), dtype=_F32)
        alpha = np.empty(m, dtype=_F32)
        f0 = np.empty(m, dtype=_F32)
        for k in np.unique(obj):
            sel = np.flatnonzero(obj == k)
            mat = self._materials[int(k)]
            if mat.texture is not None:
                albedo[sel] = mat.texture.lookup(p[sel])
            else:
                albedo[sel] = np.asarray(mat.albedo, dtype=_F32)
            alpha[sel] = mat.alpha
            f0[sel] = mat.f0
        return albedo, alpha, f0

    def _scatter_floor(self, p, d, thr, u):
        """Sample the floor material at points p (z = 0): the local frame is the world frame."""
        albedo, alpha, f0 = self.floor_material(p)
        wo = -d
        wo[:, 2] = np.maximum(wo[:, 2], 1e-4)
        wi, w = sample_material(wo, albedo, alpha, f0, u)
        alive = wi[:, 2] > 0
        if alive.all():
            return p, wi, thr * w, alive
        return p[alive], wi[alive], thr[alive] * w[alive], alive

    def _scatter_object(self, p, d, hits, rows, thr, u):
        """Sample the object materials at hits ``rows`` of ``hits`` (points p, incoming d)."""
        face, uv, ng = hits.face[rows], hits.uv[rows], hits.ng[rows].copy()
        ns = self.geom.shading_normals(face, uv, ng)
        albedo, alpha, f0 = self._object_material(hits.obj[rows], p)
        wo = -d
        # Two-sided: face the normals towards the viewer; a shading normal the
        # viewer is behind falls back to the geometric one.
        flip = np.einsum("ij,ij->i", ng, wo) < 0
        ng[flip] *= -1.0
        ns[flip] *= -1.0
        bad = np.einsum("ij,ij->i", ns, wo) <= 1e-4
        ns[bad] = ng[bad]
        t, b = tangent_frames(ns)
        wo_l = to_local(wo, t, b, ns)
        wo_l[:, 2] = np.maximum(wo_l[:, 2], 1e-4)
        wi_l, w = sample_material(wo_l, albedo, alpha, f0, u)
        wi = to_world(wi_l, t, b, ns)
        alive = (np.einsum("ij,ij->i", ng, wi) > 0) & (w.max(axis=1) > 0)
        new_o = p + _F32(SURFACE_EPSILON_MM) * ng
        return new_o[alive], wi[alive].astype(_F32), (thr[alive] * w[alive]).astype(_F32), alive

    def _scatter(self, hits, rows, o, d, thr, u):
        """Scatter the rays ``rows`` (all at surfaces).  Returns o, d, thr of the
        survivors and their positions in ``rows`` (int array)."""
        kind = hits.kind[rows]
        p = o[rows] + hits.t[rows, None] * d[rows]
        on_floor = kind == FLOOR
        outs = []
        fl = np.flatnonzero(on_floor)
        if len(fl):
            pf = p[fl]
            pf[:, 2] = 0.0
            no, nd, nt, alive = self._scatter_floor(pf, d[rows[fl]], thr[fl], u[fl])
            outs.append((no, nd, nt, fl[alive]))
        ob = np.flatnonzero(~on_floor)
        if len(ob):
            no, nd, nt, alive = self._scatter_object(p[ob], d[rows[ob]], hits, rows[ob], thr[ob], u[ob])
            outs.append((no, nd, nt, ob[alive]))
        if len(outs) == 1:
            return outs[0]
        return tuple(np.concatenate([x[k] for x in outs]) for k in range(4))

    def _trace(self, view, drop_floor, o, d, thr, tag, depth, rng, on_escape, hits=None):
        """Follow rays until they escape (``on_escape(tag, d, thr)``), are dropped or end.

        ``depth`` is the number of scattering events each ray has had.
        """
        while len(o):
            if hits is None:
                hits = self._intersect(view, o, d, self.has_floor)
            esc = hits.kind == MISS
            if esc.any():
                on_escape(tag[esc], d[esc], thr[esc])
            surf = (hits.kind == OBJECT) if drop_floor else ~esc
            surf &= depth < self.settings.max_bounces
            rows = np.flatnonzero(surf)
            if not len(rows):
                return
            u = rng.random((len(rows), 3), dtype=_F32)
            o, d, thr, keep = self._scatter(hits, rows, o, d, thr[rows], u)
            sel = rows[keep]
            tag = tag[sel]
            depth = depth[sel] + 1
            hits = None

    # -------------------------------------------------------- estimators ----
    def _radiance(self, d: np.ndarray) -> np.ndarray:
        """Radiance ``Σ c_i Y_i(d)`` of the scene's lighting, (M,) float32, as one polynomial."""
        k = self._poly
        x, y, z = d[:, 0], d[:, 1], d[:, 2]
        return (k[0] + k[1] * y + k[2] * z + k[3] * x + k[4] * (x * y) + k[5] * (y * z) + k[6] * (z * z)
                + k[7] * (x * z) + k[8] * (x * x - y * y))

    def _colour(self, thr, d, basis: bool):
        if basis:
            y = sh_basis(d)
            return (y[:, :, None] * thr[:, None, :]).reshape(len(d), SH_COUNT * 3)
        return thr * self._radiance(d)[:, None]

    def _mono(self, w, d, basis: bool):
        if basis:
            return sh_basis(d) * w[:, None]
        return (w * self._radiance(d))[:, None]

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
        dflo = d[flo]
        pf = self.eye + hits.t[flo, None] * dflo
        pf[:, 2] = 0.0
        albedo, alpha_f, f0 = self.floor_material(pf)
        wo = -dflo
        wo[:, 2] = np.maximum(wo[:, 2], 1e-4)
        wi, w = sample_material(wo, albedo, alpha_f, f0, u1[flo])
        alive = wi[:, 2] > 0
        frows, no, nd, nt = flo[alive], pf[alive], wi[alive], w[alive]
        fb = {"flo": flo, "alpha": alpha_f, "rows": frows, "o": no, "d": nd, "thr": nt,
              "light": self._radiance(nd), "hits_all": self._intersect("all", no, nd, False)}
        cam["floor_bounce"] = fb
        return fb

    def _pass_bg(self, b, cam, acc):
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["bg"]
        fg = self.scene.foreground
        rng = self._rng(_S_BG, b)
        esc = hits.kind == MISS
        if esc.any():
            acc.add("B", pix[esc], np.repeat(self._radiance(d[esc])[:, None], 3, axis=1))
        if self.settings.max_bounces < 1:
            return

        def on_escape(t, dd, th):
            acc.add("B", t, th * self._radiance(dd)[:, None])

        # Shared first bounce of the floor samples (see _floor_bounce).
        shared = np.zeros(len(pix), dtype=bool)
        if self.has_floor:
            fb = self._floor_bounce(cam)
            shared[fb["flo"]] = True
            h2 = fb["hits_all"].copy()
            redo = np.flatnonzero((h2.kind == OBJECT) & (h2.obj == fg))
            if len(redo):
                h2.assign(redo, self._intersect("bg", fb["o"][redo], fb["d"][redo], False))
            e2 = h2.kind == MISS
            if e2.any():
                acc.add("B", pix[fb["rows"][e2]], fb["thr"][e2] * fb["light"][e2, None])
            keep = np.flatnonzero(~e2)
            if len(keep):
                hk = Hits(h2.kind[keep], h2.t[keep], h2.obj[keep], h2.face[keep], h2.uv[keep], h2.ng[keep])
                self._trace("bg", False, fb["o"][keep], fb["d"][keep], fb["thr"][keep], pix[fb["rows"][keep]],
                            np.ones(len(keep), np.int64), rng, on_escape, hits=hk)
        rows = np.flatnonzero(~esc & ~shared)
        if not len(rows):
            return
        no, nd, nt, keep = self._scatter(hits, rows, o, d, np.ones((len(rows), 3), _F32), u1[rows])
        tag = pix[rows[keep]]
        self._trace("bg", False, no, nd, nt, tag, np.ones(len(tag), np.int64), rng, on_escape)

    def _pass_all(self, b, cam, acc):
        P = self.pixels
        fg = self.scene.foreground
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["all"]
        n = len(pix)
        rng = self._rng(_S_ALL, b)
        esc = hits.kind == MISS
        if esc.any():
            acc.add("I", pix[esc], np.repeat(self._radiance(d[esc])[:, None], 3, axis=1))

        def on_escape(tag, dd, th, light=None):
            rad = th * (self._radiance(dd) if light is None else light)[:, None]
            acc.add("I", tag % P, rad)
            refl = tag >= P
            if refl.any():
                acc.add("R", tag[refl] - P, rad[refl])

        if self.settings.max_bounces < 1:
            return
        obj = np.flatnonzero(hits.kind == OBJECT)
        if len(obj):
            no, nd, nt, keep = self._scatter(hits, obj, o, d, np.ones((len(obj), 3), _F32), u1[obj])
            tag = pix[obj[keep]]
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
        acc.add_rows("Sden", n, frows[e2], light[e2])
        hit_fg = (h2.kind == OBJECT) & (h2.obj == fg)
        if hit_fg.any():
            vis = ~self._occluded("bg", no[hit_fg], nd[hit_fg])
            val = light[hit_fg] * vis
            acc.add_rows("Snum", n, frows[hit_fg], val)
            acc.add_rows("Sden", n, frows[hit_fg], val)
        if e2.any():
            on_escape(pix[frows[e2]], nd[e2], nt[e2], fb["light"][e2])
        cont = ~e2
        if cont.any():
            tag = pix[frows] + P * hit_fg.astype(np.int64)
            keep = np.flatnonzero(cont)
            h2c = Hits(h2.kind[keep], h2.t[keep], h2.obj[keep], h2.face[keep], h2.uv[keep], h2.ng[keep])
            self._trace("all", False, no[keep], nd[keep], nt[keep], tag[keep], np.ones(len(keep), np.int64),
                        rng, on_escape, hits=h2c)

    def _pass_fg(self, b, cam, acc, basis: bool):
        P = self.pixels
        pix, o, d, u1, hits = cam["pix"], cam["o"], cam["d"], cam["u1"], cam["hits"]["fg"]
        n = len(pix)
        rng = self._rng(_S_FG, b)
        obj = np.flatnonzero(hits.kind == OBJECT)
        flo = np.flatnonzero(hits.kind == FLOOR)
        acc.add_rows("A", n, obj, np.ones(len(obj), _F32))

        # Diffuse shadow: floor points of floor samples and, behind the object, of object samples.
        if self.has_floor:
            sd = np.flatnonzero((hits.kind == FLOOR) | ((hits.kind == OBJECT) & (d[:, 2] < 0)))
            if len(sd):
                dsd = d[sd]
                x = self.eye + (-self.eye[2] / dsd[:, 2])[:, None] * dsd
                x[:, 2] = 0.0
                us = self._rng(_S_FG_SDIFF, b).random((len(sd), 2), dtype=_F32)
                r = np.sqrt(us[:, 0])
                phi = _F32(2 * np.pi) * us[:, 1]
                wi = np.empty((len(sd), 3), _F32)
                wi[:, 0], wi[:, 1] = r * np.cos(phi), r * np.sin(phi)
                wi[:, 2] = np.sqrt(np.maximum(1 - us[:, 0], 0))
                occ = self._occluded("fg", x, wi)
                y = self._mono(np.ones(len(sd), _F32), wi, basis)
                acc.add_rows("Sdiffd", n, sd, y)
                acc.add_rows("Sdiffn", n, sd[occ], y[occ])

        starts = []
        if len(obj) and self.settings.max_bounces >= 1:
            no, nd, nt, keep = self._scatter(hits, obj, o, d, np.ones((len(obj), 3), _F32), u1[obj])
            tag = pix[obj[keep]]
            starts.append((no, nd, nt, tag, 1))

        if len(flo):
            dflo = d[flo]
            x = self.eye + hits.t[flo, None] * dflo
            x[:, 2] = 0.0
            for kind in ("spec", "glossy"):
                if kind == "spec":
                    wi = dflo * np.array([1, 1, -1], _F32)
                    w = np.full(len(flo), REFERENCE_ALBEDO, _F32)
                    rows, xs = flo, x
                else:
                    # The floor's local frame is the world frame (normal +Z).
                    wi, w = sample_ggx_vndf(-dflo, _F32(self.settings.glossy_alpha), u1[flo, 1], u1[flo, 2])
                    w = w * _F32(REFERENCE_ALBEDO)
                    ok = np.flatnonzero(w > 0)
                    rows, xs, wi, w = flo[ok], x[ok], wi[ok], w[ok]
                h = self._intersect("fg", xs, wi, False)
                hit = np.flatnonzero(h.kind == OBJECT)
                if not len(hit):
                    continue
                name, cat, stream = (("SspecB", 1, _S_FG_SPEC) if kind == "spec" else ("SglossyB", 2, _S_FG_GLOSSY))
                acc.add_rows(name, n, rows[hit], self._mono(w[hit], wi[hit], basis))
                if self.settings.max_bounces >= 2:
                    u = self._rng(stream, b).random((len(hit), 3), dtype=_F32)
                    thr = np.repeat(w[hit, None], 3, axis=1)
                    no, nd, nt, keep = self._scatter(h, hit, xs, wi, thr, u)
                    tag = pix[rows[hit[keep]]] + cat * P
                    starts.append((no, nd, nt, tag, 2))

        names = ("C", "Rspec", "Rglossy")

        def on_escape(tag, dd, th):
            rad = self._colour(th, dd, basis)
            cat = tag // P
            for k in range(3):
                sel = np.flatnonzero(cat == k)
                if len(sel):
                    acc.add(names[k], tag[sel] - k * P, rad[sel])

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
            cam = {"pix": pix, "o": o, "d": d, "u1": u1, "hits": self._camera_hits(o, d)}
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

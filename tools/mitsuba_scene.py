"""Mitsuba 3 scene set-up shared by the path-traced reference checks in tools/.

Used by ``tools/mitsuba_object_check.py`` (the object's brightness against
the real-time colour layer) and ``tools/mitsuba_insertion.py`` (whole
insertions, region by region).  Everything here is in the project's frame
(SPEC section 1): world Z up, the floor is the plane z = 0, millimetres;
Mitsuba gets the same numbers, so its scene unit is the millimetre too.

Conventions that are easy to get wrong, all checked by tests
(``tests/test_floor_bounce.py``, ``tests/test_mitsuba_insertion.py``):

* Mitsuba's envmap has +Y up and maps its local direction
  ``(sin φ sin θ, cos θ, −cos φ sin θ)`` to ``(u, v) = (φ / 2π, θ / π)``;
  our world is Z up, so a map is made in Mitsuba's layout and turned by
  ``to_world`` = :data:`ENV_TO_WORLD` (:func:`envmap_dict`).  A panorama in
  the project's (Blender's) equirect convention (:mod:`renderer.sh`, row 0
  the zenith, the centre column +X, azimuth growing to the left) is that
  map turned a further 90 degrees about +Z (:data:`PANORAMA_TO_ENV_WORLD`,
  :func:`panorama_envmap_dict`), so it needs no resampling.
* The camera is :class:`renderer.camera.PhotoCamera` (SPEC section 1's
  photo camera): Mitsuba's ``perspective`` sensor with ``fov_axis = "y"``
  at the camera's pose, looking down its −Z (:func:`sensor`).
* The floor is a rectangle of half-width :data:`FLOOR_HALF_MM` (400 m: the
  infinite plane z = 0 as far as an object can tell); it hides the lower
  half of the environment, as the real-time model assumes.

Mitsuba is imported on first use (:func:`mitsuba`), with the variant
:data:`VARIANT` (``scalar_rgb`` unless ``NEUCOMP_MITSUBA_VARIANT`` says
otherwise; ``llvm_ad_rgb`` crashes on some machines).
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from renderer.camera import PhotoCamera  # noqa: E402
from renderer.sh import COSINE_LOBE, SH_BAND, sh_basis, window_lighting  # noqa: E402

#: Mitsuba variant (scalar_rgb works everywhere; llvm_ad_rgb is faster when it loads).
VARIANT = os.environ.get("NEUCOMP_MITSUBA_VARIANT", "scalar_rgb")
#: Albedo (reflectance) of the reference floors (SPEC section 1).
FLOOR_ALBEDO = 0.5
#: GGX α of the glossy reference floor (renderer.glossy.GLOSSY_ALPHA).
GLOSSY_ALPHA = 0.25
#: Half-width of the floor square, mm.
FLOOR_HALF_MM = 2.0e5
#: Environment map size (height, width) of an SH lighting; its radiance is smooth.
ENV_SIZE = (128, 256)
#: Mitsuba's envmap frame (+Y up) to our world (Z up): local x -> x, y -> z, z -> -y.
ENV_TO_WORLD = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0, 0.0],
                         [0.0, 1.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])
#: The frame :data:`ENV_TO_WORLD` gives an envmap to the frame of a panorama
#: in the project's equirect convention: a quarter turn about +Z (Mitsuba's
#: u = 0 column looks along +Y there, ours along −X).
PANORAMA_TO_ENV_WORLD = np.array([[0.0, -1.0, 0.0],
                                  [1.0, 0.0, 0.0],
                                  [0.0, 0.0, 1.0]])
#: Floors of the checks: the black one (albedo 0, direct light alone) and the
#: three reference floors of SPEC section 3.
FLOORS = ("black", "diffuse", "glossy", "mirror")


def mitsuba():
    """The ``mitsuba`` module with :data:`VARIANT` set (imported on first use)."""
    import mitsuba as mi
    if mi.variant() is None:
        mi.set_variant(VARIANT)
    return mi


# ------------------------------------------------------------- lighting ----

#: The checks' SH lightings: ambient radiance and a clamped-cosine lobe (weight, direction).
LIGHTINGS = {"sky": (0.6, 2.0, (0.45, -0.35, 0.82)),      # soft sky, key light high to the right
             "low": (0.15, 4.0, (0.8, -0.4, 0.35))}       # dim sky, key light low (20 degrees) to the right


def sky_lighting(kind: str = "sky") -> np.ndarray:
    """One of :data:`LIGHTINGS`: an ambient radiance plus a clamped-cosine lobe, windowed.

    Parameters
    ----------
    kind : str
        ``"sky"`` (the default): radiance 0.6 from everywhere plus a lobe of
        weight 2 from (0.45, -0.35, 0.82) (high, to the right, towards the
        camera); ``"low"``: 0.15 plus a lobe of weight 4 from 20 degrees
        above the horizon.

    Returns
    -------
    (9,) float64
        SH coefficients (world frame, Z up), windowed
        (:func:`renderer.sh.window_lighting`) so the radiance is nowhere
        negative; radiance units are arbitrary (the photo's).
    """
    amb, weight, direction = LIGHTINGS[kind]
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    ambient = np.eye(9)[0] * amb / sh_basis(np.zeros(3))[0]
    c, _ = window_lighting(ambient + weight * COSINE_LOBE[SH_BAND] * sh_basis(d))
    return c


def envmap_image(c: np.ndarray, size: tuple[int, int] = ENV_SIZE) -> np.ndarray:
    """Equirectangular map of ``L(ω) = Σ c_i Y_i(ω)`` in Mitsuba's envmap layout.

    Parameters
    ----------
    c : (9,) float
        SH lighting, world frame.
    size : (int, int)
        Map (height, width) in texels.

    Returns
    -------
    (H, W, 3) float32
        Texel (j, k) centre ``(u, v) = ((k + 0.5)/W, (j + 0.5)/H)`` is
        Mitsuba's local direction ``(sin φ sin θ, cos θ, −cos φ sin θ)``,
        φ = 2πu, θ = πv, i.e. the world direction :data:`ENV_TO_WORLD` times
        it; grey (the lighting is monochrome).

    Raises
    ------
    ValueError
        If the radiance goes negative (window the lighting first).
    """
    h, w = size
    theta = math.pi * (np.arange(h) + 0.5) / h
    phi = 2.0 * math.pi * (np.arange(w) + 0.5) / w
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    local = np.stack([st * np.sin(phi)[None], np.broadcast_to(ct, (h, w)), -st * np.cos(phi)[None]], -1)
    world = local @ ENV_TO_WORLD[:3, :3].T
    radiance = sh_basis(world.reshape(-1, 3)) @ np.asarray(c, np.float64)
    if radiance.min() < 0:
        raise ValueError(f"the lighting goes negative ({radiance.min():.3g}): window it first")
    return np.repeat(radiance.reshape(h, w, 1), 3, axis=2).astype(np.float32)


def envmap_dict(c: np.ndarray) -> dict:
    """Mitsuba ``envmap`` emitter whose radiance is an SH lighting.

    Parameters
    ----------
    c : (9,) float
        SH lighting, world frame, non-negative everywhere.

    Returns
    -------
    dict
        For ``mitsuba.load_dict``: :func:`envmap_image` turned by :data:`ENV_TO_WORLD`.
    """
    mi = mitsuba()
    return {"type": "envmap", "bitmap": mi.Bitmap(envmap_image(c)),
            "to_world": mi.ScalarTransform4f(ENV_TO_WORLD.tolist())}


def panorama_to_world(rotation: np.ndarray | None = None) -> np.ndarray:
    """Mitsuba ``to_world`` (4, 4) float64 of a panorama in the project's equirect convention.

    Parameters
    ----------
    rotation : (3, 3) float, optional
        Rotation from the panorama's frame to the world frame (e.g.
        :func:`renderer.panorama.photo_frame_rotation`); identity if None.

    Returns
    -------
    (4, 4) float64
        ``[R · PANORAMA_TO_ENV_WORLD | 0] · ENV_TO_WORLD``: Mitsuba's envmap
        texel of panorama direction ``d`` then lights from world direction ``R d``.
    """
    r = np.eye(3) if rotation is None else np.asarray(rotation, np.float64)
    m = np.eye(4)
    m[:3, :3] = r @ PANORAMA_TO_ENV_WORLD
    return m @ ENV_TO_WORLD


def panorama_envmap_dict(pano: np.ndarray, rotation: np.ndarray | None = None, scale: float = 1.0) -> dict:
    """Mitsuba ``envmap`` emitter of an equirect panorama, turned into the world frame.

    Parameters
    ----------
    pano : (H, W, 3) float
        Linear radiance in the project's equirect convention
        (:func:`renderer.sh.equirect_directions`: row 0 the zenith, the
        centre column +X of the panorama's frame).
    rotation : (3, 3) float, optional
        Panorama frame to world frame (:func:`panorama_to_world`).
    scale : float
        Multiplies the radiance.

    Returns
    -------
    dict
        For ``mitsuba.load_dict``.
    """
    mi = mitsuba()
    return {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(pano, dtype=np.float32)),
            "scale": float(scale), "to_world": mi.ScalarTransform4f(panorama_to_world(rotation).tolist())}


def emitter_radiance(emitter: dict, dirs: np.ndarray) -> np.ndarray:
    """Radiance that a Mitsuba environment emitter sends from world directions.

    Parameters
    ----------
    emitter : dict
        An emitter dict (:func:`envmap_dict`, :func:`panorama_envmap_dict`).
    dirs : (M, 3) float
        World directions the light comes from (need not be unit).

    Returns
    -------
    (M, 3) float64
        Linear RGB radiance.
    """
    mi = mitsuba()
    em = mi.load_dict(emitter)
    out = []
    for d in np.asarray(dirs, np.float64):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.ScalarVector3f(*(-d / np.linalg.norm(d)))
        out.append(np.array(em.eval(si), np.float64).reshape(-1)[:3])
    return np.array(out)


def envmap_radiance(c: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Radiance that Mitsuba's emitter made of an SH lighting (:func:`envmap_dict`) sends.

    Parameters
    ----------
    c : (9,) float
        SH lighting, world frame.
    dirs : (M, 3) float
        World directions the light comes from.

    Returns
    -------
    (M,) float64
        Mean of the RGB radiance (the map is grey).
    """
    return emitter_radiance(envmap_dict(c), dirs).mean(axis=1)


# ------------------------------------------------------------- geometry ----

def write_ply(path: Path, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray,
              colours: np.ndarray | None = None) -> None:
    """Write a binary PLY Mitsuba reads.

    Parameters
    ----------
    path : Path
        Output file.
    vertices, normals : (N, 3) float
        Positions (world mm) and vertex normals (world frame), written as float32.
    faces : (F, 3) int
        Triangles (vertex indices), written as int32.
    colours : (N, 3) float, optional
        Linear RGB per vertex, written as float ``r g b``: Mitsuba keeps them
        as they are in its ``vertex_color`` attribute (no sRGB decoding),
        which :func:`vertex_colour_bsdf` reads.
    """
    cols = [vertices, normals] + ([] if colours is None else [colours])
    v = np.concatenate(cols, 1).astype("<f4")
    f = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    f["n"], f["idx"] = 3, faces
    names = ("x", "y", "z", "nx", "ny", "nz") + (() if colours is None else ("r", "g", "b"))
    props = "".join(f"property float {k}\n" for k in names)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n{props}"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(f.tobytes())


def diffuse_bsdf(albedo) -> dict:
    """Two-sided Lambertian BSDF of a constant albedo.

    Parameters
    ----------
    albedo : float or (3,) float
        Linear RGB reflectance in [0, 1].

    Returns
    -------
    dict
    """
    rgb = np.broadcast_to(np.asarray(albedo, np.float64), (3,)).tolist()
    return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb}}}


def vertex_colour_bsdf() -> dict:
    """Two-sided Lambertian BSDF dict whose albedo is the mesh's per-vertex colour (:func:`write_ply`), interpolated."""
    return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
        "type": "mesh_attribute", "name": "vertex_color"}}}


def floor_bsdf(kind: str, albedo: float = FLOOR_ALBEDO) -> dict:
    """BSDF dict of one of :data:`FLOORS`.

    Parameters
    ----------
    kind : str
        ``black`` (Lambertian of albedo 0), ``diffuse`` (Lambertian),
        ``glossy`` (GGX of α :data:`GLOSSY_ALPHA` without Fresnel:
        ``roughconductor`` with ``material = "none"``, the glossy reference
        floor whose reflection the R_glossy layers model: a pure GGX lobe,
        no diffuse base), ``mirror`` (a perfect mirror, ``conductor`` with
        ``material = "none"``).
    albedo : float
        Reflectance of every floor but the black one (the reference floors' 0.5).

    Returns
    -------
    dict
    """
    grey = {"type": "rgb", "value": [float(albedo)] * 3}
    if kind == "black":
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    if kind == "diffuse":
        return {"type": "diffuse", "reflectance": grey}
    if kind == "glossy":
        return {"type": "roughconductor", "material": "none", "distribution": "ggx", "alpha": GLOSSY_ALPHA,
                "specular_reflectance": grey}
    if kind == "mirror":
        return {"type": "conductor", "material": "none", "specular_reflectance": grey}
    raise ValueError(f"floor: expected one of {FLOORS}, got {kind!r}")


def floor_dict(kind: str, albedo: float = FLOOR_ALBEDO) -> dict:
    """The floor shape.

    Parameters
    ----------
    kind : str
        One of :data:`FLOORS` (:func:`floor_bsdf`).
    albedo : float
        Its reflectance.

    Returns
    -------
    dict
        A ``rectangle`` of half-width :data:`FLOOR_HALF_MM` in the plane
        z = 0 (world mm), normal +Z.
    """
    mi = mitsuba()
    return {"type": "rectangle", "bsdf": floor_bsdf(kind, albedo),
            "to_world": mi.ScalarTransform4f().scale([FLOOR_HALF_MM, FLOOR_HALF_MM, 1.0])}


def sensor(camera: PhotoCamera, width: int, height: int, spp: int, alpha: bool = False, seed: int = 1) -> dict:
    """Mitsuba sensor dict of a photo camera.

    Parameters
    ----------
    camera : PhotoCamera
        SPEC section 1's camera (vertical FOV, pose).
    width, height : int
        Film size, px.
    spp : int
        Samples per pixel (``independent`` sampler).
    alpha : bool
        RGBA film (the alpha channel is the surface coverage).
    seed : int
        Sampler seed: renders with the same seed draw the same random
        numbers per pixel, so two scenes that differ only by an object give
        the same value where no path meets it.

    Returns
    -------
    dict
        ``perspective`` sensor with ``fov_axis = "y"``, box pixel filter.
    """
    mi = mitsuba()
    pose = camera.pose()
    eye, forward, up = pose[:3, 3], -pose[:3, 2], pose[:3, 1]
    return {"type": "perspective", "fov_axis": "y", "fov": float(camera.fov_y_deg),
            "near_clip": 1.0, "far_clip": 1e7,
            "to_world": mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=(eye + forward).tolist(),
                                                       up=up.tolist()),
            "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
            "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                     "rfilter": {"type": "box"}, "pixel_format": "rgba" if alpha else "rgb"}}


def shape_coverage(shapes: dict, camera: PhotoCamera, width: int, height: int, supersample: int = 4,
                   seed: int = 3) -> dict:
    """Visible coverage of each shape per pixel, from Mitsuba's ray casting.

    One ray per sub-pixel of a ``supersample`` × ``supersample`` grid
    (Mitsuba's ``aov`` integrator, ``shape_index``, 1 sample per sub-pixel,
    jittered), averaged per pixel: the fraction of the pixel where the
    shape is the first surface hit.

    Parameters
    ----------
    shapes : dict
        Name -> Mitsuba shape dict (BSDFs do not matter).
    camera : PhotoCamera
    width, height : int
        Image size, px.
    supersample : int
        Sub-pixels per pixel along each axis.
    seed : int
        Sampler seed of the jitter.

    Returns
    -------
    dict
        Name -> (height, width) float32 coverage in [0, 1]; the key
        ``"background"`` is the part no shape covers.
    """
    mi = mitsuba()
    s = int(supersample)
    scene = {"type": "scene", "integrator": {"type": "aov", "aovs": "si:shape_index"},
             "sensor": sensor(camera, width * s, height * s, 1, seed=seed)}
    scene.update(shapes)
    loaded = mi.load_dict(scene)
    ids = {k + 1: sh.id() for k, sh in enumerate(loaded.shapes())}
    index = np.rint(np.array(mi.render(loaded))[..., 0]).astype(np.int64)
    out = {}
    for k, name in [(0, "background")] + sorted(ids.items()):
        hit = (index == k).astype(np.float32).reshape(height, s, width, s)
        out[name] = hit.mean(axis=(1, 3))
    return out

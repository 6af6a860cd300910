"""Whole insertions against a Mitsuba 3 path tracing, region by region (issue 15 items 4, 5, 7).

Each scene is a bundled object (resources/objects) standing on a large floor
(the infinite plane z = 0 as far as the object can tell) under an
environment, seen by SPEC section 1's photo camera
(:class:`renderer.camera.PhotoCamera` with its defaults: the paper's
training camera, FOV 47 degrees, 650 mm high, pitch 28.44 degrees, so the
networks see the kind of photo they were trained on):

* environments: ``sh``, the smooth sky :func:`mitsuba_scene.sky_lighting`
  (an order-3 SH radiance, so our SH lighting is exact), and real panoramas
  of the lighting library cache (``datagen.light_library``, entries with
  ``real=True``; by default ``open3d/brightday``, a clear day, and
  ``polyhaven/forest_slope``, a soft forest light), turned
  about +Z into the photo's world frame (:func:`renderer.panorama.photo_frame_rotation`)
  so that their dominant light (the direction of the order-1 SH band) comes
  from world azimuth :data:`PANORAMA_LIGHT_AZIMUTH_DEG`, and scaled so the
  unoccluded floor's irradiance / π is 1;
* floors (SPEC section 3's reference floors, albedo 0.5): ``diffuse``
  (Lambertian), ``glossy`` (GGX α = 0.25, ``roughconductor`` with
  ``material = "none"``: a pure GGX lobe of reflectance 0.5 without Fresnel
  and without a diffuse base, the floor that the R_glossy and S_glossy∘B
  layers model; ``roughplastic`` would be a Lambertian base under a
  dielectric coat with Fresnel (4 % at normal incidence), the dataset's
  kind of floor, not the reference one), ``mirror`` (``conductor``,
  reflectance 0.5);
* optionally a real box (a grey Lambertian cube, albedo 0.5, part of the
  photo) standing beside the object where its shadow falls, to measure the
  shadow cast on a real object (issue 15 item 5).

Mitsuba renders (path tracer, ``max_depth`` 8 by default) the photo ``B``
(the scene without the object), the reference (with it) and the holdout
(with the object's albedo 0: it blocks light and the background's
reflection but sends none), with the same sampler seed, so they agree
exactly wherever no path meets the object.
Ours: the graphs ``resources/graphs/raw.json`` (raw shadow and raw
reflection, no networks) and ``default.json`` (the shadow and reflection
networks), each also told the scene's floor (variants ``raw_floor``: the
reflection node's ``floor``; ``nets_floor``: the reflection and shadow
network nodes' ``floor`` and, on the glossy and mirror floors, PRT Render's
``mirror_light = "floor"``; both variants on those floors PRT Render's
``floor_bounce = "mirror"``; in a scene with a real box, both told variants
also get a Real Box node of that box, :data:`TOLD_BOX`; :data:`GRAPHS`,
:data:`SCENE_PARAMS`; ``--set NODE.PARAM=JSON`` sets a parameter in every
variant that has it), run through the node engine with ``B`` as the photo (an EXR, so
nothing clips), the camera node set to the same camera, the object node to
the same file, position, yaw and scale (colours from the file, which Mitsuba
gets as vertex colours), and the lighting node set to ``coefficients``: the
environment's SH (:func:`renderer.sh.project_equirect` of the panorama in the
world frame, then luminance; the node windows it).  Ours is run a second
time with the object's albedo 0 (the object node's constant colour) for
our holdout.

Regions (from the reference's geometry: Mitsuba's ray casting gives each
pixel's visible coverage of object, floor and box,
:func:`mitsuba_scene.shape_coverage`; the footprint is the convex hull of
the placed object's vertices on the floor, its radius ``r`` the largest
horizontal distance of a vertex from the object's position):

* ``object``: pixels fully covered by the object in both renderers (our
  alpha and Mitsuba's coverage both >= 0.999);
* ``ring``: floor pixels whose floor point lies within 1.5 r of the
  footprint (shadow and reflection live there), minus anything of the object;
* ``far``: floor pixels beyond 3 r of the footprint;
* ``floor``: every floor pixel (for the whole-floor L1);
* ``box``: pixels fully covered by the box.

Figures per region (luminance with Rec. 709 weights, linear; L1 over RGB):
mean luminance ratio ours / reference, mean |ours − reference| (L1, also
relative to the reference's mean luminance), in the ring the darkening
``Σ lum(B − I)`` and the reflection energy ``Σ max(lum(I − B), 0)`` against
the reference's, and the split of ``I − B`` by the holdout into the light
the object removes, ``Σ lum(B − I_holdout)`` (shadow, hidden background
reflection), and the light it adds, ``Σ lum(I − I_holdout)`` (its
reflection; on a diffuse floor its bounce light): on a reflective floor
the object's reflection often replaces a brighter reflection of the sky, so
``I − B`` is negative where the reflection is and the reflection energy of
the reference is next to nothing, while the added light is not.  On the
box the darkening; over the floor the L1 of ours and of pasting the object
alone (``B∘(1 − A) + C∘A``, the baseline).  A ratio whose reference sum is
under :data:`RATIO_FLOOR` of the region's photo is not given.

Targets (issue 15): object mean luminance within ±10 % of the path tracing
(diffuse and glossy floors); reflection energy near the object within ±25 %
(glossy and mirror floors); shadow darkening on a real box within ±30 %;
whole-floor L1 no worse than pasting the object alone.

Run ``.venv/bin/python tools/mitsuba_insertion.py`` (``--help`` for the
options: ``--spp``, ``--depth``, ``--size``, ``--objects``, ``--floors``,
``--environments``, ``--no-box``, ``--out``, ``--json``, ``--exr``).  The
table goes to stdout (``--json``: one JSON document on stdout, everything
else on stderr); one contact sheet PNG per scene goes to ``--out``
(default ``out/mitsuba``): photo | ours, one panel per variant | path traced |
difference ×4 per variant (luminance, false colour: red where
ours is brighter, blue where darker) | regions (object magenta, ring
yellow, far floor blue, box green), with a second row zoomed on the object.
All panels share one exposure (the reference's 99.5th percentile at 0.85).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, Path(__file__).resolve().parent):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

from renderer.camera import PhotoCamera  # noqa: E402
from renderer.sh import RGB_TO_LUMA, equirect_directions, equirect_solid_angles, sh_basis  # noqa: E402

import mitsuba_scene as ms  # noqa: E402

#: The photo camera of every scene (SPEC section 1 defaults: the paper's training camera).
CAMERA = PhotoCamera()
#: Image size (width, height), px.
SIZE = (192, 144)
#: The reference floors compared (SPEC section 3).
FLOORS = ("diffuse", "glossy", "mirror")
#: Placement of each bundled object at the floor origin: (yaw degrees, scale).
#: Scales give each a largest extent of 360-450 mm (teapot 450 x 220 mm,
#: sphere 360 mm across, mug 363 mm with its handle, 300 mm tall), inside
#: the training range of 250-500 mm (datagen.scene.SIZE_RANGE_MM).
OBJECTS = {"teapot": (30.0, 2.25), "sphere": (0.0, 3.0), "mug": (-30.0, 3.0)}
#: The default real panoramas: a clear day with the sun 28 degrees high
#: (62 % of the light in the sun's 0.1 % of the pixels; its order-3 SH needs
#: a strong window: band 1 × 0.44, band 2 × 0) and a soft forest light
#: (sun 40 degrees high through trees; a mild window: 0.88, 0.57).
DEFAULT_PANORAMAS = ("open3d/brightday", "polyhaven/forest_slope")
#: World azimuth (degrees, counter-clockwise from +X seen from above) the
#: panorama's dominant light is turned to: in front of the object, to the
#: right (as the key light of the SH sky), so the camera sees the object's
#: lit side and its shadow falls behind it, to the left, where the box
#: stands without hiding the object.
PANORAMA_LIGHT_AZIMUTH_DEG = -40.0
#: Size (height, width) of the equirect map made of the smooth SH lighting.
SH_PANORAMA_SIZE = (128, 256)
#: Region radii in object radii, from the footprint: the ring and the far floor.
RING_RADII, FAR_RADII = 1.5, 3.0
#: A pixel belongs to a shape's region where that shape covers at least this much of it.
FULL_COVER = 0.999
#: The real box: side (mm), gap to the object's footprint circle (mm), albedo.
BOX_SIDE_MM, BOX_GAP_MM, BOX_ALBEDO = 250.0, 30.0, 0.5
#: Tolerances of the issue-15 targets (relative).
TARGETS = {"object": 0.10, "reflection": 0.25, "box": 0.30}
#: A reference sum (darkening, reflection energy, removed, added light) of
#: less than this share of the region's photo luminance counts as none: its
#: ratio is not given (a near-zero denominator, e.g. where the object's
#: reflection is as bright as the background's it hides), nor judged.
RATIO_FLOOR = 0.01
#: Graph variants: name -> graph file in resources/graphs.  ``raw_floor``
#: and ``nets_floor`` are the graphs told the scene's floor (the reflection
#: node's ``floor``, and the shadow network's, as a user who knows it sets them;
#: both also PRT Render's ``floor_bounce``, ``mirror`` on a glossy or mirror floor;
#: ``nets_floor`` also its ``mirror_light``, ``floor`` there: measured to help,
#: while on ``raw_floor``, whose Raw Reflection adds ``R`` without taking the
#: hidden background off, it brightens an already too bright floor,
#: docs/lighting.md); ``raw`` adds the
#: mirror reflection on every floor (paper Table 2), ``nets`` lets the
#: roughness network estimate the floor.
GRAPHS = {"raw": "raw.json", "raw_floor": "raw.json", "nets": "default.json", "nets_floor": "default.json"}
#: Parameters a variant sets from its scene: variant -> [(node, parameter, SceneSpec attribute)].
SCENE_PARAMS = {"raw_floor": [("reflection", "floor", "floor"), ("render", "floor_bounce", "floor_bounce")],
                "nets_floor": [("reflection", "floor", "floor"), ("shadow", "floor", "floor"),
                               ("render", "mirror_light", "mirror_light"), ("render", "floor_bounce", "floor_bounce")]}
#: Parameters set in every variant whose graph has that node and parameter
#: (``--set NODE.PARAM=JSON``): (node, parameter) -> value.
GRAPH_PARAMS: dict = {}
#: Variants told the scene's real box too (a Real Box node, SPEC §2), as a user who marks it would.
TOLD_BOX = ("raw_floor", "nets_floor")


def log(*args) -> None:
    """Print to stderr (stdout carries only the table or the JSON document)."""
    print(*args, file=sys.stderr, flush=True)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB.

    Parameters
    ----------
    rgb : (..., 3) float
        Linear light.

    Returns
    -------
    (...,) float64
    """
    return np.asarray(rgb, np.float64) @ RGB_TO_LUMA


# ------------------------------------------------------------ environments ----

@dataclass
class Environment:
    """An environment in the photo's world frame.

    Attributes
    ----------
    name : str
        ``sh`` or a library entry name (``polyhaven/rooitou_park``).
    panorama : (H, W, 3) float32
        Linear radiance in the project's equirect convention, in the
        panorama's own frame (already scaled by ``scale``).
    rotation : (3, 3) float64
        Panorama frame to world frame.
    coefficients : (9,) float64
        Monochrome SH lighting of the panorama in the world frame, before
        windowing (the lighting node windows it).
    yaw_deg : float or None
        The crop yaw of :func:`renderer.panorama.photo_frame_rotation` (None for ``sh``).
    scale : float
        The factor applied to the library panorama (1 for ``sh``).
    """

    name: str
    panorama: np.ndarray
    rotation: np.ndarray
    coefficients: np.ndarray
    yaw_deg: float | None = None
    scale: float = 1.0

    def emitter(self) -> dict:
        """Mitsuba envmap dict of the panorama turned into the world frame."""
        return ms.panorama_envmap_dict(self.panorama, self.rotation)

    def dominant_direction(self) -> np.ndarray:
        """Unit world direction (3,) float64 of the order-1 SH band (where the light comes from, on average)."""
        c = self.coefficients
        d = np.array([c[3], c[1], c[2]], np.float64)
        return d / np.linalg.norm(d)

    def describe(self) -> dict:
        """JSON-ready summary (name, yaw, scale, coefficients)."""
        return {"name": self.name, "yaw_deg": self.yaw_deg, "scale": self.scale,
                "coefficients": [float(v) for v in self.coefficients]}


def sh_panorama(c: np.ndarray, size: tuple[int, int] = SH_PANORAMA_SIZE) -> np.ndarray:
    """An SH lighting as an equirect panorama in the project's convention.

    Parameters
    ----------
    c : (9,) float
        SH lighting, world frame (Z up); must be non-negative everywhere.
    size : (int, int)
        Panorama (height, width), px.

    Returns
    -------
    (H, W, 3) float32
        ``L(ω) = Σ c_i Y_i(ω)`` at the pixel centres of
        :func:`renderer.sh.equirect_directions` (world frame), grey.
    """
    dirs = equirect_directions(*size)
    radiance = sh_basis(dirs) @ np.asarray(c, np.float64)
    if radiance.min() < 0:
        raise ValueError(f"the lighting goes negative ({radiance.min():.3g}): window it first")
    return np.repeat(radiance[..., None], 3, axis=2).astype(np.float32)


def floor_irradiance(pano: np.ndarray) -> float:
    """Irradiance / π of the unoccluded floor under a panorama.

    Parameters
    ----------
    pano : (H, W, 3) float
        Linear radiance, the project's equirect convention (Z up).

    Returns
    -------
    float
        ``∫_{z>0} lum(L(ω)) cos θ dω / π`` (the outgoing radiance of a white
        Lambertian floor), in the panorama's radiance units.
    """
    h, w = pano.shape[:2]
    cos = np.maximum(equirect_directions(h, w)[..., 2], 0.0)
    return float((luminance(pano) * cos * equirect_solid_angles(h, w)).sum() / math.pi)


def sh_environment() -> Environment:
    """The smooth SH sky (:func:`mitsuba_scene.sky_lighting`) as an :class:`Environment` (world frame, no turn)."""
    from renderer.sh import luminance as sh_luminance, project_equirect
    pano = sh_panorama(ms.sky_lighting("sky"))
    return Environment("sh", pano, np.eye(3), sh_luminance(project_equirect(pano)))


def library_panorama(name: str, cache_dir=None):
    """A real panorama of the lighting library cache.

    Parameters
    ----------
    name : str
        Manifest name (``polyhaven/rooitou_park``).
    cache_dir : path, optional
        The library cache (default :func:`datagen.light_library.default_cache_dir`).

    Returns
    -------
    (512, 1024, 3) float32
        Linear radiance, the project's equirect convention.

    Raises
    ------
    renderer.errors.InputError
        The library is not fetched (the message says how to fetch it), the
        entry is unknown or not a real (captured) panorama.
    """
    from datagen.light_library import library_entries
    from renderer.errors import InputError
    from renderer.image_io import read_image
    entries = {e.name: e for e in library_entries(cache_dir)}
    if name not in entries:
        raise InputError(f"lighting library: no entry {name!r}")
    if not entries[name].real:
        raise InputError(f"lighting library: {name!r} is synthetic, not a real panorama")
    return read_image(entries[name].path).rgb


def panorama_environment(name: str, cache_dir=None, light_azimuth_deg: float = PANORAMA_LIGHT_AZIMUTH_DEG,
                         pano: np.ndarray | None = None) -> Environment:
    """A real panorama turned into the photo's world frame and scaled.

    The crop yaw puts the panorama's dominant light (its order-1 SH band's
    direction) at world azimuth ``light_azimuth_deg``
    (:func:`renderer.panorama.photo_frame_rotation` turns by 90° − yaw); the
    radiance is scaled so the unoccluded floor's irradiance / π is 1; the
    SH lighting is :func:`renderer.panorama.crop_coefficients` of
    :func:`renderer.panorama.panorama_coefficients` (luminance, world frame).

    Parameters
    ----------
    name : str
        Library entry (:func:`library_panorama`).
    cache_dir : path, optional
        The library cache.
    light_azimuth_deg : float
        Degrees, counter-clockwise from +X seen from above.
    pano : (H, W, 3) float, optional
        The panorama itself (skips reading the library).

    Returns
    -------
    Environment
    """
    from renderer.panorama import crop_coefficients, panorama_coefficients, photo_frame_rotation
    from renderer.sh import luminance as sh_luminance
    raw = library_panorama(name, cache_dir) if pano is None else np.asarray(pano, np.float32)
    scale = 1.0 / floor_irradiance(raw)
    p = (raw * scale).astype(np.float32)
    coeffs = panorama_coefficients(p)
    c = sh_luminance(coeffs)
    azimuth = math.degrees(math.atan2(c[1], c[3]))
    yaw = azimuth + 90.0 - light_azimuth_deg
    return Environment(name, p, photo_frame_rotation(yaw), crop_coefficients(coeffs, yaw), yaw, scale)


# ------------------------------------------------------------------ scenes ----

@dataclass(frozen=True)
class SceneSpec:
    """One insertion to check.

    Attributes
    ----------
    object : str
        Stem of a file in resources/objects.
    floor : str
        One of :data:`FLOORS`.
    environment : str
        ``sh`` or a library panorama name.
    yaw_deg, scale : float
        Placement at the floor origin (degrees about +Z; uniform scale).
    box : bool
        With a real box beside the object, where its shadow falls.
    """

    object: str
    floor: str
    environment: str
    yaw_deg: float
    scale: float
    box: bool = False

    @property
    def name(self) -> str:
        """File-friendly name: ``<env>-<floor>-<object>[-box]``."""
        env = "sh" if self.environment == "sh" else self.environment.split("/")[-1]
        return f"{env}-{self.floor}-{self.object}" + ("-box" if self.box else "")

    @property
    def mirror_light(self) -> str:
        """PRT Render's ``mirror_light`` for a graph told this floor: ``floor`` (the mirror image
        lit by the light the specular floor sends up too) on the glossy and mirror floors."""
        return "floor" if self.floor in ("glossy", "mirror") else "direct"

    @property
    def floor_bounce(self) -> str:
        """PRT Render's ``floor_bounce`` for a graph told this floor: ``mirror`` (the colour layer
        lit by the sky the floor reflects up) on the glossy and mirror floors."""
        return "mirror" if self.floor in ("glossy", "mirror") else "lambertian"


def default_scenes(objects=tuple(OBJECTS), floors=FLOORS, environments=("sh",) + DEFAULT_PANORAMAS,
                   box: bool = True) -> list[SceneSpec]:
    """The scenes the tool checks.

    Parameters
    ----------
    objects : sequence of str
        Keys of :data:`OBJECTS`.
    floors : sequence of str
        Of :data:`FLOORS`.
    environments : sequence of str
        ``sh`` and library panorama names.
    box : bool
        Add one box scene per environment (the sphere on the diffuse floor).

    Returns
    -------
    list of SceneSpec
        Every object on every floor under every environment (environment
        outermost), then the box scenes.
    """
    out = [SceneSpec(o, f, e, *OBJECTS[o]) for e in environments for f in floors for o in objects]
    if box:
        out += [SceneSpec("sphere", "diffuse", e, *OBJECTS["sphere"], box=True) for e in environments]
    return out


@dataclass
class PlacedObject:
    """The object of a scene in the world frame.

    Attributes
    ----------
    path : str
        Object file.
    vertices, normals : (N, 3) float64
        World mm and world-frame unit normals (the PRT normals, turned).
    faces : (F, 3) int32
    albedo : (N, 3) float32
        Linear RGB per vertex (the file's colours).
    footprint : (K, 2) float64
        Convex hull of the vertices on the floor, world mm, counter-clockwise.
    radius : float
        Largest horizontal distance of a vertex from the object's position, mm.
    centre : (2,) float64
        The object's position on the floor, mm.
    """

    path: str
    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    footprint: np.ndarray
    radius: float
    centre: np.ndarray = field(default_factory=lambda: np.zeros(2))


def place_object(spec: SceneSpec) -> PlacedObject:
    """The scene's object, loaded as the engine's object node loads it, placed in the world.

    Parameters
    ----------
    spec : SceneSpec
        Object file stem, yaw and scale; the position is the floor origin.

    Returns
    -------
    PlacedObject
        The node's mesh (its defaults: the file's size in mm and colours,
        face budget 20,000) with its PRT normals, moved by
        :class:`renderer.placement.Placement` into world mm.
    """
    from scipy.spatial import ConvexHull

    from nodes.library.object_nodes import prepared_object
    from renderer.placement import Placement
    from resources import RESOURCES_DIR
    path = str(Path(RESOURCES_DIR) / "objects" / f"{spec.object}.ply")
    obj = prepared_object(path, 0.0, 20000, None)          # the object node's defaults (size_mm 0, colour file)
    pl = Placement(0.0, 0.0, spec.yaw_deg, spec.scale).validate()
    v = pl.object_to_world_points(obj.mesh.vertices)
    n = np.asarray(obj.prt.normals, np.float64) @ pl.rotation().T
    xy = v[:, :2]
    hull = ConvexHull(xy)
    return PlacedObject(path, v, n, obj.mesh.faces, obj.mesh.albedo, xy[hull.vertices],
                        float(np.linalg.norm(xy, axis=1).max()))


def box_transform(obj: PlacedObject, env: Environment) -> np.ndarray:
    """World transform (4, 4) float64 of the real box (Mitsuba's ``cube`` spans [-1, 1]³).

    The box stands on the floor in the direction the object's shadow falls
    (opposite the environment's dominant light on the floor), its near face
    :data:`BOX_GAP_MM` beyond the object's footprint circle and turned to
    face the object.
    """
    d = env.dominant_direction()
    away = -d[:2] / np.linalg.norm(d[:2])
    half = 0.5 * BOX_SIDE_MM
    centre = obj.centre + away * (obj.radius + BOX_GAP_MM + half)
    a = math.atan2(away[1], away[0])
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    m[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) * half
    m[:3, 3] = (centre[0], centre[1], half)
    return m


def real_box_params(obj: PlacedObject, env: Environment) -> dict:
    """The Real Box node's parameters (mm, degrees) of :func:`box_transform`'s box."""
    m = box_transform(obj, env)
    side = 2.0 * float(np.linalg.norm(m[:3, 0]))
    return {"x": float(m[0, 3]), "y": float(m[1, 3]), "yaw": math.degrees(math.atan2(m[1, 0], m[0, 0])),
            "width_mm": side, "depth_mm": side, "height_mm": side}


def mitsuba_shapes(spec: SceneSpec, obj: PlacedObject, env: Environment, mesh_path: Path | None,
                   plain: bool = False, holdout: bool = False) -> dict:
    """Mitsuba shape dicts of a scene.

    Parameters
    ----------
    spec : SceneSpec
        Floor kind and whether there is a box.
    obj : PlacedObject
        Where the box goes (:func:`box_transform`).
    env : Environment
        Its dominant light places the box.
    mesh_path : Path or None
        The placed object as a PLY (:func:`mitsuba_scene.write_ply`, world mm);
        None leaves the object out (the photo B).
    plain : bool
        Leave the BSDFs out (for :func:`mitsuba_scene.shape_coverage`).
    holdout : bool
        Give the object albedo 0: it blocks light but sends none.

    Returns
    -------
    dict
        ``floor``, optionally ``box`` and ``object`` -> shape dict.
    """
    mi = ms.mitsuba()
    shapes = {"floor": ms.floor_dict(spec.floor)}
    if spec.box:
        shapes["box"] = {"type": "cube", "to_world": mi.ScalarTransform4f(box_transform(obj, env).tolist()),
                         "bsdf": ms.diffuse_bsdf(BOX_ALBEDO)}
    if mesh_path is not None:
        shapes["object"] = {"type": "ply", "filename": str(mesh_path), "face_normals": False,
                            "bsdf": ms.diffuse_bsdf(0.0) if holdout else ms.vertex_colour_bsdf()}
    if plain:
        for s in shapes.values():
            s.pop("bsdf", None)
    return shapes


def render_path_traced(shapes: dict, env: Environment, size=SIZE, spp: int = 64, max_depth: int = 8,
                       seed: int = 1) -> np.ndarray:
    """Mitsuba's path tracing of shapes under an environment, seen by :data:`CAMERA`.

    Parameters
    ----------
    shapes : dict
        :func:`mitsuba_shapes`.
    env : Environment
    size : (int, int)
        (width, height), px.
    spp, max_depth : int
        Samples per pixel; the longest path (``path`` integrator).
    seed : int
        Sampler seed (the same for the photo, the reference and the holdout).

    Returns
    -------
    (H, W, 3) float32
        Linear RGB radiance, row 0 at the top; the environment shows where
        no surface is hit.
    """
    mi = ms.mitsuba()
    w, h = size
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": int(max_depth)},
             "sensor": ms.sensor(CAMERA, w, h, spp, seed=seed), "sky": env.emitter()}
    scene.update(shapes)
    return np.ascontiguousarray(np.array(mi.render(mi.load_dict(scene)))[..., :3], dtype=np.float32)


# ---------------------------------------------------------------- ours ----

def run_graph(graph_file: str, photo_path: Path, spec: SceneSpec, c: np.ndarray, holdout: bool = False,
              params: dict | None = None, real_box: dict | None = None) -> dict:
    """Our composite: a graph of resources/graphs through the node engine.

    Parameters
    ----------
    graph_file : str
        ``raw.json`` or ``default.json``.
    photo_path : Path
        The photo B (an EXR, linear).
    spec : SceneSpec
        Object file, yaw and scale (position: the floor origin).
    c : (9,) float
        Lighting, world frame (the node windows it).
    holdout : bool
        Give the object the constant albedo 0 (the object node's ``colour``
        ``constant``): it still blocks light and the background's
        reflection, but sends none (see :func:`region_figures`).
    params : dict, optional
        (node id, parameter) -> value, set after the scene's own settings;
        a node or parameter the graph does not have is skipped.
    real_box : dict, optional
        Parameters of a Real Box node (:func:`real_box_params`) chained after
        the object into the render's scene.

    Returns
    -------
    dict
        ``composite`` (H, W, 3), ``colour`` (H, W, 3), ``alpha`` (H, W, 1),
        ``shadow`` (H, W, 1), ``reflection`` (H, W, 3): float32, linear,
        photo size.
    """
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    g = load_graph(Path(RESOURCES_DIR) / "graphs" / graph_file)
    g.set_param("photo", "path", str(photo_path))
    for k, v in CAMERA.to_dict().items():
        g.set_param("camera", k, v)
    for k, v in {"path": f"$RESOURCES/objects/{spec.object}.ply", "x": 0.0, "y": 0.0, "yaw": float(spec.yaw_deg),
                 "scale": float(spec.scale), "size_mm": 0.0, "colour": "constant" if holdout else "file",
                 "albedo": [0.0, 0.0, 0.0] if holdout else [0.8, 0.8, 0.8]}.items():
        g.set_param("object", k, v)
    g.set_param("light", "mode", "coefficients")
    g.set_param("light", "coefficients", [float(x) for x in c])
    g.set_param("light", "yaw_deg", 0.0)
    g.set_param("light", "intensity", 1.0)
    for (node_id, name), value in (params or {}).items():
        if node_id in g.nodes and g.node(node_id).schema.param(name) is not None:
            g.set_param(node_id, name, value)
    if real_box is not None:
        g.add_node("real_box", "real_box", real_box)
        for port in ("object", "placement"):
            g.disconnect("render", port)
        g.connect("object", "scene", "real_box", "scene")
        g.connect("real_box", "scene", "render", "scene")
    ports = {"composite": ("blend", "composite"), "colour": ("render", "colour"), "alpha": ("render", "alpha"),
             "shadow": ("shadow", "shadow"), "reflection": ("reflection", "reflection")}
    out = Evaluator(g).evaluate(list(ports.values()))
    return {k: np.asarray(out[p], np.float32) for k, p in ports.items()}


# ----------------------------------------------------------------- regions ----

def footprint_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance from floor points to a convex polygon.

    Parameters
    ----------
    points : (..., 2) float
        Floor points (x, y), mm.
    polygon : (K, 2) float
        Convex polygon's corners in order (either sense), mm.

    Returns
    -------
    (...,) float64
        Distance in mm to the nearest edge, 0 inside.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    a = np.asarray(polygon, np.float64)
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", p[:, None] - a[None], ab) / np.einsum("kd,kd->k", ab, ab), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(p[:, None] - closest, axis=2).min(axis=1)
    cross = ab[None, :, 0] * (p[:, None, 1] - a[None, :, 1]) - ab[None, :, 1] * (p[:, None, 0] - a[None, :, 0])
    inside = np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    return np.where(inside, 0.0, dist).reshape(np.shape(points)[:-1])


def region_masks(coverage: dict, alpha: np.ndarray, obj: PlacedObject, size=SIZE) -> dict:
    """The comparison regions (see the module notes).

    Parameters
    ----------
    coverage : dict
        :func:`mitsuba_scene.shape_coverage` of the scene with the object
        (keys ``object``, ``floor``, optionally ``box``), (H, W) float32.
    alpha : (H, W) or (H, W, 1) float
        Our alpha.
    obj : PlacedObject
    size : (int, int)
        (width, height), px.

    Returns
    -------
    dict
        ``object``, ``ring``, ``far``, ``floor`` and (with a box) ``box``:
        (H, W) bool masks.
    """
    w, h = size
    a = np.asarray(alpha, np.float64).reshape(h, w)
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    points, valid = CAMERA.pixel_to_floor(np.stack([cols, rows], -1), w, h)
    dist = np.full((h, w), np.inf)
    dist[valid] = footprint_distance(points[valid][:, :2], obj.footprint)
    floor = (coverage["floor"] >= FULL_COVER) & valid & (a <= 1e-3)
    masks = {"object": (coverage["object"] >= FULL_COVER) & (a >= FULL_COVER),
             "ring": floor & (dist <= RING_RADII * obj.radius),
             "far": floor & (dist > FAR_RADII * obj.radius),
             "floor": floor}
    if "box" in coverage:
        masks["box"] = (coverage["box"] >= FULL_COVER) & (a <= 1e-3)
    return masks


# ----------------------------------------------------------------- figures ----

def _ratio(a: float, b: float) -> float | None:
    return None if b == 0 else float(a / b)


def region_figures(photo: np.ndarray, ref: np.ndarray, ours: np.ndarray, mask: np.ndarray,
                   ref_holdout: np.ndarray | None = None, ours_holdout: np.ndarray | None = None) -> dict:
    """Figures of one region.

    Parameters
    ----------
    photo, ref, ours : (H, W, 3) float
        B, the path-traced reference and our composite, linear.
    mask : (H, W) bool
    ref_holdout, ours_holdout : (H, W, 3) float, optional
        The same with the object's albedo 0 (it blocks, but sends no light):
        they split ``I − B`` into the light the object removes,
        ``B − I_holdout`` (shadow and blocked reflection of the background),
        and the light it adds, ``I − I_holdout`` (its reflection in the
        floor, and on the diffuse floor its bounce light).

    Returns
    -------
    dict
        ``pixels``; ``ours``, ``reference``: mean luminance; ``ratio``
        (ours / reference); ``l1``: mean |ours − reference| over pixels and
        RGB channels; ``l1_rel``: ``l1`` / the reference's mean luminance;
        ``l1_photo``: mean |ours − B|; ``photo_sum``: ``Σ lum(B)``; sums of
        luminance over the region's pixels (ours and ``*_ref``, the
        reference's): ``darkening`` ``Σ lum(B − I)``, ``reflection``
        ``Σ max(lum(I − B), 0)`` and, with the holdouts, ``removed``
        ``Σ lum(B − I_holdout)`` and ``added`` ``Σ lum(I − I_holdout)``.
        Means are None for an empty region.
    """
    n = int(mask.sum())
    out = {"pixels": n}
    if n == 0:
        return out | {k: None for k in ("ours", "reference", "ratio", "l1", "l1_rel")}
    lb, lr, lo = luminance(photo[mask]), luminance(ref[mask]), luminance(ours[mask])
    l1 = float(np.abs(ours[mask].astype(np.float64) - ref[mask]).mean())
    out.update(ours=float(lo.mean()), reference=float(lr.mean()), ratio=_ratio(lo.mean(), lr.mean()),
               l1=l1, l1_rel=_ratio(l1, lr.mean()),
               l1_photo=float(np.abs(ours[mask].astype(np.float64) - photo[mask]).mean()), photo_sum=float(lb.sum()),
               darkening=float((lb - lo).sum()), darkening_ref=float((lb - lr).sum()),
               reflection=float(np.maximum(lo - lb, 0).sum()), reflection_ref=float(np.maximum(lr - lb, 0).sum()))
    if ref_holdout is not None and ours_holdout is not None:
        hr, ho = luminance(ref_holdout[mask]), luminance(ours_holdout[mask])
        out.update(removed=float((lb - ho).sum()), removed_ref=float((lb - hr).sum()),
                   added=float((lo - ho).sum()), added_ref=float((lr - hr).sum()))
    return out


#: The sums :func:`variant_figures` turns into ratios ours / reference.
SUMS = ("darkening", "reflection", "removed", "added")


def variant_figures(photo, ref, ours, masks, ref_holdout=None, ours_holdout=None) -> dict:
    """:func:`region_figures` for every region of ``masks`` (name -> (H, W) bool).

    In the ring and on the box it adds ``<sum>_ratio`` (ours / reference,
    None where the reference's magnitude is under :data:`RATIO_FLOOR` of
    the region's photo) for each of :data:`SUMS` present.
    """
    out = {name: region_figures(photo, ref, ours, m, ref_holdout, ours_holdout) for name, m in masks.items()}
    for name in ("ring", "box"):
        r = out.get(name)
        if r and r["pixels"]:
            for k in SUMS:
                if k in r:
                    big = abs(r[f"{k}_ref"]) >= RATIO_FLOOR * r["photo_sum"]
                    r[f"{k}_ratio"] = _ratio(r[k], r[f"{k}_ref"]) if big else None
    return out


def _within(ratio, tolerance: float):
    return None if ratio is None else bool(abs(ratio - 1) <= tolerance)


def judge(spec: SceneSpec, figures: dict) -> dict:
    """The issue-15 targets that apply to the scene, per variant: name -> True, False or None (not measurable).

    ``object`` (diffuse and glossy floors): object ratio within ±10 %;
    ``reflection`` (glossy and mirror floors): the ring's reflection energy
    ``Σ max(lum(I − B), 0)`` within ±25 %; ``added`` (glossy and mirror
    floors): the light the object adds to the ring (holdout split,
    :func:`region_figures`) within ±25 %; ``box``: the box's darkening
    ``Σ lum(B − I)`` within ±30 %; ``floor``: whole-floor L1 no worse than
    pasting the object alone.  A ratio that :func:`variant_figures` does not
    give (the reference's sum is negligible, e.g. the reflection energy
    where the object's reflection is darker than the background's it
    hides) is None: not measurable.
    """
    out = {}
    for variant in GRAPHS:
        f = figures[variant]
        t = {}
        if spec.floor in ("diffuse", "glossy") and f["object"]["ratio"] is not None:
            t["object"] = _within(f["object"]["ratio"], TARGETS["object"])
        ring = f["ring"]
        if spec.floor in ("glossy", "mirror") and ring["pixels"]:
            t["reflection"] = _within(ring["reflection_ratio"], TARGETS["reflection"])
            if "added_ratio" in ring:
                t["added"] = _within(ring["added_ratio"], TARGETS["reflection"])
        if spec.box and f.get("box", {}).get("pixels"):
            t["box"] = _within(f["box"].get("darkening_ratio"), TARGETS["box"])
        t["floor"] = bool(f["floor"]["l1"] <= figures["paste"]["floor"]["l1"])
        out[variant] = t
    return out


# ------------------------------------------------------------ contact sheet ----

def _display(rgb: np.ndarray, exposure: float) -> np.ndarray:
    from renderer.image_io import to_srgb8
    return to_srgb8(np.asarray(rgb, np.float32) * exposure)


def _false_colour(diff: np.ndarray, exposure: float) -> np.ndarray:
    """Signed luminance difference (H, W) as uint8 RGB: red where positive, blue where negative, ×4."""
    from renderer.image_io import to_srgb8
    d = 4.0 * exposure * diff
    rgb = np.stack([np.maximum(d, 0), 0.25 * np.abs(d), np.maximum(-d, 0)], -1)
    return to_srgb8(rgb.astype(np.float32))


def _regions_panel(photo8: np.ndarray, masks: dict) -> np.ndarray:
    img = (photo8.astype(np.float32) * 0.5)
    colours = {"ring": (255, 200, 0), "far": (0, 160, 255), "object": (255, 60, 200), "box": (60, 255, 60)}
    for name, colour in colours.items():
        if name in masks:
            m = masks[name]
            img[m] = 0.5 * img[m] + 0.5 * np.asarray(colour, np.float32)
    return img.astype(np.uint8)


def zoom_box(mask: np.ndarray, margin: float = 0.1) -> tuple[int, int, int, int] | None:
    """A box around a mask with the image's aspect ratio.

    Parameters
    ----------
    mask : (H, W) bool
    margin : float
        Added on each side, as a share of the mask's extent.

    Returns
    -------
    (x0, y0, x1, y1) of int or None
        Pixel box (end exclusive) inside the image; None for an empty mask.
    """
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    bw, bh = (x1 - x0) * (1 + 2 * margin), (y1 - y0) * (1 + 2 * margin)
    bw, bh = max(bw, bh * w / h), max(bh, bw * h / w)
    bw, bh = min(bw, w), min(bh, h)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    x0 = int(round(min(max(cx - bw / 2, 0), w - bw)))
    y0 = int(round(min(max(cy - bh / 2, 0), h - bh)))
    return x0, y0, x0 + int(round(bw)), y0 + int(round(bh))


def contact_sheet(path: Path, panels: list[tuple[str, np.ndarray]], title: str,
                  zoom: tuple[int, int, int, int] | None = None) -> None:
    """Write panels side by side under a title as a PNG.

    Parameters
    ----------
    path : Path
        The PNG.
    panels : list of (str, (H, W, 3) uint8)
        Label and sRGB image of each panel.
    title : str
    zoom : (x0, y0, x1, y1), optional
        A second row shows this box of every panel enlarged to the panel
        size (nearest neighbour, so the pixels stay visible).
    """
    import cv2
    h, w = panels[0][1].shape[:2]
    strip, top = 16, 18
    rows = 2 if zoom else 1
    sheet = np.full((top + rows * (strip + h), len(panels) * w, 3), 24, np.uint8)
    cv2.putText(sheet, title, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    for i, (label, img) in enumerate(panels):
        tiles = [img]
        if zoom:
            x0, y0, x1, y1 = zoom
            tiles.append(cv2.resize(np.ascontiguousarray(img[y0:y1, x0:x1]), (w, h),
                                    interpolation=cv2.INTER_NEAREST))
        for j, tile in enumerate(tiles):
            y = top + j * (strip + h)
            sheet[y + strip:y + strip + h, i * w:(i + 1) * w] = tile
            text = label if j == 0 else f"{label} (zoom)"
            cv2.putText(sheet, text, (i * w + 4, y + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (220, 220, 220), 1,
                        cv2.LINE_AA)
    if not cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")


# ------------------------------------------------------------------- scene ----

def _photo_key(spec: SceneSpec) -> tuple:
    return (spec.floor, spec.environment, (spec.object, spec.yaw_deg, spec.scale) if spec.box else None)


def run_scene(spec: SceneSpec, env: Environment, *, size=SIZE, spp: int = 64, max_depth: int = 8,
              out_dir: Path | None = None, photo_cache: dict | None = None, variants=tuple(GRAPHS),
              holdout: bool = True, exr: bool = False, return_images: bool = False) -> dict:
    """Render, composite and measure one scene.

    Parameters
    ----------
    spec : SceneSpec
    env : Environment
        Its environment (:func:`sh_environment`, :func:`panorama_environment`).
    size : (int, int)
        (width, height), px.
    spp, max_depth : int
        Mitsuba's samples per pixel and longest path.
    out_dir : Path, optional
        Where the contact sheet (``<name>.png``) and, with ``exr``, the
        images go; nothing is written when None.
    photo_cache : dict, optional
        Photos B already rendered, by floor, environment and box (filled in).
    variants : sequence of str
        Keys of :data:`GRAPHS` to run.
    holdout : bool
        Also render the scene with the object's albedo 0, in Mitsuba and
        ours, for the removed / added split of :func:`region_figures`.
    exr : bool
        Also write ``<name>_photo.exr``, ``_reference.exr``, ``_raw.exr``, ``_nets.exr``.
    return_images : bool
        Add ``images``: ``photo``, ``reference``, ``reference_holdout`` and
        per variant its composite ((H, W, 3) float32, linear) and ``alpha``
        (H, W, 1), and ``masks`` (the regions, (H, W) bool).

    Returns
    -------
    dict
        ``scene`` (name, object, floor, environment, box, yaw_deg, scale),
        ``environment`` (:meth:`Environment.describe`), ``object_mm``
        (radius, bounding-box extents), ``mask_iou`` (our alpha > 0.5
        against Mitsuba's coverage > 0.5), ``regions`` (pixel counts),
        per variant and for ``paste`` the figures of :func:`variant_figures`,
        ``targets`` (:func:`judge`), ``sheet`` (path or None), ``seconds``.
    """
    from renderer.image_io import write_image
    t0 = time.perf_counter()
    obj = place_object(spec)
    photo_cache = {} if photo_cache is None else photo_cache
    with tempfile.TemporaryDirectory(prefix="neucomp-insertion-") as tmp:
        mesh_path = Path(tmp) / f"{spec.object}.ply"
        ms.write_ply(mesh_path, obj.vertices, obj.normals, obj.faces, obj.albedo)
        key = _photo_key(spec)
        if key not in photo_cache:
            photo_cache[key] = render_path_traced(mitsuba_shapes(spec, obj, env, None), env, size, spp, max_depth)
        photo = photo_cache[key]
        ref = render_path_traced(mitsuba_shapes(spec, obj, env, mesh_path), env, size, spp, max_depth)
        ref_hold = render_path_traced(mitsuba_shapes(spec, obj, env, mesh_path, holdout=True), env, size, spp,
                                      max_depth) if holdout else None
        coverage = ms.shape_coverage(mitsuba_shapes(spec, obj, env, mesh_path, plain=True), CAMERA, *size)
        t_mitsuba = time.perf_counter() - t0
        photo_path = Path(tmp) / "photo.exr"
        write_image(photo_path, photo)
        params = {v: {**GRAPH_PARAMS, **{(n, k): getattr(spec, a) for n, k, a in SCENE_PARAMS.get(v, ())}}
                  for v in variants}
        boxes = {v: real_box_params(obj, env) if spec.box and v in TOLD_BOX else None for v in variants}
        ours = {v: run_graph(GRAPHS[v], photo_path, spec, env.coefficients, params=params[v], real_box=boxes[v])
                for v in variants}
        ours_hold = {v: run_graph(GRAPHS[v], photo_path, spec, env.coefficients, holdout=True,
                                  params=params[v], real_box=boxes[v])["composite"] if holdout else None
                     for v in variants}
    first = ours[variants[0]]
    alpha = first["alpha"]
    masks = region_masks(coverage, alpha, obj, size)
    paste = photo * (1.0 - alpha) + first["colour"] * alpha
    figures = {v: variant_figures(photo, ref, ours[v]["composite"], masks, ref_hold, ours_hold[v]) for v in variants}
    # Pasting the object alone: its holdout is the photo with the object's pixels black.
    figures["paste"] = variant_figures(photo, ref, paste, masks, ref_hold,
                                       None if ref_hold is None else photo * (1.0 - alpha))
    a, b = alpha[..., 0] > 0.5, coverage["object"] > 0.5
    ext = obj.vertices.max(0) - obj.vertices.min(0)
    result = {"scene": {"name": spec.name, "object": spec.object, "floor": spec.floor,
                        "environment": spec.environment, "box": spec.box, "yaw_deg": spec.yaw_deg,
                        "scale": spec.scale},
              "environment": env.describe(),
              "object_mm": {"radius": obj.radius, "extent": [float(x) for x in ext]},
              "mask_iou": float((a & b).sum() / max((a | b).sum(), 1)),
              "regions": {k: int(m.sum()) for k, m in masks.items()},
              **figures}
    result["targets"] = judge(spec, figures) if set(GRAPHS) <= set(variants) else {}
    result["sheet"] = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        exposure = 0.85 / max(float(np.percentile(luminance(ref), 99.5)), 1e-6)
        photo8 = _display(photo, exposure)
        panels = [("photo B", photo8)]
        panels += [(f"ours {v}", _display(ours[v]["composite"], exposure)) for v in variants]
        panels += [("path traced", _display(ref, exposure))]
        panels += [(f"{v} - ref x4", _false_colour(luminance(ours[v]["composite"]) - luminance(ref), exposure))
                   for v in variants]
        panels += [("regions", _regions_panel(photo8, masks))]
        sheet = out_dir / f"{spec.name}.png"
        contact_sheet(sheet, panels, f"{spec.name}  ({size[0]}x{size[1]}, {spp} spp, depth {max_depth})",
                      zoom_box(masks["object"] | masks.get("box", False), margin=0.35))
        result["sheet"] = str(sheet)
        if exr:
            for tag, img in [("photo", photo), ("reference", ref)] + [(v, ours[v]["composite"]) for v in variants]:
                write_image(out_dir / f"{spec.name}_{tag}.exr", img)
    if return_images:
        result["images"] = {"photo": photo, "reference": ref, "reference_holdout": ref_hold, "alpha": alpha,
                            **{v: ours[v]["composite"] for v in variants}}
        result["masks"] = masks
    result["seconds"] = {"mitsuba": t_mitsuba, "total": time.perf_counter() - t0}
    return result


# ------------------------------------------------------------------- table ----

def _fmt(v, spec: str = ".3f", scale: float = 1.0) -> str:
    return "–" if v is None else format(scale * v, spec)


#: Columns of :func:`table`: header, getter (result, variant) -> value, format, scale.
COLUMNS = (
    ("object ours/ref", lambda r, v: r[v]["object"]["ratio"], ".3f", 1.0),
    ("object L1 %", lambda r, v: r[v]["object"]["l1_rel"], ".1f", 100.0),
    ("ring darkening", lambda r, v: r[v]["ring"].get("darkening_ratio"), ".2f", 1.0),
    ("ring refl. energy", lambda r, v: r[v]["ring"].get("reflection_ratio"), ".2f", 1.0),
    ("ring removed", lambda r, v: r[v]["ring"].get("removed_ratio"), ".2f", 1.0),
    ("ring added", lambda r, v: r[v]["ring"].get("added_ratio"), ".2f", 1.0),
    ("far L1 %", lambda r, v: r[v]["far"]["l1_rel"], ".2f", 100.0),
    ("floor L1 ours", lambda r, v: r[v]["floor"]["l1"], ".4f", 1.0),
    ("floor L1 paste", lambda r, v: r["paste"]["floor"]["l1"], ".4f", 1.0),
    ("box darkening", lambda r, v: r[v].get("box", {}).get("darkening_ratio"), ".2f", 1.0),
)


def table(results: list[dict]) -> str:
    """The figures as a Markdown table.

    Parameters
    ----------
    results : list of dict
        :func:`run_scene` results.

    Returns
    -------
    str
        One row per scene and graph variant (the columns: :data:`COLUMNS`,
        explained by :func:`legend`), with the targets judged.
    """
    head = ["scene", "graph", "IoU"] + [c[0] for c in COLUMNS] + ["targets"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        for v in GRAPHS:
            if v not in r:
                continue
            tg = r["targets"].get(v, {})
            marks = " ".join(f"{k} {'ok' if ok else ('FAIL' if ok is False else 'n/a')}" for k, ok in tg.items())
            cells = [r["scene"]["name"], v, f"{r['mask_iou']:.3f}"]
            cells += [_fmt(get(r, v), fmt, scale) for _, get, fmt, scale in COLUMNS]
            lines.append("| " + " | ".join(cells + [marks]) + " |")
    return "\n".join(lines)


def legend() -> str:
    """What the columns of :func:`table` mean."""
    return ("IoU: silhouettes, our alpha > 0.5 against Mitsuba's coverage > 0.5. Ratios are ours / path traced. "
            "object: mean luminance of the object's pixels; object L1 %: mean |ours - ref| / ref mean; ring: floor "
            f"within {RING_RADII} object radii of the footprint; darkening: sum of lum(B - I); refl. energy: sum of "
            "max(lum(I - B), 0); removed: sum of lum(B - I_holdout), added: sum of lum(I - I_holdout), I_holdout "
            f"being the scene with the object's albedo 0; far L1 %: floor beyond {FAR_RADII} radii, mean |ours - "
            "ref| / ref mean; floor L1: mean |I - ref| over every floor pixel (linear), ours and pasting the object "
            "alone (B(1 - A) + CA); box darkening: sum of lum(B - I) on the box.")


def summary(results: list[dict]) -> dict:
    """Counts of the targets met, failed and not measurable.

    Parameters
    ----------
    results : list of dict
        :func:`run_scene` results.

    Returns
    -------
    dict
        variant -> target name -> ``{"ok", "fail", "n/a"}`` counts.
    """
    out: dict = {}
    for r in results:
        for v, t in r["targets"].items():
            for k, ok in t.items():
                c = out.setdefault(v, {}).setdefault(k, {"ok": 0, "fail": 0, "n/a": 0})
                c["ok" if ok else ("fail" if ok is False else "n/a")] += 1
    return out


def main(argv=None) -> int:
    """Command line: render every scene, print the table (or ``--json``), write the contact sheets.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (``sys.argv[1:]`` when None; ``--help`` lists them).

    Returns
    -------
    int
        Exit status: 0, or 1 when no environment could be made.
    """
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=sorted(OBJECTS))
    p.add_argument("--floors", nargs="+", default=list(FLOORS), choices=FLOORS)
    p.add_argument("--environments", nargs="+", default=["sh", *DEFAULT_PANORAMAS],
                   help="'sh' and/or real panoramas of the lighting library (names as in 'neucomp lighting list')")
    p.add_argument("--no-box", action="store_true", help="leave out the scenes with a real box")
    p.add_argument("--spp", type=int, default=64, help="Mitsuba samples per pixel")
    p.add_argument("--depth", type=int, default=8, help="Mitsuba max_depth")
    p.add_argument("--size", type=int, nargs=2, default=list(SIZE), metavar=("W", "H"))
    p.add_argument("--out", type=Path, default=ROOT / "out" / "mitsuba", help="folder of the contact sheets")
    p.add_argument("--exr", action="store_true", help="also write the photo, reference and composites as EXR")
    p.add_argument("--library", default=None, help="lighting library cache folder (default: the usual cache)")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout (the table goes to stderr)")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=JSON",
                   help="set a parameter in every variant whose graph has it, e.g. reflection.confine=false "
                        "(the networks' output unconfined, as before the effects' support)")
    args = p.parse_args(argv)
    for item in args.set:
        key, _, value = item.partition("=")
        node_id, _, name = key.partition(".")
        if not (node_id and name and value):
            p.error(f"--set {item!r}: give NODE.PARAM=JSON")
        GRAPH_PARAMS[(node_id, name)] = json.loads(value)

    size = tuple(args.size)
    log(f"camera {CAMERA}, {size[0]}x{size[1]}, Mitsuba {ms.VARIANT} {args.spp} spp max_depth {args.depth}")
    from renderer.errors import InputError
    envs = {}
    for name in args.environments:
        try:
            envs[name] = sh_environment() if name == "sh" else panorama_environment(name, args.library)
        except InputError as exc:       # the library is not fetched, or no such panorama
            log(f"environment {name} skipped: {exc}")
            continue
        e = envs[name]
        log(f"environment {name}: yaw {e.yaw_deg}, scale {e.scale:.4g}, c = "
            f"{np.array2string(e.coefficients, precision=3)}")
    if not envs:
        log("no environment to render")
        return 1
    scenes = default_scenes(args.objects, args.floors, list(envs), box=not args.no_box)
    results, cache = [], {}
    t0 = time.perf_counter()
    for i, spec in enumerate(scenes):
        r = run_scene(spec, envs[spec.environment], size=size, spp=args.spp, max_depth=args.depth,
                      out_dir=args.out, photo_cache=cache, exr=args.exr)
        results.append(r)
        log(f"[{i + 1}/{len(scenes)}] {spec.name}: object raw {_fmt(r['raw']['object']['ratio'])}, "
            f"IoU {r['mask_iou']:.3f}, {r['seconds']['total']:.1f} s -> {r['sheet']}")
    text = table(results)
    counts = summary(results)
    lines = [text, "", legend(), "", "targets met / failed / not measurable:"]
    for v, per in counts.items():
        lines.append(f"  {v:5} " + ", ".join(f"{k} {c['ok']}/{c['fail']}/{c['n/a']}" for k, c in per.items()))
    lines.append(f"({len(results)} scenes, {time.perf_counter() - t0:.0f} s)")
    report = "\n".join(lines)
    if args.json:
        log(report)
        doc = {"settings": {"camera": CAMERA.to_dict(), "size": list(size), "spp": args.spp,
                            "max_depth": args.depth, "variant": ms.VARIANT, "graphs": GRAPHS,
                            "set": {f"{n}.{k}": v for (n, k), v in GRAPH_PARAMS.items()},
                            "floor_albedo": ms.FLOOR_ALBEDO, "glossy_alpha": ms.GLOSSY_ALPHA,
                            "ring_radii": RING_RADII, "far_radii": FAR_RADII, "targets": TARGETS},
               "scenes": results, "summary": counts}
        json.dump(doc, sys.stdout, indent=1)
        print()
    else:
        print(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

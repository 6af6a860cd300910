"""Lighting of the training scenes (paper 3.5): SH sources and random lightings.

A *source* is one environment map reduced once to monochrome order-3 SH
(``renderer.sh``: projection of the RGB map, then Rec. 709 luminance, which
is the projection of the map's luminance).  Sources:

- ``blender/<name>``: the eight CC0 panoramas of Debian's ``blender-data``
  (equirectangular EXR, Blender's convention, as :func:`renderer.sh.project_equirect`);
- ``open3d/<name>``: the real sky boxes in the installed open3d package
  (``open3d/resources/*_skybox.ktx``, R11F_G11F_B10F cube maps read by
  :mod:`datagen.ktx`, OpenGL face convention, checked by seam continuity;
  ``default_skybox`` is a synthetic grey gradient and is left out);
- ``hdri/<folder>/<stem>``: every ``.exr`` / ``.hdr`` equirectangular map in
  a folder given with ``--hdri``;
- ``procedural``: a sky gradient, a sun and 0–3 area lights drawn per scene
  (:func:`procedural_lighting`), so the lightings are a superset of the few
  real maps.

Projections are cached as JSON under ``$NEUCOMP_CACHE_DIR`` (default
``$XDG_CACHE_HOME/neucomp`` or ``~/.cache/neucomp``) in ``sh/``, keyed by the
file's absolute path, size and modification time.

A scene's lighting (:func:`random_lighting`) combines 1–3 components, each
a source normalised to unit unoccluded floor irradiance (``d · c = 1`` with
``d`` = :data:`renderer.sh.FLOOR_DENOMINATOR`), rotated at random (uniform
azimuth, then a tilt about a random horizontal axis of up to
:data:`MAX_TILT_DEG`: an environment turned upside down would light the
scene from below the infinite floor, which nothing in the scene can see)
and weighted by a random intensity; the sum gets a random exposure and is
then windowed (:func:`renderer.sh.window_lighting`) where it goes negative.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from renderer.atomic import atomic_write_text
from renderer.errors import InputError
from renderer.sh import (
    FLOOR_DENOMINATOR,
    SH_COUNT,
    luminance,
    project_cubemap,
    project_equirect,
    rotate_sh,
    sh_basis,
    window_lighting,
)

from .defaults import DEFAULT_HOLDOUT  # noqa: F401  (re-exported: its old home)

#: Bump when the projection of sources changes (invalidates the cache).
SH_CACHE_VERSION = 1
BLENDER_WORLD_DIR = "/usr/share/blender/datafiles/studiolights/world"
#: Largest tilt of a rotated environment, degrees.
MAX_TILT_DEG = 20.0
#: Probability that a lighting component is procedural rather than a real map.
PROCEDURAL_PROBABILITY = 0.35
#: Exposure range (log-uniform) of the combined lighting, in units of unit floor irradiance.
EXPOSURE_RANGE = (0.5, 2.0)
HDRI_EXTENSIONS = (".exr", ".hdr")


@dataclass(frozen=True)
class LightSource:
    """One environment map reduced to monochrome SH.

    Attributes
    ----------
    name : str
        Source id (``blender/city``, ``open3d/park``, ``hdri/<folder>/<stem>``).
    kind : str
        ``equirect`` or ``cubemap``.
    path : str
        The map file.
    sh : tuple of 9 floats
        Monochrome SH of the map's luminance (not normalised, not windowed).
    """

    name: str
    kind: str
    path: str
    sh: tuple

    def as_dict(self) -> dict:
        """JSON-ready record (for the manifest)."""
        return {"name": self.name, "kind": self.kind, "path": self.path, "sh": list(self.sh)}


# ------------------------------------------------------------------ cache ----

def cache_dir() -> Path:
    """The folder of Neucomp's caches (``$NEUCOMP_CACHE_DIR``, else XDG cache/neucomp)."""
    env = os.environ.get("NEUCOMP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "neucomp"


def _cache_key(path: Path) -> str:
    st = path.stat()
    text = f"{SH_CACHE_VERSION}|{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _project_file(path: Path, kind: str) -> np.ndarray:
    if kind == "cubemap":
        from .ktx import read_ktx_cubemap
        return luminance(project_cubemap(read_ktx_cubemap(path)))
    from renderer.image_io import read_image
    img = read_image(path, downscale=True, max_pixels=4096 * 2048)
    h, w = img.rgb.shape[:2]
    if abs(w - 2 * h) > max(2, 0.02 * w):
        raise InputError(f"{path} is {w} x {h} pixels; an equirectangular panorama is twice as wide as high")
    return luminance(project_equirect(img.rgb))


def project_source(path: str | os.PathLike, kind: str, *, use_cache: bool = True) -> np.ndarray:
    """Monochrome SH (9,) of an environment map, from the cache when possible.

    Raises
    ------
    InputError
        The map cannot be read, is not 2:1 (equirect), or has no positive mean
        radiance; the message names the file.
    """
    p = Path(path)
    cache_file = None
    if use_cache:
        try:
            cache_file = cache_dir() / "sh" / f"{_cache_key(p)}.json"
            if cache_file.exists():
                data = json.loads(cache_file.read_text())
                c = np.asarray(data["sh"], dtype=np.float64)
                if c.shape == (SH_COUNT,) and np.all(np.isfinite(c)):
                    return c
        except (OSError, ValueError, KeyError):
            pass
    c = _project_file(p, kind)
    if not np.all(np.isfinite(c)) or c[0] <= 0:
        raise InputError(f"{p}: the map has no positive mean radiance (SH c0 = {c[0]:g})")
    if cache_file is not None:
        try:
            cache_file.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(cache_file, json.dumps({"path": str(p.resolve()), "kind": kind,
                                                      "sh": c.tolist()}))
        except OSError:
            pass  # a read-only cache only costs time
    return c


# ---------------------------------------------------------------- sources ----

def open3d_skyboxes() -> list[Path]:
    """The real ``*_skybox.ktx`` cube maps inside the installed open3d package."""
    try:
        import importlib.util
        spec = importlib.util.find_spec("open3d")
    except (ImportError, ValueError):
        return []
    if spec is None or not spec.submodule_search_locations:
        return []
    root = Path(next(iter(spec.submodule_search_locations))) / "resources"
    return [p for p in sorted(root.glob("*_skybox.ktx")) if p.name != "default_skybox.ktx"]


def builtin_sources() -> list[tuple[str, str, Path]]:
    """(name, kind, path) of the installed real maps: blender-data panoramas and open3d sky boxes."""
    out = [(f"blender/{p.stem}", "equirect", p) for p in sorted(Path(BLENDER_WORLD_DIR).glob("*.exr"))]
    out += [(f"open3d/{p.name[:-len('_skybox.ktx')]}", "cubemap", p) for p in open3d_skyboxes()]
    return out


def hdri_folder_sources(folder: str | os.PathLike) -> list[tuple[str, str, Path]]:
    """(name, kind, path) of the ``.exr``/``.hdr`` files of an ``--hdri`` folder.

    Raises
    ------
    InputError
        The folder does not exist or holds no such file.
    """
    f = Path(folder)
    if not f.is_dir():
        raise InputError(f"--hdri {folder}: not a folder")
    files = sorted(p for p in f.iterdir() if p.suffix.lower() in HDRI_EXTENSIONS and p.is_file())
    if not files:
        raise InputError(f"--hdri {folder}: no readable environment maps (.exr or .hdr) in the folder")
    tag = f.resolve().name or "root"
    return [(f"hdri/{tag}/{p.stem}", "equirect", p) for p in files]


def load_sources(hdri_folders=(), *, builtin: bool = True, use_cache: bool = True) -> list[LightSource]:
    """Project every source once (cached) and return them in a fixed order.

    Parameters
    ----------
    hdri_folders : iterable of paths
        Extra folders of equirectangular maps.
    builtin : bool
        Include the blender-data and open3d maps.

    Raises
    ------
    InputError
        A ``--hdri`` folder is missing or empty, or one of its maps is corrupt
        (the message names the file).  A corrupt built-in map is skipped.
    """
    out: list[LightSource] = []
    seen = set()
    entries = list(builtin_sources()) if builtin else []
    user = []
    for folder in hdri_folders:
        user += hdri_folder_sources(folder)
    for name, kind, path in entries + user:
        if name in seen:
            continue
        is_user = (name, kind, path) in user
        try:
            c = project_source(path, kind, use_cache=use_cache)
        except InputError as exc:
            if is_user:
                raise InputError(f"--hdri: {exc}") from None
            continue
        seen.add(name)
        out.append(LightSource(name, kind, str(path), tuple(float(x) for x in c)))
    return out


# ------------------------------------------------------------- procedural ----

def cap_sh(direction: np.ndarray, half_angle: float, radiance: float) -> np.ndarray:
    """SH (9,) of a uniform disc light (spherical cap), exact.

    A cap of half-angle a about the unit axis d with radiance L has zonal
    coefficients ``z_l = 2π L ∫_{cos a}^1 Y_l0(t) dt`` and
    ``c_lm = sqrt(4π/(2l+1)) z_l Y_lm(d)`` (rotation of a zonal function).

    Parameters
    ----------
    direction : (3,) float, unit axis (world, Z up).
    half_angle : float, radians in (0, π].
    radiance : float, radiance of the cap.
    """
    t0 = math.cos(half_angle)
    z0 = 0.282095 * (1.0 - t0)
    z1 = 0.488603 * 0.5 * (1.0 - t0 * t0)
    z2 = 0.315392 * ((1.0 - t0 ** 3) - (1.0 - t0))
    z = 2.0 * math.pi * radiance * np.array([z0, z1, z2])
    band = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
    scale = np.sqrt(4.0 * np.pi / (2.0 * band + 1.0)) * z[band]
    return scale * sh_basis(np.asarray(direction, dtype=np.float64))


def _sky_sh(zenith: float, horizon: float, ground: float, exponent: float) -> np.ndarray:
    # Sky L = horizon + (zenith − horizon) z^k above, ground below: zonal; project numerically.
    t = np.linspace(-1.0, 1.0, 4001)
    L = np.where(t > 0, horizon + (zenith - horizon) * np.clip(t, 0, 1) ** exponent, ground)
    ys = [0.282095 * np.ones_like(t), 0.488603 * t, 0.315392 * (3 * t * t - 1)]
    z = [2.0 * np.pi * np.trapezoid(L * y, t) for y in ys]
    return np.array([z[0], 0, z[1], 0, 0, 0, z[2], 0, 0])


def procedural_lighting(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """A random sky + sun + area lights, as monochrome SH.

    Sky: zenith radiance 1, horizon U(0.3, 1.5), exponent U(0.3, 3), ground
    U(0, 0.3).  Sun: a disc of half-angle U(0.3°, 3°) at elevation U(5°, 85°),
    carrying U(0, 8) times the sky's floor irradiance (0: overcast).  Area
    lights: 0–3 discs of half-angle U(5°, 35°) at elevations U(10°, 85°), each
    carrying U(0.1, 2) times the sky's floor irradiance.

    Returns
    -------
    c : (9,) float64
    description : dict (JSON-ready) of the drawn parameters.
    """
    sky = {"zenith": 1.0, "horizon": float(rng.uniform(0.3, 1.5)), "exponent": float(rng.uniform(0.3, 3.0)),
               "ground": float(rng.uniform(0.0, 0.3))}
    c = _sky_sh(sky["zenith"], sky["horizon"], sky["ground"], sky["exponent"])
    sky_irr = float(FLOOR_DENOMINATOR @ c)
    lights = []

    def add_disc(kind, elev_deg, half_deg, share):
        az = rng.uniform(0.0, 2.0 * np.pi)
        e = math.radians(elev_deg)
        d = np.array([math.cos(az) * math.cos(e), math.sin(az) * math.cos(e), math.sin(e)])
        unit = cap_sh(d, math.radians(half_deg), 1.0)
        irr = float(FLOOR_DENOMINATOR @ unit)
        radiance = share * sky_irr / max(irr, 1e-12)
        lights.append({"kind": kind, "direction": d.tolist(), "half_angle_deg": half_deg,
                       "radiance": radiance, "share": share})
        return radiance * unit

    c = c + add_disc("sun", float(rng.uniform(5, 85)), float(rng.uniform(0.3, 3.0)), float(rng.uniform(0, 8)))
    for _ in range(int(rng.integers(0, 4))):
        c = c + add_disc("area", float(rng.uniform(10, 85)), float(rng.uniform(5, 35)), float(rng.uniform(0.1, 2)))
    return c, {"sky": sky, "lights": lights}


# ---------------------------------------------------------- combination ----

def rotation_matrix(azimuth: float, tilt_axis: float, tilt: float) -> np.ndarray:
    """``R = T · Rz(azimuth)``: turn about +Z, then tilt by ``tilt`` about the
    horizontal axis at azimuth ``tilt_axis`` (radians); (3, 3) float64."""
    ca, sa = math.cos(azimuth), math.sin(azimuth)
    rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    k = np.array([math.cos(tilt_axis), math.sin(tilt_axis), 0.0])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.eye(3) + math.sin(tilt) * kx + (1 - math.cos(tilt)) * (kx @ kx)
    return t @ rz


@dataclass
class SceneLighting:
    """The lighting of one scene.

    Attributes
    ----------
    sh : (9,) float64, the windowed lighting the scene is rendered with.
    sh_unwindowed : (9,) float64, the combination before windowing.
    window : dict, :meth:`renderer.sh.WindowInfo.as_dict`.
    components : list of dict, one per combined source (name, rotation, weight, ...).
    exposure : float
    """

    sh: np.ndarray
    sh_unwindowed: np.ndarray
    window: dict
    components: list = field(default_factory=list)
    exposure: float = 1.0

    def as_dict(self) -> dict:
        """JSON-ready record (for the scene header)."""
        return {"sh": self.sh.tolist(), "sh_unwindowed": self.sh_unwindowed.tolist(), "window": self.window,
                "components": self.components, "exposure": self.exposure}


def random_lighting(rng: np.random.Generator, sources: list[LightSource]) -> SceneLighting:
    """Draw a scene lighting from ``rng`` (see the module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator
    sources : list of LightSource
        The training sources (held-out maps already removed); may be empty,
        then every component is procedural.
    """
    count = int(rng.integers(1, 4))
    raw = rng.uniform(0.1, 1.0, size=count)
    weights = raw / raw.sum()
    total = np.zeros(SH_COUNT)
    comps = []
    for k in range(count):
        if not sources or rng.random() < PROCEDURAL_PROBABILITY:
            c, desc = procedural_lighting(rng)
            name = "procedural"
        else:
            src = sources[int(rng.integers(0, len(sources)))]
            c, desc, name = np.asarray(src.sh, dtype=np.float64), None, src.name
        c = c / float(FLOOR_DENOMINATOR @ c) if float(FLOOR_DENOMINATOR @ c) > 0 else c / c[0]
        az = float(rng.uniform(0.0, 2.0 * np.pi))
        tilt_axis = float(rng.uniform(0.0, 2.0 * np.pi))
        tilt = math.radians(float(rng.uniform(0.0, MAX_TILT_DEG)))
        rot = rotation_matrix(az, tilt_axis, tilt)
        total += weights[k] * rotate_sh(c, rot)
        comp = {"source": name, "weight": float(weights[k]), "azimuth_deg": math.degrees(az),
                "tilt_axis_deg": math.degrees(tilt_axis), "tilt_deg": math.degrees(tilt),
                "rotation": rot.tolist()}
        if desc is not None:
            comp["procedural"] = desc
        comps.append(comp)
    exposure = float(math.exp(rng.uniform(math.log(EXPOSURE_RANGE[0]), math.log(EXPOSURE_RANGE[1]))))
    total *= exposure
    if total[0] <= 0:  # cannot happen for normalised non-negative maps; keep window_lighting's contract
        total[0] = 1e-6
    windowed, info = window_lighting(total)
    return SceneLighting(windowed, total, info.as_dict(), comps, exposure)

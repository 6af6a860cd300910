"""The synthetic panoramas of the library (:mod:`datagen.light_library`), rendered
with Mitsuba 3: Hosek-Wilkie sun-and-sky panoramas and simple rooms.  Their names are
importable from :mod:`datagen.light_library` too.
"""
from __future__ import annotations

import math

import numpy as np

from renderer.errors import InputError
from renderer.panorama import direction_to_equirect, sample_equirect
from renderer.sh import CUBE_FACES, GL_TO_WORLD, equirect_directions, equirect_solid_angles
from .light_formats import PANORAMA_HEIGHT, PANORAMA_WIDTH, _gl_face_table, cube_to_equirect

# ---------------------------------------------------------------- sunsky ----

#: Seed and count of the synthetic sun-sky panoramas of the manifest.
SUNSKY_SEED = 20261224
SUNSKY_COUNT = 24
SUNSKY_ELEVATION_RANGE = (5.0, 75.0)
SUNSKY_TURBIDITY_RANGE = (2.0, 8.0)
SUNSKY_ALBEDO_RANGE = (0.1, 0.4)
#: Ground tints (relative RGB, normalised to mean 1 when drawn).
GROUND_TINTS = {
    "grey": (1.0, 1.0, 1.0),
    "soil": (1.25, 1.0, 0.75),
    "sand": (1.2, 1.05, 0.75),
    "grass": (0.85, 1.25, 0.6),
    "dry-grass": (1.2, 1.1, 0.7),
}
#: Mitsuba's default solar aperture (full angle, degrees).
SUN_APERTURE_DEG = 0.5358
MITSUBA_VARIANT = "scalar_rgb"
GENERATOR_KINDS = ("mitsuba-sunsky", "mitsuba-room")
#: Cube-face size (texels) and paths per texel of the synthetic rooms.
ROOM_FACE_SIZE = 96
ROOM_SPP = 256


# ----------------------------------------------------------------- sun-sky ----

def sunsky_parameters(seed: int = SUNSKY_SEED, count: int = SUNSKY_COUNT) -> list[dict]:
    """Draw the parameters of ``count`` synthetic sun-sky panoramas.

    Sun elevations are stratified over 5–75° (one per stratum, in order),
    turbidities stratified over 2–8 in a random order, ground albedo means
    uniform in 0.1–0.4 with a tint from :data:`GROUND_TINTS`; the sun's
    azimuth is 0 (+X; consumers rotate).  Values are rounded (3 decimals),
    so the manifest holds them exactly.

    Returns
    -------
    list of dict with ``sun_elevation_deg`` (degrees), ``sun_azimuth_deg``
    (degrees, 0), ``turbidity`` (dimensionless), ``ground_albedo`` (3 floats,
    linear RGB reflectance), ``ground`` (the tint's name) and ``index``.
    """
    rng = np.random.default_rng(seed)
    lo, hi = SUNSKY_ELEVATION_RANGE
    tlo, thi = SUNSKY_TURBIDITY_RANGE
    order = rng.permutation(count)
    tints = list(GROUND_TINTS)
    out = []
    for k in range(count):
        elev = lo + (hi - lo) * (k + rng.uniform()) / count
        turb = tlo + (thi - tlo) * (order[k] + rng.uniform()) / count
        mean = rng.uniform(*SUNSKY_ALBEDO_RANGE)
        tint_name = tints[int(rng.integers(len(tints)))]
        tint = np.asarray(GROUND_TINTS[tint_name])
        albedo = mean * tint / tint.mean()
        out.append({"index": k, "sun_elevation_deg": round(float(elev), 3), "sun_azimuth_deg": 0.0,
                    "turbidity": round(float(turb), 3), "ground": tint_name,
                    "ground_albedo": [round(float(a), 3) for a in albedo]})
    return out


def _mitsuba():
    try:
        import mitsuba as mi
    except ImportError:
        raise InputError("rendering the synthetic skies needs Mitsuba 3 (pip install 'mitsuba==3.9.*')") from None
    if mi.variant() != MITSUBA_VARIANT:
        mi.set_variant(MITSUBA_VARIANT)  # the JIT variants need an LLVM this machine may lack
    return mi


def _sunsky_emitter(mi, sun_dir, turbidity, albedo, *, sun: bool, sky: bool, aperture_deg: float):
    return mi.load_dict({"type": "sunsky", "sun_direction": [float(v) for v in sun_dir],
                         "turbidity": float(turbidity),
                         "albedo": {"type": "rgb", "value": [float(a) for a in albedo]},
                         "sun_scale": 1.0 if sun else 0.0, "sky_scale": 1.0 if sky else 0.0,
                         "sun_aperture": float(aperture_deg)})


def _eval_emitter(mi, emitter, dirs: np.ndarray) -> np.ndarray:
    """Radiance (n, 3) arriving from world directions ``dirs`` (n, 3) (Mitsuba: si.wi = −direction)."""
    import drjit as dr
    si = dr.zeros(mi.SurfaceInteraction3f)
    out = np.empty((len(dirs), 3))
    for k, d in enumerate(np.asarray(dirs, dtype=np.float64)):
        si.wi = mi.Vector3f(-d[0], -d[1], -d[2])
        out[k] = emitter.eval(si)
    return out


def _sun_radiant_intensity(mi, sun_dir: np.ndarray, turbidity, albedo, aperture_deg: float,
                           samples: int = 1200) -> np.ndarray:
    """∫ L_sun dω over the solar disc (RGB, radiance × steradian), by radial
    quadrature (the disc is radially symmetric) averaged over 4 azimuths."""
    emitter = _sunsky_emitter(mi, sun_dir, turbidity, albedo, sun=True, sky=False, aperture_deg=aperture_deg)
    half = math.radians(aperture_deg) / 2.0
    gmax = 1.5 * half
    gam = (np.arange(samples) + 0.5) * gmax / samples
    a = np.cross(sun_dir, [0.0, 0.0, 1.0] if abs(sun_dir[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(sun_dir, a)
    total = np.zeros(3)
    for psi in np.arange(4) * (np.pi / 2) + np.pi / 4:
        axis = math.cos(psi) * a + math.sin(psi) * b
        dirs = np.cos(gam)[:, None] * sun_dir + np.sin(gam)[:, None] * axis
        L = _eval_emitter(mi, emitter, dirs)
        total += (L * (2.0 * np.pi * np.sin(gam) * (gmax / samples))[:, None]).sum(axis=0)
    return total / 4.0


def sunsky_panorama(*, sun_elevation_deg: float, turbidity: float, ground_albedo, sun_azimuth_deg: float = 0.0,
                    height: int = PANORAMA_HEIGHT, width: int = PANORAMA_WIDTH,
                    sun_aperture_deg: float = SUN_APERTURE_DEG) -> np.ndarray:
    """A physically based clear-sky panorama: Mitsuba 3's ``sunsky`` emitter
    (Hosek–Wilkie sky, solar disc) above a Lambertian ground.

    - Sky: the emitter without its sun, evaluated at each pixel centre above
      the horizon (Mitsuba's ``scalar_rgb`` variant; the sun model's frame is
      Z up, as the panorama's).
    - Sun: its disc (``sun_aperture_deg`` across, about 0.27° in radius) is
      far smaller than a pixel, so its radiant intensity ``E = ∫ L dω`` is
      integrated numerically and splatted bilinearly into the 2 x 2 pixels
      around the sun direction, each getting ``w_k E / Ω_k``: the total power
      (and SH c0) is exact at any resolution and the brightest pixel is the
      one nearest the sun.
    - Ground (elevation < 0): uniform radiance ``ρ / π · E_h``, with ``E_h``
      the irradiance of a horizontal plane from the sky and the sun
      (unshadowed), ``ρ`` = ``ground_albedo``; the same albedo is given to the
      sky model.

    Parameters
    ----------
    sun_elevation_deg : float
        Sun elevation above the horizon, degrees, in (0, 90).
    turbidity : float
        Atmospheric turbidity, 1–10 (Hosek–Wilkie's range).
    ground_albedo : float or 3 floats
        Linear RGB reflectance of the ground, each in [0, 1].
    sun_azimuth_deg : float
        Sun azimuth, degrees, counter-clockwise about +Z from +X (0: the
        panorama's centre column).
    height, width : int
        Panorama size; ``width = 2·height``, ``height`` even (the horizon
        falls between two rows).
    sun_aperture_deg : float
        Full apparent diameter of the solar disc, degrees.

    Returns
    -------
    (height, width, 3) float32 array of linear radiance (Mitsuba's units),
    equirect in :mod:`renderer.panorama`'s convention.

    Raises
    ------
    InputError
        Out-of-range parameters, or Mitsuba is not installed.
    """
    if not 0.0 < sun_elevation_deg < 90.0:
        raise InputError(f"sunsky: sun_elevation_deg must be in (0, 90), got {sun_elevation_deg}")
    if not 1.0 <= turbidity <= 10.0:
        raise InputError(f"sunsky: turbidity must be in [1, 10], got {turbidity}")
    albedo = np.broadcast_to(np.asarray(ground_albedo, dtype=np.float64), (3,)).copy()
    if np.any(albedo < 0) or np.any(albedo > 1):
        raise InputError(f"sunsky: ground_albedo must be in [0, 1], got {ground_albedo}")
    h, w = int(height), int(width)
    if h < 2 or h % 2 or w != 2 * h:
        raise InputError(f"sunsky: the panorama must be 2:1 with an even height, got {w} x {h}")
    mi = _mitsuba()
    e, a = math.radians(sun_elevation_deg), math.radians(sun_azimuth_deg)
    sun_dir = np.array([math.cos(a) * math.cos(e), math.sin(a) * math.cos(e), math.sin(e)])
    # The sky depends only on the zenith angle and the angle to the sun, so it is
    # rendered with the sun at azimuth 0 (mirror-symmetric columns: half the work)
    # and turned afterwards.
    sun0 = np.array([math.cos(e), 0.0, math.sin(e)])
    sky = _sunsky_emitter(mi, sun0, turbidity, albedo, sun=False, sky=True, aperture_deg=sun_aperture_deg)
    dirs = equirect_directions(h, w)
    half = w // 2
    upper = dirs[: h // 2, :half].reshape(-1, 3)  # columns with azimuth > 0
    L_half = _eval_emitter(mi, sky, upper).reshape(h // 2, half, 3)
    pano = np.zeros((h, w, 3))
    pano[: h // 2, :half] = L_half
    pano[: h // 2, half:] = L_half[:, ::-1]
    if sun_azimuth_deg % 360.0:
        shift = -sun_azimuth_deg / 360.0 * w  # azimuth grows to the left
        cols = np.arange(w, dtype=np.float64)[None, :] - shift
        rows = np.arange(h, dtype=np.float64)[:, None]
        up = pano[: h // 2].astype(np.float32)
        pano[: h // 2] = sample_equirect(up, np.broadcast_to(cols, (h // 2, w)),
                                         np.broadcast_to(rows[: h // 2], (h // 2, w)))
    omega = equirect_solid_angles(h, w)
    sun_E = _sun_radiant_intensity(mi, sun_dir, turbidity, albedo, sun_aperture_deg)
    # ground: horizontal-plane irradiance from the sky (pixels) and the sun
    cos_up = np.maximum(dirs[: h // 2, :, 2], 0.0)
    E_h = (pano[: h // 2] * (cos_up * omega[: h // 2])[..., None]).sum(axis=(0, 1)) + sun_E * math.sin(e)
    pano[h // 2:] = albedo * E_h / math.pi
    # sun: bilinear splat of its radiant intensity
    col, row = direction_to_equirect(sun_dir, h, w)
    c0, r0 = int(math.floor(col)), int(math.floor(row))
    fc, fr = col - c0, row - r0
    for dr_, wr in ((0, 1.0 - fr), (1, fr)):
        r = min(max(r0 + dr_, 0), h // 2 - 1)  # stays in the sky
        for dc, wc in ((0, 1.0 - fc), (1, fc)):
            c = (c0 + dc) % w
            pano[r, c] += wr * wc * sun_E / omega[r, c]
    return pano.astype(np.float32)


# ------------------------------------------------------------------- rooms ----

def _walls(w: float, d: float) -> dict:
    """Wall name → ((x, y) corner where its horizontal axis starts, horizontal unit axis,
    length) for a room ``[-w/2, w/2] x [-d/2, d/2] x [0, H]``; ``axis x (0, 0, 1)`` is
    the wall's inward normal."""
    x0, x1, y0, y1 = -w / 2, w / 2, -d / 2, d / 2
    return {"+Y": ((x0, y1), (1.0, 0.0), w), "-Y": ((x1, y0), (-1.0, 0.0), w),
            "+X": ((x1, y1), (0.0, -1.0), d), "-X": ((x0, y0), (0.0, 1.0), d)}


def _quad(mi, p0, u, v, *, reflectance=None, radiance=None) -> dict:
    """A Mitsuba rectangle spanning ``p0 + a u + b v`` (a, b in [0, 1]), normal ``u x v``."""
    p0, u, v = (np.asarray(a, dtype=np.float64) for a in (p0, u, v))
    n = np.cross(u, v)
    n /= np.linalg.norm(n)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u / 2, v / 2, n, p0 + 0.5 * (u + v)
    out = {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist())}
    if reflectance is not None:
        out["bsdf"] = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(c) for c in reflectance]}}
    if radiance is not None:
        out["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": [float(c) for c in radiance]}}
    return out


def _room_scene(mi, room: dict) -> dict:
    w, d, h = (float(room[k]) for k in ("width", "depth", "height"))
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": int(room.get("max_depth", 6))}}
    x0, y0 = -w / 2, -d / 2
    scene["floor"] = _quad(mi, [x0, y0, 0], [w, 0, 0], [0, d, 0], reflectance=room["floor_albedo"])
    scene["ceiling"] = _quad(mi, [x0, y0, h], [0, d, 0], [w, 0, 0], reflectance=room["ceiling_albedo"])
    windows = {win["wall"]: win for win in room.get("windows", [])}
    for name, ((cx, cy), (ux, uy), length) in _walls(w, d).items():
        def part(a0, a1, b0, b1, k):
            if a1 - a0 > 1e-6 and b1 - b0 > 1e-6:
                scene[f"wall{name}{k}"] = _quad(mi, [cx + a0 * ux, cy + a0 * uy, b0], [(a1 - a0) * ux, (a1 - a0) * uy, 0],
                                                [0, 0, b1 - b0], reflectance=room["wall_albedo"])
        win = windows.get(name)
        if win is None:
            part(0.0, length, 0.0, h, 0)
            continue
        a0, a1 = length / 2 + win["left"], length / 2 + win["right"]
        b0, b1 = win["bottom"], win["top"]
        if not (0 < a0 < a1 < length and 0 < b0 < b1 < h):
            raise InputError(f"room: window on wall {name} does not fit the wall")
        part(0.0, a0, 0.0, h, 0)
        part(a1, length, 0.0, h, 1)
        part(a0, a1, 0.0, b0, 2)
        part(a0, a1, b1, h, 3)
    for k, lamp in enumerate(room.get("lamps", [])):
        r = float(lamp["radius"])
        m = np.eye(4)
        m[:3, :3] = np.diag([r, r, -1.0])  # a disc facing down
        m[:3, 3] = [float(lamp["x"]), float(lamp["y"]), h - 0.01]
        scene[f"lamp{k}"] = {"type": "disk", "to_world": mi.ScalarTransform4f(m.tolist()),
                             "emitter": {"type": "area", "radiance": {"type": "rgb",
                                                                      "value": [float(c) for c in lamp["radiance"]]}}}
    sky = room.get("sky", {"kind": "constant", "radiance": [0.0, 0.0, 0.0]})
    if sky["kind"] == "sunsky":
        e, a = math.radians(sky["sun_elevation_deg"]), math.radians(sky["sun_azimuth_deg"])
        scene["sky"] = {"type": "sunsky", "turbidity": float(sky["turbidity"]),
                        "sun_direction": [math.cos(a) * math.cos(e), math.sin(a) * math.cos(e), math.sin(e)],
                        "albedo": {"type": "rgb", "value": [float(c) for c in room["outside_albedo"]]}}
    else:
        scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [float(c) for c in sky["radiance"]]}}
    if windows:  # the ground outside, below the floor level
        big = 2000.0
        scene["outside"] = _quad(mi, [-big, -big, -0.01], [2 * big, 0, 0], [0, 2 * big, 0],
                                 reflectance=room["outside_albedo"])
    return scene


def room_panorama(room: dict, *, face_size: int = ROOM_FACE_SIZE, spp: int = ROOM_SPP, seed: int = 0,
                  height: int = PANORAMA_HEIGHT, width: int = PANORAMA_WIDTH) -> np.ndarray:
    """An HDR panorama of a synthetic box room, path-traced with Mitsuba 3.

    The room spans ``[-width/2, width/2] x [-depth/2, depth/2] x [0, height]``
    (metres, Z up, the panorama's frame) with Lambertian walls, floor and
    ceiling; at most one open window per wall (``windows``: ``wall`` one of
    ``+X -X +Y -Y`` (the wall's outward direction), ``left``/``right``
    offsets from the wall's centre along its horizontal axis, ``bottom``/``top``
    heights); outside, a ``sunsky`` sky or a ``constant`` one and a ground
    plane; ``lamps``: discs under the ceiling (``x``, ``y``, ``radius``,
    ``radiance`` RGB).  The camera stands at ``room["camera"]`` (x, y, z).
    Six 90° perspective views (one per OpenGL cube face, mirrored into the
    face layout of :func:`renderer.sh.cubemap_directions`) are rendered and
    resampled with :func:`cube_to_equirect`.

    Parameters
    ----------
    room : dict
        The room, as in the manifest's ``generator.room``.
    face_size : int
        Cube-face size in texels.
    spp : int
        Paths per texel.
    seed : int
        Mitsuba's sampler seed (the render is deterministic for a seed).
    height, width : int
        Panorama size.

    Returns
    -------
    (height, width, 3) float32 linear radiance (the sky model's units; lamp
    radiances are in the same units), equirect in :mod:`renderer.panorama`'s
    convention.
    """
    mi = _mitsuba()
    scene = _room_scene(mi, room)
    cam = np.asarray(room["camera"], dtype=np.float64)
    n = int(face_size)
    faces = {}
    for face in CUBE_FACES:
        def world(sc, tc, face=face):
            return GL_TO_WORLD @ _gl_face_table(face, np.asarray(sc, dtype=np.float64), np.asarray(tc, dtype=np.float64))
        forward = world(0.0, 0.0)
        up = world(0.0, -1.0) - world(0.0, 1.0)  # towards row 0
        scene["sensor"] = {
            "type": "perspective", "fov": 90.0, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f.look_at(origin=cam.tolist(), target=(cam + forward).tolist(),
                                                     up=up.tolist()),
            "film": {"type": "hdrfilm", "width": n, "height": n, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": int(spp)}}
        s = mi.load_dict(scene)
        img = np.array(mi.render(s, seed=int(seed)), dtype=np.float32)[..., :3]
        # Mitsuba's image x axis runs the other way round from the GL face's s axis
        # for a camera with this up vector: check on one ray, flip when needed.
        ray, _ = s.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(0.9, 0.5), mi.Point2f(0.5, 0.5))
        want = world(0.8, 0.0)
        if float(np.dot(np.array(ray.d, dtype=np.float64), want / np.linalg.norm(want))) < 0.99:
            img = img[:, ::-1]
        faces[face] = np.ascontiguousarray(img)
    return cube_to_equirect(faces, height, width)

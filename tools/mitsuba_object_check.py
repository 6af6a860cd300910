"""Object brightness of the real-time colour layer against a Mitsuba 3 path tracing.

A bundled object (resources/objects) with a uniform Lambertian albedo of 0.8
stands at the origin on a floor (a 400 m square: the infinite plane z = 0 as
far as the object can tell) under a soft sky whose radiance is exactly an
order-3 SH, ``L(ω) = Σ c_i Y_i(ω)`` (:func:`sky_lighting`), given to Mitsuba
as an equirectangular environment map.  Both render the same camera
(:class:`renderer.camera.PhotoCamera`: Mitsuba's ``perspective`` sensor with
``fov_axis = "y"`` at the camera's pose); the figure is the mean luminance of
the pixels our alpha layer marks as fully covered.

For each floor Mitsuba renders (path tracer, ``max_depth`` 3 = the direct
light and one bounce, the reach of our first-bounce model):

* ``black``: a floor of albedo 0, the direct light alone;
* ``diffuse``: Lambertian, albedo 0.5 (the reference floor, SPEC section 1);
* ``glossy``: GGX (α = 0.25) of reflectance 0.5 without Fresnel
  (``roughconductor``, ``material = "none"``), the glossy reference floor;
* ``mirror``: a perfect mirror of reflectance 0.5 (``conductor``).

Ours: ``ours_direct`` is the colour layer without the floor bounce
(``bounce_albedo = 0``, the colour layer before the bounce was added),
``ours`` with the Lambertian bounce of albedo 0.5 (the default), whatever
the floor (our model knows only the diffuse one).

Conventions that are easy to get wrong, checked here: Mitsuba's envmap
has +Y up and maps direction ``(sin φ sin θ, cos θ, −cos φ sin θ)`` to
``(u, v) = (φ / 2π, θ / π)``; our world is Z up, so the map is made in
Mitsuba's frame and turned by ``to_world`` (:data:`ENV_TO_WORLD`), and
:func:`envmap_radiance` reads it back through Mitsuba for a test
(``tests/test_floor_bounce.py``).  The object's pixels are matched by the
intersection over union of the two renderers' silhouettes (``mask_iou``).

Run ``.venv/bin/python tools/mitsuba_object_check.py`` (options: ``--spp``,
``--objects``, ``--floors``, ``--depth``) to print the table.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from renderer.camera import PhotoCamera  # noqa: E402
from renderer.sh import COSINE_LOBE, RGB_TO_LUMA, SH_BAND, sh_basis, window_lighting  # noqa: E402

#: Mitsuba variant (scalar_rgb works everywhere; llvm_ad_rgb is faster when it loads).
VARIANT = os.environ.get("NEUCOMP_MITSUBA_VARIANT", "scalar_rgb")
#: Camera of the check: the paper's kind of photo camera, nearer the object.
CAMERA = PhotoCamera(fov_y_deg=40.0, height_mm=250.0, pitch_deg=30.0)
#: Image size of the check (width, height), px.
SIZE = (160, 120)
#: Uniform albedo of the object.
OBJECT_ALBEDO = 0.8
#: Albedo (reflectance) of every floor but the black one.
FLOOR_ALBEDO = 0.5
#: Half-width of the floor square, mm.
FLOOR_HALF_MM = 2.0e5
#: Environment map size (height, width); the SH radiance is smooth.
ENV_SIZE = (128, 256)
#: Mitsuba's envmap frame (+Y up) to our world (Z up): local x -> x, y -> z, z -> -y.
ENV_TO_WORLD = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0, 0.0],
                         [0.0, 1.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])
FLOORS = ("black", "diffuse", "glossy", "mirror")


def _mi():
    import mitsuba as mi
    if mi.variant() is None:
        mi.set_variant(VARIANT)
    return mi


#: The check's lightings: ambient radiance and a clamped-cosine lobe (weight, direction).
LIGHTINGS = {"sky": (0.6, 2.0, (0.45, -0.35, 0.82)),      # soft sky, key light high to the right
             "low": (0.15, 4.0, (0.8, -0.4, 0.35))}       # dim sky, key light low (20 degrees) to the right


def sky_lighting(kind: str = "sky") -> np.ndarray:
    """One of :data:`LIGHTINGS`: an ambient radiance plus a clamped-cosine lobe, windowed.

    ``"sky"`` (the default): radiance 0.6 from everywhere plus a lobe of
    weight 2 from (0.45, -0.35, 0.82) (high, to the right, towards the
    camera); ``"low"``: 0.15 plus a lobe of weight 4 from 20 degrees above
    the horizon.  Windowed (:func:`renderer.sh.window_lighting`) so the
    radiance is non-negative everywhere.  Returns c (9,) float64, world frame.
    """
    amb, weight, direction = LIGHTINGS[kind]
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    ambient = np.eye(9)[0] * amb / sh_basis(np.zeros(3))[0]
    c, _ = window_lighting(ambient + weight * COSINE_LOBE[SH_BAND] * sh_basis(d))
    return c


def envmap_image(c: np.ndarray, size: tuple[int, int] = ENV_SIZE) -> np.ndarray:
    """Equirectangular map (H, W, 3) float32 of ``L(ω) = Σ c_i Y_i(ω)`` in Mitsuba's envmap layout.

    Texel (j, k) centre ``(u, v) = ((k + 0.5)/W, (j + 0.5)/H)`` is Mitsuba's
    local direction ``(sin φ sin θ, cos θ, −cos φ sin θ)``, φ = 2πu, θ = πv,
    i.e. the world direction :data:`ENV_TO_WORLD` times it.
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


def _envmap_dict(c: np.ndarray) -> dict:
    mi = _mi()
    return {"type": "envmap", "bitmap": mi.Bitmap(envmap_image(c)),
            "to_world": mi.ScalarTransform4f(ENV_TO_WORLD.tolist())}


def envmap_radiance(c: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Radiance (M,) that Mitsuba's environment emitter made of ``c`` sends from world directions (M, 3)."""
    mi = _mi()
    emitter = mi.load_dict(_envmap_dict(c))
    out = []
    for d in np.asarray(dirs, np.float64):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.ScalarVector3f(*(-d / np.linalg.norm(d)))
        out.append(float(np.mean(np.array(emitter.eval(si)))))
    return np.array(out)


def _write_ply(path: Path, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> None:
    """Binary PLY with vertex positions and normals (float32) and triangles (int32)."""
    v = np.concatenate([vertices, normals], 1).astype("<f4")
    f = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    f["n"], f["idx"] = 3, faces
    props = "".join(f"property float {k}\n" for k in ("x", "y", "z", "nx", "ny", "nz"))
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n{props}"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(f.tobytes())


def _floor_bsdf(kind: str) -> dict:
    grey = {"type": "rgb", "value": [FLOOR_ALBEDO] * 3}
    if kind == "black":
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    if kind == "diffuse":
        return {"type": "diffuse", "reflectance": grey}
    if kind == "glossy":
        return {"type": "roughconductor", "material": "none", "distribution": "ggx", "alpha": 0.25,
                "specular_reflectance": grey}
    if kind == "mirror":
        return {"type": "conductor", "material": "none", "specular_reflectance": grey}
    raise ValueError(f"floor: expected one of {FLOORS}, got {kind!r}")


def _sensor(camera: PhotoCamera, width: int, height: int, spp: int, alpha: bool = False) -> dict:
    mi = _mi()
    pose = camera.pose()
    eye, forward, up = pose[:3, 3], -pose[:3, 2], pose[:3, 1]
    return {"type": "perspective", "fov_axis": "y", "fov": float(camera.fov_y_deg),
            "near_clip": 1.0, "far_clip": 1e7,
            "to_world": mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=(eye + forward).tolist(),
                                                       up=up.tolist()),
            "sampler": {"type": "independent", "sample_count": int(spp), "seed": 1},
            "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                     "rfilter": {"type": "box"}, "pixel_format": "rgba" if alpha else "rgb"}}


def render_mitsuba(mesh_path: Path, c: np.ndarray, floor: str | None, camera: PhotoCamera = CAMERA,
                   size: tuple[int, int] = SIZE, spp: int = 128, max_depth: int = 3) -> np.ndarray:
    """Mitsuba's image (H, W, 3) float32 of the object on a floor, or its alpha (H, W) when ``floor`` is None.

    ``mesh_path``: PLY in world mm (the object placed); ``c``: world lighting (9,).
    """
    mi = _mi()
    w, h = size
    scene = {"type": "scene",
             "object": {"type": "ply", "filename": str(mesh_path), "face_normals": False,
                        "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
                            "type": "rgb", "value": [OBJECT_ALBEDO] * 3}}}},
             "sky": _envmap_dict(c)}
    if floor is None:
        scene["integrator"] = {"type": "depth"}     # its alpha is the surface coverage
        scene["sensor"] = _sensor(camera, w, h, spp, alpha=True)
        return np.array(mi.render(mi.load_dict(scene)))[..., 3]
    scene["integrator"] = {"type": "path", "max_depth": int(max_depth), "hide_emitters": True}
    scene["sensor"] = _sensor(camera, w, h, spp)
    scene["floor"] = {"type": "rectangle", "bsdf": _floor_bsdf(floor),
                      "to_world": mi.ScalarTransform4f().scale([FLOOR_HALF_MM, FLOOR_HALF_MM, 1.0])}
    return np.array(mi.render(mi.load_dict(scene)))[..., :3]


def render_ours(obj, c: np.ndarray, camera: PhotoCamera = CAMERA, size: tuple[int, int] = SIZE,
                bounce_albedos=(0.0, 0.5)) -> tuple[dict, np.ndarray]:
    """Our colour layers (H, W, 3) float32 per bounce albedo, and the alpha (H, W) float32."""
    from renderer.placement import Placement
    from renderer.realtime import LayerRenderer

    w, h = size
    out = {}
    with LayerRenderer() as gl:
        for rho in bounce_albedos:
            layers = gl.render(obj, Placement(), camera, c, w, h, bounce_albedo=rho)
            out[rho] = layers.colour
    return out, layers.alpha[..., 0]


def _luminance(rgb: np.ndarray, mask: np.ndarray) -> float:
    return float((rgb[mask] @ RGB_TO_LUMA).mean())


def compare(name: str, floors=FLOORS, spp: int = 128, max_depth: int = 3, cache_dir=None,
            lighting: str = "sky") -> dict:
    """Mean object luminance, ours against Mitsuba's, for one bundled object.

    Parameters
    ----------
    name : str
        Stem of a file in resources/objects (``sphere``, ``teapot``, ...).
    floors : sequence of str
        Floors Mitsuba renders (:data:`FLOORS`).
    spp : int
        Mitsuba samples per pixel.
    max_depth : int
        Mitsuba's longest path (3: the direct light and one bounce).
    cache_dir : path, optional
        PRT cache folder (the default one when None).
    lighting : str
        A key of :data:`LIGHTINGS`.

    Returns
    -------
    dict
        ``pixels`` (count of fully covered pixels compared), ``mask_iou``,
        ``ours_direct`` and ``ours`` (our colour layer without and with the
        diffuse bounce), ``floors``: per floor ``{"mitsuba", "ours",
        "ours_direct"}`` (mean luminance, linear), ``seconds``.
    """
    from renderer.objects import load_object
    from renderer.realtime import prepare_object
    from resources import RESOURCES_DIR

    t0 = time.perf_counter()
    mesh = load_object(RESOURCES_DIR / "objects" / f"{name}.ply", albedo=[OBJECT_ALBEDO] * 3)
    obj = prepare_object(mesh, cache_dir=cache_dir)
    c = sky_lighting(lighting)
    colours, alpha = render_ours(obj, c)
    inside = alpha >= 1.0
    result = {"object": name, "pixels": int(inside.sum()), "ours_direct": _luminance(colours[0.0], inside),
              "ours": _luminance(colours[0.5], inside), "floors": {}}
    with tempfile.TemporaryDirectory(prefix="neucomp-mitsuba-") as tmp:
        path = Path(tmp) / f"{name}.ply"
        _write_ply(path, mesh.vertices, obj.prt.normals, mesh.faces)   # placed at the origin, yaw 0
        m_alpha = render_mitsuba(path, c, None, spp=16)
        a, b = alpha > 0.5, m_alpha > 0.5
        result["mask_iou"] = float((a & b).sum() / max((a | b).sum(), 1))
        for floor in floors:
            img = render_mitsuba(path, c, floor, spp=spp, max_depth=max_depth)
            result["floors"][floor] = {"mitsuba": _luminance(img, inside), "ours": result["ours"],
                                       "ours_direct": result["ours_direct"]}
    result["seconds"] = time.perf_counter() - t0
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--objects", nargs="+", default=["sphere", "teapot"])
    p.add_argument("--floors", nargs="+", default=list(FLOORS), choices=FLOORS)
    p.add_argument("--spp", type=int, default=128)
    p.add_argument("--depth", type=int, default=3, help="Mitsuba max_depth (3: direct + one bounce)")
    p.add_argument("--lighting", default="sky", choices=sorted(LIGHTINGS))
    args = p.parse_args(argv)
    print(f"camera {CAMERA}, {SIZE[0]}x{SIZE[1]}, Mitsuba {VARIANT} {args.spp} spp max_depth {args.depth}; "
          f"object albedo {OBJECT_ALBEDO}, floor albedo {FLOOR_ALBEDO}")
    print(f"lighting {args.lighting}: c = {np.array2string(sky_lighting(args.lighting), precision=4)}")
    print(f"{'object':8} {'floor':8} {'mitsuba':>9} {'before':>9} {'ratio':>7} {'after':>9} {'ratio':>7}")
    for name in args.objects:
        r = compare(name, floors=args.floors, spp=args.spp, max_depth=args.depth, lighting=args.lighting)
        for floor, row in r["floors"].items():
            m = row["mitsuba"]
            print(f"{name:8} {floor:8} {m:9.4f} {row['ours_direct']:9.4f} {row['ours_direct'] / m:7.3f} "
                  f"{row['ours']:9.4f} {row['ours'] / m:7.3f}")
        print(f"{'':8} ({r['pixels']} pixels, silhouette IoU {r['mask_iou']:.3f}, {r['seconds']:.1f} s)")
    print("before: colour layer without the floor bounce (bounce_albedo=0); after: with the Lambertian "
          f"bounce of albedo {FLOOR_ALBEDO} (the default); ratio = ours / Mitsuba")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

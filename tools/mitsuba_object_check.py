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
The scene set-up (envmap frame, sensor, floors, PLY writing) lives in
``tools/mitsuba_scene.py``, shared with ``tools/mitsuba_insertion.py``.

Run ``.venv/bin/python tools/mitsuba_object_check.py`` (options: ``--spp``,
``--objects``, ``--floors``, ``--depth``) to print the table.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, Path(__file__).resolve().parent):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from renderer.camera import PhotoCamera  # noqa: E402
from renderer.sh import RGB_TO_LUMA  # noqa: E402

# The scene set-up shared with tools/mitsuba_insertion.py (envmap frame, camera, floors).
from mitsuba_scene import (  # noqa: E402,F401  (re-exported: tests/test_floor_bounce.py uses them)
    ENV_TO_WORLD, FLOOR_ALBEDO, FLOORS, LIGHTINGS, VARIANT, envmap_dict, envmap_image,
    envmap_radiance, floor_dict, mitsuba, sensor, sky_lighting, write_ply)

#: Camera of the check: the paper's kind of photo camera, nearer the object.
CAMERA = PhotoCamera(fov_y_deg=40.0, height_mm=250.0, pitch_deg=30.0)
#: Image size of the check (width, height), px.
SIZE = (160, 120)
#: Uniform albedo of the object.
OBJECT_ALBEDO = 0.8


def render_mitsuba(mesh_path: Path, c: np.ndarray, floor: str | None, camera: PhotoCamera = CAMERA,
                   size: tuple[int, int] = SIZE, spp: int = 128, max_depth: int = 3) -> np.ndarray:
    """Mitsuba's image (H, W, 3) float32 of the object on a floor, or its alpha (H, W) when ``floor`` is None.

    ``mesh_path``: PLY in world mm (the object placed); ``c``: world lighting (9,).
    """
    mi = mitsuba()
    w, h = size
    scene = {"type": "scene",
             "object": {"type": "ply", "filename": str(mesh_path), "face_normals": False,
                        "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
                            "type": "rgb", "value": [OBJECT_ALBEDO] * 3}}}},
             "sky": envmap_dict(c)}
    if floor is None:
        scene["integrator"] = {"type": "depth"}     # its alpha is the surface coverage
        scene["sensor"] = sensor(camera, w, h, spp, alpha=True)
        return np.array(mi.render(mi.load_dict(scene)))[..., 3]
    scene["integrator"] = {"type": "path", "max_depth": int(max_depth), "hide_emitters": True}
    scene["sensor"] = sensor(camera, w, h, spp)
    scene["floor"] = floor_dict(floor)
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
        write_ply(path, mesh.vertices, obj.prt.normals, mesh.faces)   # placed at the origin, yaw 0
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

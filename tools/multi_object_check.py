"""Several objects: the real-time layers against the dataset's path tracer (issue 16).

Each case is a scene of the dataset generator (:mod:`datagen.scene`): 2 to 4
star-shaped objects of 250-500 mm drawn and placed on the floor by its own
``_draw_objects`` / ``_place`` (the training scenes' shapes and layout; with
``--layout close``, the default, the same objects stand in a row 20-60 mm
apart, where they shadow each other),
Lambertian, one albedo, under a sun-and-sky SH lighting (a windowed
directional lobe 25-65 degrees high plus a sky term), seen by a camera 600-
900 mm high pitched 25-40 degrees down.  Cases are seeded from 9000 up:
the datasets use other seeds and these scenes are not in any training set.

The path tracer (:mod:`datagen.tracer`, open3d's Embree, 64 paths per
pixel, two scattering events) renders its FG pass with all the objects as
the one foreground: it has every occlusion between them exactly.  The
real-time renderer draws the same objects as a scene
(:meth:`renderer.realtime.LayerRenderer.render_scene`), with and without
the objects' shadows on each other (``mutual_shadows``), floor bounce off
(the FG pass's placeholder floor sends no light back).

Figures per case (mean absolute differences, L1):

- ``A``: alpha over the whole image;
- ``C``: the colour on pixels both renderers cover fully (3 x 3 box filtered
  against the tracer's noise), against the tracer's direct light (one
  scattering event: PRT has no interreflection), relative to the mean
  colour there, and the same without the mutual shadows; then both on the
  pixels where the mutual shadows change the colour by more than 2 %;
- ``S``: the raw diffuse shadow (Eq. 11) on floor pixels neither covers;
- ``m``: the mirror silhouette (fraction of mirror rays that meet an object)
  on the whole image.

Run: ``.venv/bin/python tools/multi_object_check.py [--cases 8] [--size 128]``.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: First seed of the cases (the datasets use other seeds).
SEED0 = 9000
ALBEDO = (0.7, 0.6, 0.5)


def sun_sky_lighting(rng: np.random.Generator) -> np.ndarray:
    """A monochrome SH lighting (9,): a directional lobe, windowed against ringing, plus sky."""
    from renderer.sh import SH_COUNT, sh_basis
    elevation = math.radians(rng.uniform(25.0, 65.0))
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    s = np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                  math.sin(elevation)])
    band = np.array([1.0, 0.55, 0.55, 0.55, 0.15, 0.15, 0.15, 0.15, 0.15])
    c = 2.0 * sh_basis(s) * band
    c[0] += rng.uniform(0.8, 1.6) / 0.282095 * 0.5
    assert c.shape == (SH_COUNT,)
    return c


def _close_up(shapes, positions, gap_mm: float):
    """The same objects in a row along x, ``gap_mm`` apart (box to box), centred on the
    first position: close enough to shadow each other."""
    widths = [float(np.ptp(v[:, 0])) for v, _, _, _ in shapes]
    x = -0.5 * (sum(widths) + gap_mm * (len(widths) - 1))
    y0 = positions[0][1]
    out = []
    for w in widths:
        out.append((x + 0.5 * w, y0))
        x += w + gap_mm
    return out


def build_case(seed: int, prt_cache: Path, layout: str = "dataset"):
    """One case: (PlacedObject list, PhotoCamera, lighting (9,), datagen Scene).

    ``layout`` "dataset": the generator's placement; "close": the same objects
    in a row 20-60 mm apart (see :func:`_close_up`)."""
    from datagen.lighting import SceneLighting
    from datagen.scene import CameraSpec, Floor, Scene, SurfaceMaterial, _draw_objects, _place, make_object
    from renderer.camera import PhotoCamera
    from renderer.multi_object import PlacedObject
    from renderer.objects import Mesh
    from renderer.placement import Placement
    from renderer.realtime import prepare_object

    rng = np.random.default_rng(seed)
    while True:
        shapes = _draw_objects(rng)
        positions = _place(rng, shapes)
        if positions is not None:
            break
    if layout == "close":
        positions = _close_up(shapes, positions, float(rng.uniform(20.0, 60.0)))
    placed, scene_objects = [], []
    for k, ((v, f, size, _yaw), p) in enumerate(zip(shapes, positions)):
        so = make_object(v, f, SurfaceMaterial(0.5, f0=0.0, albedo=ALBEDO), position=p, size_mm=size, bake=False)
        centre = np.array([p[0], p[1], 0.0])
        local = so.vertices.astype(np.float64) - centre               # object frame: on z = 0 at its centre
        mesh = Mesh(local, so.faces, np.tile(ALBEDO, (len(local), 1)), name=f"star{k}")
        obj = prepare_object(mesh, cache_dir=prt_cache, vertex_samples=256, floor_samples=1024, grid_size=64)
        placement = Placement(x_mm=float(p[0]), y_mm=float(p[1]))
        placed.append(PlacedObject(f"star{k}", obj, placement))
        scene_objects.append(so)
    height = float(rng.uniform(600.0, 900.0))
    camera = PhotoCamera(fov_y_deg=47.0, height_mm=height, pitch_deg=float(rng.uniform(25.0, 40.0)))
    c = sun_sky_lighting(rng)
    merged = _merged(scene_objects)
    scene = Scene([merged], 0, Floor(SurfaceMaterial(0.5)), CameraSpec(tuple(camera.position()), camera.fov_y_deg),
                  SceneLighting(c, c, {}, [], 1.0))
    return placed, camera, c, scene


def _merged(objects):
    """The objects as one foreground object (the FG pass has one)."""
    from datagen.scene import SceneObject
    v = np.concatenate([o.vertices for o in objects])
    offsets = np.cumsum([0] + [len(o.vertices) for o in objects[:-1]])
    f = np.concatenate([o.faces + off for o, off in zip(objects, offsets)]).astype(np.int32)
    n = np.concatenate([o.normals for o in objects])
    return SceneObject(v.astype(np.float32), f, n.astype(np.float32), objects[0].material)


def _box3(a: np.ndarray) -> np.ndarray:
    import cv2
    return cv2.blur(np.ascontiguousarray(a, np.float32), (3, 3), borderType=cv2.BORDER_REPLICATE)


def compare(placed, camera, c, scene, size: int = 128, spp: int = 64, renderer=None) -> dict:
    """The figures of one case (see the module notes) and the two renders' layers."""
    import cv2
    from datagen.tracer import PathTracer, RenderSettings
    from renderer.realtime import LayerRenderer

    own = renderer is None
    r = LayerRenderer() if own else renderer
    try:
        rt = r.render_scene(placed, camera, c, size, size, short_side=size, bounce_albedo=0.0)
        alone = r.render_scene(placed, camera, c, size, size, short_side=size, bounce_albedo=0.0,
                               mutual_shadows=False)
    finally:
        if own:
            r.delete()
    pt = PathTracer(scene, RenderSettings(size, size, spp, max_bounces=2), seed=1).render(passes=("FG",))
    # Direct light only for C (PRT has no interreflection, the objects' on each other included).
    pt1 = PathTracer(scene, RenderSettings(size, size, spp, max_bounces=1), seed=1).render(passes=("FG",))
    cf = c.astype(np.float32)

    def relit(a):
        return np.tensordot(cf, a, axes=(0, 0))

    a_rt, a_pt = rt.alpha[..., 0], pt["A"][..., 0]
    inside = cv2.erode(((a_rt > 0.999) & (a_pt > 0.999)).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    c_pt = np.stack([_box3(relit(pt1["C"])[..., k]) for k in range(3)], -1)[inside]
    c_rt = np.stack([_box3(rt.colour[..., k]) for k in range(3)], -1)[inside]
    c_alone = np.stack([_box3(alone.colour[..., k]) for k in range(3)], -1)[inside]
    scale = float(c_pt.mean()) if inside.any() else 1.0
    # Where the mutual shadows change the colour by more than 2 % of the mean.
    shaded = np.abs(c_rt - c_alone).mean(-1) > 0.02 * scale
    floor = (a_rt < 1e-3) & (a_pt < 1e-3)
    s_pt = relit(pt["Sdiffn"])[..., 0] / relit(pt["Sdiffd"])[..., 0]
    m_pt = pt["SspecB"][0][..., 0] / (0.5 * 0.282095)
    return {
        "objects": len(placed),
        "A": float(np.abs(a_rt - a_pt).mean()),
        "C": float(np.abs(c_rt - c_pt).mean() / scale) if inside.any() else float("nan"),
        "C_alone": float(np.abs(c_alone - c_pt).mean() / scale) if inside.any() else float("nan"),
        "C_ratio": float(c_rt.mean() / scale) if inside.any() else float("nan"),
        "C_alone_ratio": float(c_alone.mean() / scale) if inside.any() else float("nan"),
        "C_shaded": float(np.abs(c_rt - c_pt)[shaded].mean() / scale) if shaded.any() else float("nan"),
        "C_shaded_alone": float(np.abs(c_alone - c_pt)[shaded].mean() / scale) if shaded.any() else float("nan"),
        "shaded_pixels": int(shaded.sum()),
        "S": float(np.abs(rt.raw_shadow[..., 0] - s_pt)[floor].mean()),
        "S_max": float(s_pt[floor].max()),
        "m": float(np.abs(rt.mirror_coverage[..., 0] - m_pt).mean()),
        "pixels": int(inside.sum()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", type=int, default=8)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--layout", choices=("dataset", "close"), default="close",
                   help="the generator's placement, or the same objects in a row 20-60 mm apart (default)")
    args = p.parse_args(argv)
    from renderer.realtime import LayerRenderer
    rows = []
    with tempfile.TemporaryDirectory() as tmp, LayerRenderer() as r:
        for k in range(args.cases):
            t = time.perf_counter()
            case = build_case(SEED0 + k, Path(tmp), args.layout)
            row = compare(*case, size=args.size, spp=args.spp, renderer=r)
            rows.append(row)
            print(f"seed {SEED0 + k}: {row['objects']} objects  A {row['A']:.4f}  C {row['C']:.4f} "
                  f"(alone {row['C_alone']:.4f}; mean ratio {row['C_ratio']:.3f}, alone {row['C_alone_ratio']:.3f})  "
                  f"shaded {row['shaded_pixels']} px: {row['C_shaded']:.4f} (alone {row['C_shaded_alone']:.4f})  "
                  f"S {row['S']:.4f} (max {row['S_max']:.2f})  m {row['m']:.4f}  [{time.perf_counter() - t:.0f} s]",
                  flush=True)
    print("\n| figure (L1) | mean | max |\n|---|---|---|")
    for key, label in (("A", "alpha A, whole image"), ("C", "colour C, object pixels (relative)"),
                       ("C_alone", "colour C without mutual shadows (relative)"),
                       ("C_shaded", "colour C where the mutual shadows matter (relative)"),
                       ("C_shaded_alone", "the same pixels without mutual shadows (relative)"),
                       ("S", "raw shadow S_diff, floor pixels"), ("m", "mirror silhouette, whole image")):
        vals = np.array([row[key] for row in rows])
        print(f"| {label} | {np.nanmean(vals):.4f} | {np.nanmax(vals):.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

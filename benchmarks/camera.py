"""``neucomp bench camera``: the camera estimate against photos with known cameras.

Groups (every photo generated on the fly, none stored; seeds fixed):

- ``render indoor`` / ``render outdoor``: :mod:`renderer.camera_scenes` rooms
  and streets, 640 px long side, cameras uniform in FOV 35-75, pitch 5-45,
  roll +-10 degrees (:func:`renderer.camera_scenes.random_camera`), the
  scene turned by a yaw uniform in +-45 degrees.
- ``render 256 px``, ``render 1024 px``, ``render 4K``: the same at those
  long sides (4K: 3840 x 2160), indoor and outdoor alternately.
- ``render + EXIF fov``: the indoor renders with their true FOV given, as a
  photo's EXIF would (pitch and roll from the lines at a known focal length).
- ``panorama crops``: pinhole crops (same camera range, random yaw) of the
  man-made panoramas of the lighting library (:data:`LINE_RICH`), each at
  the sharpness its source supports (:func:`renderer.camera_truth.native_crop_size`
  from :data:`SOURCE_WIDTH`; the server corridor from its 4096 x 2048
  original); rows for the line-rich ones (:func:`renderer.camera_truth.true_line_support`:
  the **true** camera explains at least 12 LSD segments on the vertical and
  12 on one horizontal direction; ``(FLD)``: the same with the estimator's
  own detector, for comparison), for the tuning half and the evaluation
  half of the scenes (:data:`TUNING`, :data:`EVALUATION`: sorted names,
  even and odd places); ``crops + EXIF fov``: the same crops with their true
  FOV given.
- ``line-free``: crops of the sky and foliage panoramas (:data:`LINE_FREE`)
  and uniform noise; here the answer should be ``none``.

Errors are |estimate - truth| in degrees; roll is compared in the issue's
sign (the truth is ``-PhotoCamera.roll_deg``).  The medians are over the
values given (a null is counted in the answer rate, not as an error).  A
photo is *answered* when pitch and roll are given; a FOV left null (the
lines fix the horizon but not the focal length) still counts as answered and
shows in ``fov_rate``.
"""
from __future__ import annotations

import os
import time

import numpy as np

#: panoramas of the lighting library full of straight edges (buildings, rooms), sorted
LINE_RICH = ("blender__city", "blender__courtyard", "blender__interior", "maniskill__server_corridor",
             "open3d__crossroads", "open3d__hall", "open3d__konzerthaus", "polyhaven__empty_warehouse_01",
             "polyhaven__potsdamer_platz", "polyhaven__st_fagans_interior", "polyhaven__studio_small_03",
             "qt3d__cedar_bridge")
#: the scenes the estimator's settings may be tuned on (even places of the sorted names) ...
TUNING = LINE_RICH[0::2]
#: ... and those kept for evaluation only (odd places)
EVALUATION = LINE_RICH[1::2]
#: the equirect width (pixels) whose density the source of each panorama has; a cube map
#: of n pixels a face counts as 4 n (open3d's 256, qt3d's 128); others are 1024 x 512 originals
SOURCE_WIDTH = {"maniskill__server_corridor": 4096, "qt3d__cedar_bridge": 512}
#: panoramas with no straight edges where a camera looks: skies, fields, forest
LINE_FREE = ("sunsky__00", "sunsky__05", "sunsky__10", "sunsky__15", "polyhaven__autumn_field_puresky",
             "blender__forest", "polyhaven__forest_slope")
#: crops per line-rich scene (full run)
CROPS_PER_SCENE = 16
#: the order of the table's rows
ORDER = ("render indoor", "render outdoor", "render + EXIF fov", "render 256 px", "render 1024 px", "render 4K",
         "panorama crops", "crops line-rich", "crops line-rich (FLD)", "crops tuning half",
         "crops tuning half line-rich", "crops evaluation half", "crops evaluation half line-rich",
         "crops + EXIF fov", "crops + EXIF fov line-rich", "line-free")


def _errors(est, cam) -> dict:
    truth = {"pitch_deg": cam.pitch_deg, "roll_deg": -cam.roll_deg, "fov_y_deg": cam.fov_y_deg}
    out = {k: (None if getattr(est, k) is None else abs(getattr(est, k) - t)) for k, t in truth.items()}
    out["answered"] = est.pitch_deg is not None and est.roll_deg is not None
    out["none"] = est.source == "none"
    return out


def _source_panorama(entry, notes: list) -> np.ndarray:
    """The sharpest copy of a library panorama: the original of an equirect file
    sharper than the cache's 1024 x 512 (the server corridor), else the cache's."""
    from renderer.image_io import read_image
    stem = os.path.splitext(os.path.basename(entry.path))[0]
    if SOURCE_WIDTH.get(stem, 1024) > 1024:
        from datagen.light_library import load_manifest, resolve_cache_dir
        rel = next(e["path"] for e in load_manifest()["entries"] if e["name"] == entry.name)
        orig = resolve_cache_dir() / "extracted" / f"{entry.package}-{entry.version}" / rel
        if orig.is_file():
            return read_image(orig, max_pixels=16384 * 8192).rgb[..., :3]
        notes.append(f"{entry.name}: original {orig} missing, cropped from the 1024 x 512 cache")
    return read_image(entry.path).rgb


def _renders(quick: bool, rng):
    from renderer.camera_scenes import aspect_size, random_camera, render_scene
    n = 1 if quick else 12
    side = 320 if quick else 640
    indoor = []
    for kind in ("indoor",) if quick else ("indoor", "outdoor"):
        for i in range(n):
            cam = random_camera(rng)
            w, h = aspect_size(side, rng)
            img = render_scene(kind, cam, w, h, seed=1000 + i, yaw_deg=float(rng.uniform(-45, 45)))
            if kind == "indoor":
                indoor.append((img, cam))
            yield (f"render {kind}",), img, cam, None, {}
    for img, cam in indoor:
        yield ("render + EXIF fov",), img, cam, cam.fov_y_deg, {}
    if quick:
        return
    for side, count in ((256, n), (1024, n // 2), (3840, 4)):
        for i in range(count):
            cam = random_camera(rng)
            w, h = (3840, 2160) if side == 3840 else aspect_size(side, rng)
            kind = ("indoor", "outdoor")[i % 2]
            name = "4K" if side == 3840 else f"{side} px"
            img = render_scene(kind, cam, w, h, seed=2000 + i, yaw_deg=float(rng.uniform(-45, 45)))
            yield (f"render {name}",), img, cam, None, {}


def _crops(quick: bool, rng, notes: list):
    from datagen.light_library import library_entries
    from renderer.camera_scenes import random_camera
    from renderer.camera_truth import native_crop_size, sharp_crop, true_line_support
    from renderer.errors import InputError
    from renderer.vanishing import detect_segments
    try:
        entries = {os.path.splitext(os.path.basename(e.path))[0]: e for e in library_entries()}
    except InputError as exc:      # no library: the renders and the noise are still measured
        entries = {}
        notes.append(f"panorama groups skipped: {exc}")
    scenes = LINE_RICH[:2] if quick else LINE_RICH
    crops = []
    for name in scenes:
        if name not in entries:
            continue
        pano = _source_panorama(entries[name], notes)
        for _ in range(1 if quick else CROPS_PER_SCENE):
            cam, yaw = random_camera(rng), float(rng.uniform(0, 360))
            size = native_crop_size(cam.fov_y_deg, SOURCE_WIDTH.get(name, 1024))
            img = sharp_crop(pano, cam, yaw, size)
            # line-rich by the truth and an independent detector (LSD; the estimator uses FLD),
            # and for comparison by the estimator's own detector
            rich = true_line_support(detect_segments(img, detector="lsd"), cam, size)["line_rich"]
            rich_fld = true_line_support(detect_segments(img, detector="fld"), cam, size)["line_rich"]
            half = "crops tuning half" if name in TUNING else "crops evaluation half"
            groups = ("panorama crops", half) + (("crops line-rich", half + " line-rich") if rich else ()) \
                + (("crops line-rich (FLD)",) if rich_fld else ())
            info = {"line_rich": rich, "long_side": max(size), "scene": name}
            yield groups, img, cam, None, info
            crops.append((img, cam, rich, info))
    for img, cam, rich, info in crops[:1] if quick else crops:
        yield ("crops + EXIF fov",) + (("crops + EXIF fov line-rich",) if rich else ()), img, cam, cam.fov_y_deg, info
    for name in LINE_FREE[-1:] if quick else LINE_FREE:
        if name not in entries:
            continue
        pano = _source_panorama(entries[name], notes)
        for _ in range(1 if quick else 3):
            cam, yaw = random_camera(rng), float(rng.uniform(0, 360))
            img = sharp_crop(pano, cam, yaw, native_crop_size(cam.fov_y_deg, 1024))
            yield ("line-free",), img, None, None, {}
    for i in range(0 if quick else 4):
        yield ("line-free",), np.random.default_rng(i).uniform(0, 1, (480, 640, 3)).astype(np.float32), None, \
            None, {}


def _groups(quick: bool, notes: list):
    """Yield (group names, photo rgb, true PhotoCamera or None, exif fov or None, info)."""
    rng = np.random.default_rng(16)
    yield from _renders(quick, rng)
    yield from _crops(quick, np.random.default_rng(17), notes)


def bench_camera(quick: bool | None = None) -> dict:
    """Run the benchmark; return the figures (``print_bench_camera`` prints the table).

    ``quick`` (or ``NEUCOMP_BENCH_QUICK=1``) measures a handful of photos (one
    320 px room, with and without its FOV; one crop of each half; one forest
    crop): a real run of each kind of group in a few seconds.
    """
    from renderer.camera_estimate import estimate_camera
    from renderer.camera_truth import AZIMUTH_EXCLUSIVE_DEG, LINE_RICH_MIN, SUPPORT_DEG
    from renderer.exif_camera import ExifFov
    if quick is None:
        quick = os.environ.get("NEUCOMP_BENCH_QUICK", "") not in ("", "0")
    rows: dict[str, list] = {}
    start = time.perf_counter()
    notes: list[str] = []
    sides, scenes = [], {}
    for groups, img, cam, fov, info in _groups(quick, notes):
        exif = None if fov is None else ExifFov(float(fov), route="35mm")
        est = estimate_camera(img, exif)
        if cam is None:
            row = {"none": est.source == "none", "answered": est.pitch_deg is not None}
        else:
            row = _errors(est, cam)
        row["line_rich"] = bool(info.get("line_rich", False))
        if "long_side" in info and fov is None:
            sides.append(info["long_side"])
            sc = scenes.setdefault(info["scene"], {"crops": 0, "line_rich": 0, "answered": 0,
                                                   "answered_line_rich": 0})
            sc["crops"] += 1
            sc["line_rich"] += int(row["line_rich"])
            sc["answered"] += int(row["answered"])
            sc["answered_line_rich"] += int(row["answered"] and row["line_rich"])
        for group in groups:
            rows.setdefault(group, []).append(row)
    table = []
    for group in sorted(rows, key=lambda g: ORDER.index(g) if g in ORDER else len(ORDER)):
        rs = rows[group]
        def med(key):
            vals = [r[key] for r in rs if r.get(key) is not None]
            return float(np.median(vals)) if vals else None
        table.append({"group": group, "photos": len(rs),
                      "answer_rate": float(np.mean([r["answered"] for r in rs])),
                      "fov_rate": float(np.mean([r.get("fov_y_deg") is not None for r in rs])),
                      "pitch_err": med("pitch_deg"), "roll_err": med("roll_deg"), "fov_err": med("fov_y_deg"),
                      "none_rate": float(np.mean([r["none"] for r in rs])),
                      "line_rich": int(sum(r["line_rich"] for r in rs))})
    return {"groups": table, "seconds": time.perf_counter() - start, "quick": quick, "notes": notes,
            "line_rich_definition": {"detector": "lsd", "support_deg": SUPPORT_DEG, "min_vertical": LINE_RICH_MIN,
                                     "min_horizontal": LINE_RICH_MIN, "exclusive_deg": AZIMUTH_EXCLUSIVE_DEG},
            "tuning_scenes": list(TUNING), "evaluation_scenes": list(EVALUATION),
            "crop_long_side": [int(min(sides)), int(max(sides))] if sides else None, "scenes": scenes}


def print_bench_camera(figures: dict) -> None:
    """Print the table of :func:`bench_camera`."""
    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    def d(v):
        return "–" if v is None else f"{v:.2f}°"
    print(f"{'group':<32} {'photos':>6} {'answer':>7} {'fov given':>9} {'pitch err':>9} {'roll err':>8} "
          f"{'fov err':>7} {'none':>6}")
    for g in figures["groups"]:
        print(f"{g['group']:<32} {g['photos']:>6} {f(g['answer_rate'], '.0%'):>7} {f(g['fov_rate'], '.0%'):>9} "
              f"{d(g['pitch_err']):>9} {d(g['roll_err']):>8} {d(g['fov_err']):>7} "
              f"{f(g['none_rate'], '.0%'):>6}")
    print(f"({figures['seconds']:.0f} s; errors are medians of |estimate - truth| over the values given; "
          f"answered: pitch and roll given)")
    if figures.get("crop_long_side"):
        print(f"crop long sides {figures['crop_long_side'][0]}-{figures['crop_long_side'][1]} px; line-rich: "
              f"the true camera explains >= {figures['line_rich_definition']['min_vertical']} LSD segments "
              f"(within {figures['line_rich_definition']['support_deg']}°) on the vertical and on one horizontal "
              f"direction")
    if figures.get("scenes"):
        print("per scene (crops without EXIF): crops, line-rich, answered, answered line-rich")
        for name, sc in figures["scenes"].items():
            half = "tuning" if name in TUNING else "evaluation"
            print(f"  {name:<32} {half:<10} {sc['crops']:>3} {sc['line_rich']:>3} {sc['answered']:>3} "
                  f"{sc['answered_line_rich']:>3}")
    for note in figures.get("notes", []):
        print(f"note: {note}")
    if "machine" in figures:
        print(f"machine: {figures['machine']}")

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
  line-rich panoramas of the lighting library (:data:`LINE_RICH`) at 320 x 240,
  about the panoramas' own resolution (1024 x 512); ``crops + EXIF fov``:
  the same crops with their true FOV given.
- ``line-free``: crops of the sky and foliage panoramas (:data:`LINE_FREE`)
  and uniform noise; here the answer should be ``none``.

Errors are |estimate - truth| in degrees; roll is compared in the issue's
sign (the truth is ``-PhotoCamera.roll_deg``).  The medians are over the
values given (a null is counted in the answer rate, not as an error).
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

#: panoramas of the lighting library full of straight edges (buildings, rooms)
LINE_RICH = ("blender__city", "blender__courtyard", "blender__interior", "maniskill__server_corridor",
             "open3d__hall", "open3d__konzerthaus", "open3d__crossroads", "polyhaven__empty_warehouse_01",
             "polyhaven__potsdamer_platz", "polyhaven__st_fagans_interior", "polyhaven__studio_small_03",
             "qt3d__cedar_bridge")
#: panoramas with no straight edges where a camera looks: skies, fields, forest
LINE_FREE = ("sunsky__00", "sunsky__05", "sunsky__10", "sunsky__15", "polyhaven__autumn_field_puresky",
             "blender__forest", "polyhaven__forest_slope")


def _errors(est, cam, fov_given: bool = False) -> dict:
    truth = {"pitch_deg": cam.pitch_deg, "roll_deg": -cam.roll_deg, "fov_y_deg": cam.fov_y_deg}
    out = {}
    for k, t in truth.items():
        v = getattr(est, k)
        out[k] = None if v is None else abs(v - t)
    out["answered"] = est.pitch_deg is not None and est.roll_deg is not None
    out["none"] = est.source == "none"
    return out


def _crop_camera(rng):
    from renderer.camera_scenes import random_camera
    return random_camera(rng)


def _groups(quick: bool, notes: list):
    """Yield (group, photo rgb, true PhotoCamera or None, exif fov or None, label)."""
    from renderer.camera_scenes import aspect_size, random_camera, render_scene
    rng = np.random.default_rng(16)
    n = 4 if quick else 12
    indoor = []
    for kind in ("indoor", "outdoor"):
        for i in range(n):
            cam = random_camera(rng)
            w, h = aspect_size(640, rng)
            img = render_scene(kind, cam, w, h, seed=1000 + i, yaw_deg=float(rng.uniform(-45, 45)))
            if kind == "indoor":
                indoor.append((img, cam))
            yield f"render {kind}", img, cam, None, f"{kind} seed {1000 + i}"
    for img, cam in indoor:
        yield "render + EXIF fov", img, cam, cam.fov_y_deg, "indoor"
    for side, count in ((256, n), (1024, n // 2), (3840, 2 if quick else 4)):
        for i in range(count):
            cam = random_camera(rng)
            w, h = (3840, 2160) if side == 3840 else aspect_size(side, rng)
            kind = ("indoor", "outdoor")[i % 2]
            name = "4K" if side == 3840 else f"{side} px"
            img = render_scene(kind, cam, w, h, seed=2000 + i, yaw_deg=float(rng.uniform(-45, 45)))
            yield f"render {name}", img, cam, None, f"{kind} {w}x{h}"
    from datagen.light_library import library_entries
    from renderer.image_io import read_image
    from renderer.panorama import crop_perspective
    from renderer.errors import InputError
    try:
        entries = {os.path.splitext(os.path.basename(e.path))[0]: e for e in library_entries()}
    except InputError as exc:      # no library: the renders and the noise are still measured
        entries = {}
        notes.append(f"panorama groups skipped: {exc}")
    per = 1 if quick else 3
    crops = []
    for group, names in (("panorama crops", LINE_RICH), ("line-free", LINE_FREE)):
        for name in names:
            if name not in entries:
                continue
            pano = read_image(entries[name].path).rgb
            for _ in range(per):
                cam = _crop_camera(rng)
                yaw = float(rng.uniform(0, 360))
                img = crop_perspective(pano, yaw_deg=yaw, pitch_deg=cam.pitch_deg, fov_y_deg=cam.fov_y_deg,
                                       width=320, height=240, roll_deg=cam.roll_deg)
                yield group, img, cam, None, f"{name} yaw {yaw:.0f}"
                if group == "panorama crops":
                    crops.append((img, cam, name))
        if group == "panorama crops":
            for img, cam, name in crops:
                yield "crops + EXIF fov", img, cam, cam.fov_y_deg, name
    for i in range(2 if quick else 4):
        yield "line-free", np.random.default_rng(i).uniform(0, 1, (480, 640, 3)).astype(np.float32), None, None, \
            "noise"


def bench_camera(quick: bool | None = None) -> dict:
    """Run the benchmark; return the figures (``print_bench_camera`` prints the table).

    ``quick`` (or ``NEUCOMP_BENCH_QUICK=1``) uses fewer photos per group.
    """
    from renderer.camera_estimate import estimate_camera
    from renderer.exif_camera import ExifFov
    if quick is None:
        quick = os.environ.get("NEUCOMP_BENCH_QUICK", "") not in ("", "0")
    rows: dict[str, list] = {}
    start = time.perf_counter()
    notes: list[str] = []
    for group, img, cam, fov, _label in _groups(quick, notes):
        exif = None if fov is None else ExifFov(float(fov), route="35mm")
        est = estimate_camera(img, exif)
        if cam is None:
            rows.setdefault(group, []).append({"none": est.source == "none", "answered": est.pitch_deg is not None})
        else:
            rows.setdefault(group, []).append(_errors(est, cam))
    table = []
    for group, rs in rows.items():
        def med(key):
            vals = [r[key] for r in rs if r.get(key) is not None]
            return float(np.median(vals)) if vals else None
        table.append({"group": group, "photos": len(rs),
                      "answer_rate": float(np.mean([r["answered"] for r in rs])),
                      "fov_rate": float(np.mean([r.get("fov_y_deg") is not None for r in rs])),
                      "pitch_err": med("pitch_deg"), "roll_err": med("roll_deg"), "fov_err": med("fov_y_deg"),
                      "none_rate": float(np.mean([r["none"] for r in rs]))})
    return {"groups": table, "seconds": time.perf_counter() - start, "quick": quick, "notes": notes}


def print_bench_camera(figures: dict) -> None:
    """Print the table of :func:`bench_camera`."""
    def f(v, fmt):
        return "–" if v is None else format(v, fmt)
    print(f"{'group':<20} {'photos':>6} {'answer':>7} {'fov given':>9} {'pitch err':>9} {'roll err':>8} "
          f"{'fov err':>7} {'none':>6}")
    for g in figures["groups"]:
        print(f"{g['group']:<20} {g['photos']:>6} {f(g['answer_rate'], '.0%'):>7} {f(g['fov_rate'], '.0%'):>9} "
              f"{f(g['pitch_err'], '.2f'):>8}° {f(g['roll_err'], '.2f'):>7}° {f(g['fov_err'], '.2f'):>6}° "
              f"{f(g['none_rate'], '.0%'):>6}")
    print(f"({figures['seconds']:.0f} s; errors are medians of |estimate - truth| over the values given)")
    for note in figures.get("notes", []):
        print(f"note: {note}")
    if "machine" in figures:
        print(f"machine: {figures['machine']}")


_ = math

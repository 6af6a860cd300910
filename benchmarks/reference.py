"""``neucomp bench reference [--size WxH]``: Neucomp's frame against the physical
reference, a Mitsuba 3 path tracing of the same insertion, at the quality
where Mitsuba's noise equals the network composite's error (issue 21 item 4;
:func:`bench_reference`).

The scene is one of ``tools/mitsuba_insertion.py``'s (its building blocks are
imported from ``tools/mitsuba_insertion.py`` and ``tools/mitsuba_scene.py``,
not copied): the teapot (yaw 30°, scale 2.25) at the floor origin on the
glossy reference floor (GGX α 0.25, reflectance 0.5) under the smooth SH sky
(:func:`mitsuba_scene.sky_lighting`, exact for our order-3 lighting), seen by
the photo camera of SPEC section 1 (:class:`renderer.camera.PhotoCamera`
defaults), at 320×240 by default.  In one run:

a. the truth: Mitsuba's ``path`` integrator (``max_depth`` 8) at
   ``reference_spp`` (512 by default) renders the photo B (no object) and the
   reference (with it), with the same sampler seed, so they agree exactly
   wherever no path meets the object;
b. ours: ``resources/graphs/default.json`` (the shadow and reflection nets)
   through the node engine with B as the photo (an EXR), the camera node set
   to the same camera (mode ``manual``), the object node to the same file,
   place, yaw and scale, and the lighting node to the sky's SH
   coefficients, as ``mitsuba_insertion.run_graph`` sets them.  Its error is
   the RMSE over RGB (linear radiance) against the reference in the
   ``object`` + ``ring`` region of ``mitsuba_insertion.region_masks`` (the
   pixels the insertion changes: the object and the floor within 1.5 object
   radii of its footprint, where its shadow and reflection fall); the mean
   L1 there and the RMSE over the whole image are reported too.  Its
   per-frame time is the engine's per-frame path while the object moves
   (as ``bench pipeline``: the app's drag cache, :class:`nodes.frame_cache.FrameCache`,
   the object moved and turned a little each frame), median of ``frames``;
c. Mitsuba at 1, 2, 4, 8, ... spp, each with its own sampler seed, until its
   error in the same region is at most ours; the equal-noise spp is
   interpolated in log-log between the two bracketing counts
   (:func:`equal_noise_spp`), and Mitsuba's render time there likewise from
   the times measured at those counts (:func:`loglog_interp`), with the
   ``scalar_rgb`` variant (``mitsuba_scene.VARIANT``) on ``threads`` threads
   (``drjit.set_thread_count``, 2 by default: the machine's cores).  The
   render time is ``mitsuba.render`` of a loaded scene; loading the scene
   (``mitsuba.load_dict``: the BVH build, which a moving object needs again
   every frame) is reported apart.  As a check, the noise of the sweep is
   fitted by ``err² = σ² (1/spp + 1/reference_spp)`` (the reference's own
   noise included), giving a second estimate ``σ² / (ours² − σ²/reference_spp)``;
d. the speed-up: Mitsuba's render time at the equal-noise spp over our
   per-frame time (and with the scene load added).

Where Mitsuba at 1 spp is already below our error the equal-noise spp is
extrapolated below 1 and its time is the 1-spp render's (Mitsuba cannot
render less); where the sweep's largest count is still above it the spp is
extrapolated beyond, and the figures say so (``extrapolated``).

Needs the ``mitsuba`` package (``pip install mitsuba``).
"""
from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: The scene (keys of ``mitsuba_insertion.OBJECTS`` and ``FLOORS``).
OBJECT, FLOOR = "teapot", "glossy"
#: Image size (width, height), px.
SIZE = (320, 240)
#: Samples per pixel of the truth (photo B and reference).
REFERENCE_SPP = 512
#: The largest spp of Mitsuba's sweep (powers of two from 1).
MAX_SPP = 256
#: Longest path of Mitsuba's path integrator (``mitsuba_insertion``'s default).
MAX_DEPTH = 8
#: Threads Mitsuba renders on.
THREADS = 2
#: The sampler seed of the truth; the sweep's seeds are ``SWEEP_SEED + spp``.
TRUTH_SEED, SWEEP_SEED = 1, 1000
#: Quick run (``NEUCOMP_BENCH_QUICK=1``): not figures to report.
QUICK = {"size": (64, 48), "reference_spp": 16, "max_spp": 4, "frames": 2, "warmup": 1}


def tools():
    """``(mitsuba_insertion, mitsuba_scene)``, imported from ``tools/`` by path (as
    ``tools/mitsuba_object_check.py`` imports ``mitsuba_scene``)."""
    folder = str(ROOT / "tools")
    if folder not in sys.path:
        sys.path.insert(0, folder)
    import mitsuba_insertion
    import mitsuba_scene
    return mitsuba_insertion, mitsuba_scene


# ------------------------------------------------------------ interpolation ----

def loglog_interp(x: float, xs, ys) -> float:
    """``y(x)`` on the straight line through the two points of ``(xs, ys)`` nearest
    ``x`` in log-log (interpolated between neighbours, extrapolated from the end
    pair beyond the ends); ``xs`` increasing, all values positive."""
    lx, ly = np.log(np.asarray(xs, np.float64)), np.log(np.asarray(ys, np.float64))
    if len(lx) == 1:
        return float(ys[0])
    i = int(np.clip(np.searchsorted(lx, math.log(x)) - 1, 0, len(lx) - 2))
    t = (math.log(x) - lx[i]) / (lx[i + 1] - lx[i])
    return float(math.exp(ly[i] + t * (ly[i + 1] - ly[i])))


def equal_noise_spp(spps, errors, target: float) -> tuple[float, bool]:
    """The spp at which a path tracer's error equals ``target``, in log-log.

    Parameters
    ----------
    spps : sequence of int
        Increasing sample counts of the sweep.
    errors : sequence of float
        The error at each (decreasing, as noise does, ∝ 1/sqrt(spp)).
    target : float
        The error to match (ours).

    Returns
    -------
    (float, bool)
        The spp where the log-log line through the first bracketing pair
        (``errors[i] > target >= errors[i + 1]``) crosses ``target``, and
        False; without a bracket (the first error already at most ``target``,
        or the last still above it) the line through the first or the last
        two points is extrapolated, and True.  For errors exactly
        ``σ / sqrt(spp)`` this is ``(σ / target)²``.
    """
    s = np.asarray(spps, np.float64)
    e = np.asarray(errors, np.float64)
    if len(s) < 2 or len(s) != len(e) or np.any(e <= 0) or target <= 0:
        raise ValueError("need two or more sample counts with positive errors and a positive target")
    below = np.nonzero(e <= target)[0]
    if len(below) and below[0] > 0:
        i, extrapolated = below[0] - 1, False
    elif len(below):
        i, extrapolated = 0, True
    else:
        i, extrapolated = len(s) - 2, True
    ls, le = np.log(s[i:i + 2]), np.log(e[i:i + 2])
    slope = (le[1] - le[0]) / (ls[1] - ls[0])
    if slope >= 0:                       # no decrease between the pair: no crossing on this line
        return (float("inf") if e[i + 1] > target else float(s[i])), True
    return float(math.exp(ls[0] + (math.log(target) - le[0]) / slope)), extrapolated


def fitted_sigma2(spps, errors, reference_spp: int) -> float:
    """Least-squares σ² of ``err² = σ² (1/spp + 1/reference_spp)`` (independent
    noise of the sweep and of the reference)."""
    x = 1.0 / np.asarray(spps, np.float64) + 1.0 / reference_spp
    y = np.asarray(errors, np.float64) ** 2
    return float((x * y).sum() / (x * x).sum())


# ------------------------------------------------------------------- errors ----

def region_errors(img: np.ndarray, ref: np.ndarray, region: np.ndarray) -> dict:
    """``rmse`` and ``l1`` (means over the region's pixels and RGB) and ``rmse_image``."""
    d = np.asarray(img, np.float64) - np.asarray(ref, np.float64)
    r = d[region]
    return {"rmse": float(np.sqrt((r * r).mean())), "l1": float(np.abs(r).mean()),
            "rmse_image": float(np.sqrt((d * d).mean()))}


# -------------------------------------------------------------------- ours ----

def _our_graph(photo_path: Path, spec, camera, c: np.ndarray):
    """The default graph set up as ``mitsuba_insertion.run_graph`` sets it (camera
    mode ``manual``: the scene's own camera)."""
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    g = load_graph(Path(RESOURCES_DIR) / "graphs" / "default.json")
    g.set_param("photo", "path", str(photo_path))
    for k, v in camera.to_dict().items():
        g.set_param("camera", k, v)
    g.set_param("camera", "mode", "manual")
    for k, v in {"path": f"$RESOURCES/objects/{spec.object}.ply", "x": 0.0, "y": 0.0, "yaw": float(spec.yaw_deg),
                 "scale": float(spec.scale), "size_mm": 0.0, "colour": "file"}.items():
        g.set_param("object", k, v)
    g.set_param("light", "mode", "coefficients")
    g.set_param("light", "coefficients", [float(x) for x in c])
    g.set_param("light", "yaw_deg", 0.0)
    g.set_param("light", "intensity", 1.0)
    return g


def ours_frames(graph, frames: int, warmup: int, spec) -> dict:
    """Our composite at the scene's placement and the per-frame path while the object moves.

    Returns ``composite``, ``alpha`` (at the placement, before any move) and
    ``per_frame_ms`` (median), ``render_ms``, ``nets_ms``, ``blend_ms`` as
    :func:`benchmarks.pipeline.bench_pipeline` splits them."""
    from benchmarks.pipeline import drag_frames
    from nodes.evaluate import Evaluator
    from nodes.frame_cache import FrameCache
    cache = FrameCache()
    ev = Evaluator(graph, cache=cache)
    cache.begin(transient=False)
    out = ev.evaluate([("blend", "composite"), ("render", "alpha")])
    composite = np.array(out[("blend", "composite")], np.float32)
    alpha = np.array(out[("render", "alpha")], np.float32)

    def move(i: int, count: int) -> None:          # small moves about the placement: every frame renders
        a = 2.0 * math.pi * (i + 1) / (count + 1)
        graph.set_param("object", "x", 40.0 * math.cos(a))
        graph.set_param("object", "y", 30.0 * math.sin(a))
        graph.set_param("object", "yaw", float(spec.yaw_deg) + 10.0 * math.sin(a))

    parts, _ = drag_frames(ev, cache, move, frames, warmup)
    return {"composite": composite, "alpha": alpha, **parts}


# ------------------------------------------------------------------ Mitsuba ----

def mitsuba_render(shapes: dict, env, size, spp: int, seed: int, max_depth: int = MAX_DEPTH) -> tuple:
    """``(image, load_s, render_s)``: the scene of ``mitsuba_insertion.render_path_traced``,
    its ``load_dict`` and its ``render`` timed apart."""
    mins, ms = tools()
    mi = ms.mitsuba()
    w, h = size
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": int(max_depth)},
             "sensor": ms.sensor(mins.CAMERA, w, h, spp, seed=seed), "sky": env.emitter()}
    scene.update(shapes)
    t0 = time.perf_counter()
    loaded = mi.load_dict(scene)
    t1 = time.perf_counter()
    img = mi.render(loaded)
    img = np.ascontiguousarray(np.array(img)[..., :3], dtype=np.float32)
    return img, t1 - t0, time.perf_counter() - t1


def bench_reference(size: tuple[int, int] = SIZE, reference_spp: int = REFERENCE_SPP, max_spp: int = MAX_SPP,
                    frames: int = 20, warmup: int = 3, threads: int = THREADS, floor: str = FLOOR,
                    object_name: str = OBJECT, max_depth: int = MAX_DEPTH, quick: bool = False) -> dict:
    """Ours against Mitsuba at equal noise (see the module notes).

    Returns
    -------
    dict
        ``scene`` (object, floor, environment, yaw_deg, scale), ``size``
        (WxH), ``region`` (what the errors cover), ``region_pixels`` and
        ``region_mean`` (the reference's mean radiance there, RGB);
        ``reference`` (``spp``, ``seconds`` for B and the reference
        together, ``noise_rmse``: σ / sqrt(reference_spp) from the fit);
        ``ours`` (``rmse``, ``l1``, ``rmse_image``, ``per_frame_ms``,
        ``render_ms``, ``nets_ms``, ``blend_ms``, ``frames``);
        ``mitsuba`` (``variant``, ``threads``, ``max_depth``, ``sweep``:
        per spp ``spp``, ``seed``, ``rmse``, ``l1``, ``rmse_image``,
        ``load_ms``, ``render_ms``; ``equal_noise_spp``, ``extrapolated``,
        ``equal_noise_spp_fit``, ``render_ms_at_equal``, ``load_ms``:
        median scene load); ``speedup`` (render time at equal noise / our
        frame), ``speedup_with_load``; ``target_speedup`` (100);
        ``seconds`` (the whole run); ``load_1min`` (before, after).
    """
    if quick:
        size, reference_spp, max_spp = QUICK["size"], QUICK["reference_spp"], QUICK["max_spp"]
        frames, warmup = QUICK["frames"], QUICK["warmup"]
    t_start = time.perf_counter()
    load = os.getloadavg()[0]
    mins, ms = tools()
    import drjit as dr
    ms.mitsuba()
    dr.set_thread_count(int(threads))
    size = (int(size[0]), int(size[1]))
    env = mins.sh_environment()
    spec = mins.SceneSpec(object_name, floor, "sh", *mins.OBJECTS[object_name])
    obj = mins.place_object(spec)
    from renderer.image_io import write_image
    with tempfile.TemporaryDirectory(prefix="neucomp-bench-reference-") as tmp:
        mesh_path = Path(tmp) / f"{spec.object}.ply"
        ms.write_ply(mesh_path, obj.vertices, obj.normals, obj.faces, obj.albedo)
        shapes = mins.mitsuba_shapes(spec, obj, env, mesh_path)
        t0 = time.perf_counter()
        photo = mins.render_path_traced(mins.mitsuba_shapes(spec, obj, env, None), env, size, reference_spp,
                                        max_depth, seed=TRUTH_SEED)
        ref = mins.render_path_traced(shapes, env, size, reference_spp, max_depth, seed=TRUTH_SEED)
        t_truth = time.perf_counter() - t0
        coverage = ms.shape_coverage(mins.mitsuba_shapes(spec, obj, env, mesh_path, plain=True), mins.CAMERA, *size)
        photo_path = Path(tmp) / "photo.exr"
        write_image(photo_path, photo)
        ours = ours_frames(_our_graph(photo_path, spec, mins.CAMERA, env.coefficients), frames, warmup, spec)
        masks = mins.region_masks(coverage, ours["alpha"], obj, size)
        region = masks["object"] | masks["ring"]
        ours_err = region_errors(ours["composite"], ref, region)
        sweep = []
        spp = 1
        while spp <= max_spp:
            img, load_s, render_s = mitsuba_render(shapes, env, size, spp, SWEEP_SEED + spp, max_depth)
            sweep.append({"spp": spp, "seed": SWEEP_SEED + spp, **region_errors(img, ref, region),
                          "load_ms": 1000.0 * load_s, "render_ms": 1000.0 * render_s})
            if sweep[-1]["rmse"] <= ours_err["rmse"] and len(sweep) >= 2:
                break
            spp *= 2
    spps = [s["spp"] for s in sweep]
    errs = [s["rmse"] for s in sweep]
    eq, extrapolated = equal_noise_spp(spps, errs, ours_err["rmse"])
    times = [s["render_ms"] for s in sweep]
    render_eq = times[0] if eq <= spps[0] else loglog_interp(eq, spps, times)
    load_ms = statistics.median(s["load_ms"] for s in sweep)
    sigma2 = fitted_sigma2(spps, errs, reference_spp)
    excess = ours_err["rmse"] ** 2 - sigma2 / reference_spp
    eq_fit = sigma2 / excess if excess > 0 else None
    return {"scene": {"object": spec.object, "floor": spec.floor, "environment": "sh", "yaw_deg": spec.yaw_deg,
                      "scale": spec.scale},
            "size": f"{size[0]}x{size[1]}",
            "region": "object + ring (mitsuba_insertion.region_masks): RMSE over RGB, linear radiance",
            "region_pixels": int(region.sum()), "region_mean": float(np.asarray(ref)[region].mean()),
            "reference": {"spp": reference_spp, "seconds": t_truth, "seed": TRUTH_SEED,
                          "noise_rmse": math.sqrt(sigma2 / reference_spp)},
            "ours": {**ours_err, **{k: ours[k] for k in ("per_frame_ms", "render_ms", "nets_ms", "blend_ms")},
                     "frames": frames, "graph": "default"},
            "mitsuba": {"variant": ms.VARIANT, "threads": int(threads), "max_depth": max_depth, "sweep": sweep,
                        "equal_noise_spp": eq, "extrapolated": extrapolated, "equal_noise_spp_fit": eq_fit,
                        "render_ms_at_equal": render_eq, "load_ms": load_ms},
            "speedup": render_eq / ours["per_frame_ms"],
            "speedup_with_load": (render_eq + load_ms) / ours["per_frame_ms"],
            "target_speedup": 100.0, "seconds": time.perf_counter() - t_start,
            "load_1min": [load, os.getloadavg()[0]]}


def print_bench_reference(f: dict) -> None:
    """Human-readable output of :func:`bench_reference`."""
    s, o, m = f["scene"], f["ours"], f["mitsuba"]
    mean = f" mean {f['region_mean']:.3f}" if "region_mean" in f else ""
    print(f"{s['object']} on the {s['floor']} floor under the SH sky, {f['size']}; errors: {f['region']} "
          f"({f['region_pixels']} px{mean})")
    print(f"  reference: Mitsuba {m['variant']}, path max_depth {m['max_depth']}, {f['reference']['spp']} spp "
          f"(photo B and reference: {f['reference']['seconds']:.0f} s on {m['threads']} threads; its own noise "
          f"~{f['reference']['noise_rmse']:.4f} RMSE)")
    print(f"  ours (default graph, nets): RMSE {o['rmse']:.4f}, L1 {o['l1']:.4f} (whole image RMSE "
          f"{o['rmse_image']:.4f}); {o['per_frame_ms']:.1f} ms per moving frame (render {o['render_ms']:.1f}, "
          f"nets {o['nets_ms']:.1f}, blend {o['blend_ms']:.1f}; median of {o['frames']})")
    print("    spp     RMSE       L1  RMSE image  load ms  render ms")
    for r in m["sweep"]:
        print(f"  {r['spp']:5d}  {r['rmse']:.4f}  {r['l1']:.4f}  {r['rmse_image']:10.4f}  {r['load_ms']:7.0f}  "
              f"{r['render_ms']:9.0f}")
    fit = "-" if m["equal_noise_spp_fit"] is None else f"{m['equal_noise_spp_fit']:.2f}"
    print(f"  Mitsuba's noise equals our error at {m['equal_noise_spp']:.2f} spp"
          f"{' (extrapolated)' if m['extrapolated'] else ''} (noise fit: {fit}): render {m['render_ms_at_equal']:.0f} "
          f"ms (+ scene load {m['load_ms']:.0f} ms)")
    print(f"  speed-up: {f['speedup']:.1f}x (with Mitsuba's scene load {f['speedup_with_load']:.1f}x; "
          f"goal >= {f['target_speedup']:.0f}x)")
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures); whole run {f['seconds']:.0f} s")
    if "machine" in f:
        print(f"  machine: {f['machine']}")

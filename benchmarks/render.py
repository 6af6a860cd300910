"""Benchmark of the real-time layers (:mod:`renderer.realtime`).

For every bundled object and for a ~20k-face star-shaped object
(:func:`renderer.prt_cache.bench_mesh`), at 1280 x 720 with the default
photo camera (the paper's training camera, object about 1.2 m away):

* ``precompute_s``: the one-time preparation with default settings,
  uncached (``use_cache=False``): the PRT precomputation and, for meshes
  over 10,000 faces, the decimated copy the network grid draws;
* ``layers_ms``: median milliseconds per layer group (the ``timings`` of
  :meth:`renderer.realtime.LayerRenderer.render`) over ``frames`` frames
  after warm-up, the object moving every frame (position and yaw change);
* ``per_frame_ms``: median of the whole ``render`` call for those frames:
  everything that changes when the object moves (colour and alpha, shadow,
  specular and glossy layers, reflection-net inputs), nothing precomputed;
  ``per_frame_rgb_ms``: the same frames again with the colour layer lit by
  an RGB lighting (:data:`BENCH_LIGHTING_RGB`, ``c_rgb``), as the default
  graph renders.
  The camera stays, so its per-pixel floor geometry (``view_ms``, measured
  once) is reused, as while a user drags an object.

* ``scene``: three bundled objects (teapot, mug, sphere) side by side, the
  teapot moving every frame as while it is dragged among the others:
  ``first_frame_ms`` (every pair's mutual shadows cast) and ``per_frame_ms``
  (median: the pairs with the moving object cast again), against
  ``alone_ms``, the teapot alone on the same path.

Timings are wall-clock on whatever machine runs it (Mesa llvmpipe renders
on the CPU); ``load_1min`` and ``cpus`` record the conditions.
"""
from __future__ import annotations

import json
import os
import statistics
import time

import numpy as np

from resources import RESOURCES_DIR

from renderer.camera import PhotoCamera
from renderer.objects import Mesh, load_object
from renderer.placement import Placement
from renderer.prt_cache import bench_mesh
from renderer.realtime import HELPER_TIMINGS, SUPERSAMPLING, LayerRenderer, net_size, prepare_object
from renderer.realtime_view import make_view

_LABELS = {"helper_wait": "wait", "colour_layers": "col.layers"}
#: Image size of the benchmark.
BENCH_SIZE = (1280, 720)
#: A bright sky with a key light from the right, behind the camera.
BENCH_LIGHTING = np.array([3.4, -0.54, 2.5, 1.5, -0.3, -0.5, 0.8, 1.3, 0.35])
#: The same lighting, warm (its luminance is :data:`BENCH_LIGHTING`).
BENCH_LIGHTING_RGB = BENCH_LIGHTING[:, None] * (np.array([1.2, 0.98, 0.7]) / (np.array([1.2, 0.98, 0.7])
                                                                              @ np.array([0.2126, 0.7152, 0.0722])))
_BUNDLED = ("teapot", "mug", "sphere", "star")


def _path(i: int, frames: int) -> Placement:
    """Placement of frame ``i``: a small loop on the floor with a turning yaw."""
    a = 2.0 * np.pi * i / max(frames, 1)
    return Placement(x_mm=80.0 * np.cos(a), y_mm=60.0 * np.sin(a), yaw_deg=360.0 * i / max(frames, 1))


def _bench_object(renderer: LayerRenderer, mesh: Mesh, camera: PhotoCamera, frames: int,
                  warmup: int) -> dict:
    t = time.perf_counter()
    obj = prepare_object(mesh, use_cache=False)
    precompute_s = time.perf_counter() - t
    w, h = BENCH_SIZE
    for i in range(warmup):
        renderer.render(obj, _path(i, frames), camera, BENCH_LIGHTING, w, h)
    totals, groups = [], {}
    for i in range(frames):
        layers = renderer.render(obj, _path(i, frames), camera, BENCH_LIGHTING, w, h)
        totals.append(layers.timings["total"])
        for name, ms in layers.timings.items():
            if name != "total":
                groups.setdefault(name, []).append(ms)
    rgb = [renderer.render(obj, _path(i, frames), camera, BENCH_LIGHTING, w, h,
                           c_rgb=BENCH_LIGHTING_RGB).timings["total"] for i in range(frames)]
    return {"faces": len(mesh.faces), "vertices": len(mesh.vertices),
            "precompute_s": precompute_s, "per_frame_ms": statistics.median(totals),
            "per_frame_rgb_ms": statistics.median(rgb),
            "layers_ms": {k: statistics.median(v) for k, v in groups.items()}, "_obj": obj}


def _bench_scene(renderer: LayerRenderer, objects: dict, camera: PhotoCamera, frames: int) -> dict:
    from renderer.multi_object import PlacedObject
    w, h = BENCH_SIZE
    still = (PlacedObject("mug", objects["mug"]["_obj"], Placement(x_mm=-230.0, y_mm=40.0, scale=1.5)),
             PlacedObject("sphere", objects["sphere"]["_obj"], Placement(x_mm=230.0, y_mm=-30.0, scale=1.2)))

    def scene(i):
        return (PlacedObject("teapot", objects["teapot"]["_obj"], _path(i, frames)),) + still

    t = time.perf_counter()
    renderer.render_scene(scene(-1), camera, BENCH_LIGHTING, w, h)
    first = (time.perf_counter() - t) * 1e3
    moving = [renderer.render_scene(scene(i), camera, BENCH_LIGHTING, w, h).timings["total"] for i in range(frames)]
    alone = [renderer.render_scene(scene(i)[:1], camera, BENCH_LIGHTING, w, h).timings["total"]
             for i in range(frames)]
    return {"objects": 3, "first_frame_ms": first, "per_frame_ms": statistics.median(moving),
            "alone_ms": statistics.median(alone)}


def bench_render(frames: int = 20, warmup: int = 3, bundled: tuple = _BUNDLED, big_faces: int = 20000,
                 scene: bool = True) -> dict:
    """Time the real-time layers of the bundled objects and a 20k-face object.

    Parameters
    ----------
    frames : int
        Timed frames per object (medians are reported).
    warmup : int
        Untimed frames first (GL programs, buffers).
    bundled : tuple of str
        The bundled objects timed (the quick run of the tests: one).
    big_faces : int
        Faces of the star-shaped benchmark object (key ``"bench20k"``).
    scene : bool
        Also time three objects with one dragged (needs teapot, mug and sphere).

    Returns
    -------
    dict
        ``size``, ``net_size``, ``frames``, ``supersampling``, ``cpus``,
        ``load_1min``; ``view_ms`` (camera-dependent setup, once per camera);
        ``objects``: per object ``faces``, ``vertices``, ``precompute_s``,
        ``per_frame_ms``, ``per_frame_rgb_ms``, ``layers_ms`` (group -> ms);
        and for the 20k-face object (key ``"bench20k"``) at top level
        ``per_frame_ms``, ``per_frame_rgb_ms``, ``precompute_s``,
        ``layers_ms`` and ``per_basis_frame_ms`` (one frame with all 9 basis
        slices of every layer, median of 5).
    """
    camera = PhotoCamera()
    w, h = BENCH_SIZE
    t = time.perf_counter()
    make_view(camera, w, h)
    view_ms = (time.perf_counter() - t) * 1e3
    out: dict = {"size": [w, h], "net_size": list(net_size(w, h)), "frames": int(frames),
                 "supersampling": SUPERSAMPLING, "cpus": os.cpu_count(),
                 "load_1min": os.getloadavg()[0], "view_ms": view_ms, "objects": {}}
    with LayerRenderer() as renderer:
        meshes = [(name, load_object(RESOURCES_DIR / "objects" / f"{name}.ply")) for name in bundled]
        v, f = bench_mesh(big_faces)
        meshes.append(("bench20k", Mesh(v, f, np.full((len(v), 3), 0.8, np.float32), name="bench20k")))
        for name, mesh in meshes:
            out["objects"][name] = _bench_object(renderer, mesh, camera, frames, warmup)
        big = out["objects"]["bench20k"]
        basis = []
        for i in range(5):
            layers = renderer.render(big["_obj"], _path(i, 5), camera, BENCH_LIGHTING, w, h, per_basis=True)
            basis.append(layers.timings["total"])
        if scene:
            out["scene"] = _bench_scene(renderer, out["objects"], camera, frames)
    for entry in out["objects"].values():
        entry.pop("_obj")
    big = out["objects"]["bench20k"]
    out.update(per_frame_ms=big["per_frame_ms"], per_frame_rgb_ms=big["per_frame_rgb_ms"],
               precompute_s=big["precompute_s"],
               layers_ms=big["layers_ms"], per_basis_frame_ms=statistics.median(basis))
    out["load_1min_after"] = os.getloadavg()[0]
    return out


def format_bench(result: dict) -> str:
    """The result of :func:`bench_render` as a text table."""
    present = list(next(iter(result["objects"].values()))["layers_ms"])
    groups = [g for g in present if g not in HELPER_TIMINGS] + [g for g in present if g in HELPER_TIMINGS]
    head = (f"{'object':<10}{'faces':>7}{'precomp s':>10}"
            + "".join(f"{_LABELS.get(g, g) + ('*' if g in HELPER_TIMINGS else ''):>12}" for g in groups)
            + f"{'frame ms':>10}{'rgb ms':>8}")
    title = (f"real-time layers at {result['size'][0]}x{result['size'][1]} (network grid "
             f"{result['net_size'][0]}x{result['net_size'][1]}), median of {result['frames']} moving frames, "
             f"{result['supersampling']} supersampling, {result['cpus']} CPUs, load "
             f"{result['load_1min']:.2f} -> {result['load_1min_after']:.2f}")
    lines = [title, "milliseconds per layer group:", head]
    for name, e in result["objects"].items():
        lines.append(f"{name:<10}{e['faces']:>7}{e['precompute_s']:>10.2f}"
                     + "".join(f"{e['layers_ms'].get(g, float('nan')):>12.2f}" for g in groups)
                     + f"{e['per_frame_ms']:>10.2f}{e.get('per_frame_rgb_ms', float('nan')):>8.2f}")
    if any(g in HELPER_TIMINGS for g in groups):
        lines.append("* on the renderer's helper thread, beside the GL draws of colour and shadow: "
                     "they overlap the other columns (wait: the GL thread waiting for them); frame ms is the "
                     "wall clock; rgb ms: the frame with the colour layer lit in RGB")
    lines.append(f"20k faces: {result['per_frame_ms']:.1f} ms per frame, "
                 f"{result['per_basis_frame_ms']:.1f} ms with all 9 basis slices, PRT precomputation "
                 f"{result['precompute_s']:.2f} s; camera setup {result['view_ms']:.1f} ms once per camera")
    sc = result.get("scene")
    if sc:
        lines.append(f"3 objects, the teapot dragged among the others: {sc['per_frame_ms']:.1f} ms per frame "
                     f"(first frame {sc['first_frame_ms']:.1f} ms; the teapot alone {sc['alone_ms']:.1f} ms)")
    return "\n".join(lines)


def print_bench_render(result: dict) -> None:
    """Print a :func:`bench_render` result as the table of :func:`format_bench`."""
    print(format_bench(result))


def print_bench(as_json: bool = False, **kwargs) -> dict:
    """Run :func:`bench_render` and print the table (or JSON); returns the result."""
    result = bench_render(**kwargs)
    print(json.dumps(result, indent=2) if as_json else format_bench(result))
    return result


if __name__ == "__main__":
    import sys

    print_bench(as_json="--json" in sys.argv[1:])

"""``neucomp bench pipeline [--size WxH] [--graph NAME]``: the whole per-frame path
of the default graph (or another) at 1280×720 (or another size), evaluated by the
engine (:func:`bench_pipeline`).

Timings are wall-clock; the 1-minute load average before and after is
reported, since other work on the two cores inflates them.
"""
from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np

from benchmarks.machine_speed import probe_pair, speed_probe
from benchmarks.networks import BenchModels

from nodes.evaluate import Evaluator
from nodes.frame_cache import FrameCache
from nodes.graph_file import load_graph


def _graph_path(graph: str | None) -> Path:
    from resources import RESOURCES_DIR
    if graph is None:
        return Path(RESOURCES_DIR) / "graphs" / "default.json"
    p = Path(graph)
    if p.suffix != ".json" and not p.exists():
        p = Path(RESOURCES_DIR) / "graphs" / f"{graph}.json"
    return p


def _moving_object(graph) -> str:
    """The object node a frame moves: ``object``, else the graph's first object node."""
    if "object" in graph.nodes and graph.nodes["object"].type == "object":
        return "object"
    ids = [i for i, n in graph.nodes.items() if n.type == "object"]
    if not ids:
        from renderer.errors import InputError
        raise InputError("the benchmark graph has no object node to move")
    return ids[0]


def resized_photo(path: str, size: tuple[int, int], folder: str) -> str:
    """The photo resized to ``size`` (W, H) as a PNG in ``folder`` (bilinear)."""
    import cv2
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    out = os.path.join(folder, f"photo_{size[0]}x{size[1]}.png")
    cv2.imwrite(out, cv2.resize(img, size, interpolation=cv2.INTER_AREA if size[0] < img.shape[1]
                                else cv2.INTER_LINEAR))
    return out


def bench_pipeline(models_dir: str | None = None, frames: int = 30, warmup: int = 3,
                   object_name: str | None = "teapot", size: tuple[int, int] | None = None,
                   graph: str | None = None) -> dict:
    """The per-frame path of the default graph at 1280×720, median milliseconds.

    ``size`` (W, H): the demo photo resized to it first (the photo, camera
    and lighting nodes then run on that size).  ``graph``: a bundled graph's
    name (``several_objects``) or a graph file instead of the default graph;
    its ``object`` node (else its first object node) moves, and
    ``object_name`` (None: keep the graph's) sets that node's mesh.

    ``resources/graphs/default.json`` is evaluated by the engine
    (:class:`nodes.evaluate.Evaluator`) while the object moves and turns each
    frame, with the cache the app's drag uses (:class:`FrameCache`: a frame's
    outputs are kept until the next frame, whose outputs reuse their memory).
    Timed are the PRT Render node, the shadow and reflection network nodes
    (side by side, each with its upsampling to the photo; a node the graph
    bypasses passes its raw layer), the Blend node and the engine's own
    bookkeeping.  The photo's nodes and the roughness
    net run once, before the frames (served from the cache after).

    Returns
    -------
    dict with ``per_frame_ms`` (``target_ms``: :func:`frame_target_ms`) and its parts ``render_ms`` (PRT
    Render node), ``nets_ms`` (the network nodes' wall time, side by side,
    upsampling included), ``blend_ms`` (Blend node), what was timed, the load, and
    ``speed_probe_ms`` (:func:`benchmarks.machine_speed.probe_pair`: how fast the
    machine was before and after the frames).
    """
    import tempfile

    from resources import RESOURCES_DIR
    graph_file = _graph_path(graph)
    graph = load_graph(graph_file)
    mover = _moving_object(graph)
    if object_name is not None and graph_file.name == "default.json":
        graph.set_param(mover, "path", f"$RESOURCES/objects/{object_name}.ply")
    tmp = tempfile.TemporaryDirectory(prefix="neucomp-bench-")
    if size is not None and "photo" in graph.nodes:
        photo = str(Path(RESOURCES_DIR) / "demo" / "photo.png")
        graph.set_param("photo", "path", resized_photo(photo, size, tmp.name))
    x0, y0, yaw0 = (graph.node(mover).params[k] for k in ("x", "y", "yaw"))
    load = os.getloadavg()[0]
    probe_before = speed_probe()

    def move(i: int, count: int) -> None:          # no two frames alike: each one renders
        a = 2.0 * np.pi * i / count
        graph.set_param(mover, "x", x0 + 80.0 * np.cos(a))
        graph.set_param(mover, "y", y0 + 60.0 * np.sin(a))
        graph.set_param(mover, "yaw", (yaw0 + 360.0 * i / count + 180.0) % 360.0 - 180.0)
    with BenchModels(models_dir) as m:
        for node, kind in (("roughness", "roughness"), ("shadow", "shadow"), ("reflection", "reflection")):
            graph.set_param(node, "model", m.models[kind].path)
        cache = FrameCache()
        ev = Evaluator(graph, cache=cache)
        cache.begin(transient=False)
        ev.evaluate([("blend", "composite")])            # the photo, object and roughness net, once
        parts, composite = drag_frames(ev, cache, move, frames, warmup)
        source, random_weights = m.source, m.random_weights
        layers = ev.value("render", "shadow_inputs")
    tmp.cleanup()
    h, w = composite.shape[:2]
    objects = sum(1 for n in graph.nodes.values() if n.type == "object")
    return {**parts, "photo": f"{w}x{h}",
            "network_resolution": f"{layers.shape[1]}x{layers.shape[0]}",
            "object": graph.node(mover).params["path"].rsplit("/", 1)[-1].rsplit(".", 1)[0],
            "graph": graph_file.stem, "objects": objects, "frames": frames,
            "bypassed": [n for n in ("shadow", "reflection") if graph.node(n).bypass],
            "models": source, "random_weights": random_weights, "target_ms": frame_target_ms(w, h, objects),
            "load_1min": [load, os.getloadavg()[0]], **probe_pair(probe_before, speed_probe())}


def frame_target_ms(width: int, height: int, objects: int) -> float | None:
    """Issue #21's per-frame target: 40 ms for several objects at 1920×1080 or less (the paper's
    25 fps), 25 ms for one at 1920×1080, 20 ms for one at 1280×720 or less; None above 1080p."""
    pixels = width * height
    if pixels > 1920 * 1080:
        return None
    if objects > 1:
        return 40.0
    return 20.0 if pixels <= 1280 * 720 else 25.0


def drag_frames(ev: Evaluator, cache: FrameCache, move, frames: int, warmup: int) -> tuple[dict, np.ndarray]:
    """Time the default graph's drag path: ``warmup + frames`` frames, each after
    ``move(i, count)`` changed the object, evaluated as the app evaluates a drag
    frame (a transient :class:`FrameCache` tier).

    Returns
    -------
    (dict, (H, W, 3) float32)
        The medians over the last ``frames`` frames of ``per_frame_ms`` and its
        parts ``render_ms`` (PRT Render node), ``blend_ms`` (Blend node) and
        ``nets_ms`` (the rest: the network nodes side by side, with their
        upsampling), the process's cost of those frames
        (:func:`benchmarks.process_cost.per_frame`: ``cpu_ms_per_frame``,
        ``minor_faults_per_frame``, ``frame_buffers_reused``), and the last
        frame's composite.
    """
    from .process_cost import per_frame, snapshot
    parts = {"render_ms": [], "nets_ms": [], "blend_ms": [], "per_frame_ms": []}
    target = [("blend", "composite")]
    count = warmup + frames
    composite = None
    before = None
    for i in range(count):
        if i == warmup:
            before = snapshot()
        move(i, count)
        cache.begin(transient=True)
        t0 = time.perf_counter()
        composite = ev.evaluate(target)[target[0]]
        wall = (time.perf_counter() - t0) * 1000.0
        runs = ev.last_report.runs
        t_render, t_blend = runs["render"].time_ms, runs["blend"].time_ms
        if i >= warmup:
            for key, ms in (("render_ms", t_render), ("blend_ms", t_blend),
                            ("nets_ms", wall - t_render - t_blend), ("per_frame_ms", wall)):
                parts[key].append(ms)
    cost = per_frame(before, snapshot(), frames) if before is not None else {}
    return {**{k: statistics.median(v) for k, v in parts.items()}, **cost}, composite


def print_bench_pipeline(f: dict) -> None:
    """Human-readable output of :func:`bench_pipeline`."""
    skipped = f", {' and '.join(f['bypassed'])} net bypassed by the graph" if f["bypassed"] else ""
    what = f"{f.get('objects', 1)} objects, {f['object']} moving" if f.get("objects", 1) > 1 else f["object"]
    print(f"per-frame path of the {f.get('graph', 'default')} graph at {f['photo']} ({what}; "
          f"{f['models']}{skipped})")
    target = f" (target <= {f['target_ms']:g})" if f.get("target_ms") is not None else ""
    print(f"  {f['per_frame_ms']:.1f} ms per frame{target}: render {f['render_ms']:.1f}, "
          f"shadow + reflection net nodes at {f['network_resolution']} side by side, with their "
          f"upsampling, {f['nets_ms']:.1f}, blend {f['blend_ms']:.1f} (medians of {f['frames']} moving frames)")
    if f.get("cpu_ms_per_frame") is not None:
        print(f"  the process a frame: {f['cpu_ms_per_frame']:.1f} ms of CPU (all threads), "
              f"{f['minor_faults_per_frame']:.0f} minor page faults"
              + (f", {100 * f['frame_buffers_reused']:.0f} % of full-frame buffers recycled"
                 if f.get("frame_buffers_reused") is not None else ""))
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures)")
    if f.get("speed_probe_ms") is not None:
        print(f"  machine speed probe before/after: {f['speed_probe_ms_before']:.1f} / {f['speed_probe_ms_after']:.1f} ms "
              f"(benchmarks/machine_speed.py: larger is a slower machine right now)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")

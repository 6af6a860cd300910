"""``neucomp bench photo``: from setting a new photo to the first full composite
(issue 21 item 3: light + roughness + PRT precomputation ≤ 0.5 s, shown as
progress when longer), through the node engine as the app evaluates it
(:func:`bench_photo`).

For each bundled object (``resources/objects``) the default graph
(``resources/graphs/default.json``) is evaluated once with the demo photo,
untimed (the object opened once, so its PRT is in the warm cache; for the
first object also the app's start: onnxruntime sessions, the GL context,
imports).  Then photos the graph has never seen (the demo photo flipped, cropped and
rescaled to its own 1280×720, and darkened, each variant different, so no
cache of the photo's nodes can answer) are set on the photo node and the
Blend node's composite is evaluated, in three cases:

* ``photo``: a new photo, the object already open (its node's outputs in the
  evaluator's cache, as when the user opens another photo in the app);
* ``warm``: a new photo and the object opened in a fresh evaluator, its PRT
  precomputation read from the disk cache (the product's normal case: the
  cache is keyed by the mesh's content, ``renderer/prt_cache.py``);
* ``cold``: the same with an empty ``NEUCOMP_CACHE_DIR`` (a temporary
  folder): the PRT precomputation runs.

The benchmark uses its own temporary ``NEUCOMP_CACHE_DIR`` throughout (the
user's cache is neither read nor written).  Each case's time is the wall
time of ``Evaluator.evaluate([("blend", "composite")])``; the per-node times
are the engine's report (``EvalReport.runs[node].time_ms``: independent
branches run side by side, so they add up to more than the wall time).
During every evaluation the benchmark listens to
:data:`nodes.events.progress_events`, the events the app's status-bar strip
(``app/jobs.py`` ``NodeProgressStrip``) shows: the count and the time of the
first one are reported, so a cold run shows whether the user sees progress.

Timings are wall-clock; the 1-minute load average before and after is
reported, since other work on the two cores inflates them.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

#: The nodes timed, in the order of the table (graph node id → column name).
NODES = (("photo", "load_photo"), ("camera", "camera_estimate"), ("light", "light_estimate"),
         ("roughness", "roughness_net"), ("object", "object_prt"), ("render", "prt_render"),
         ("raw_shadow", "raw_shadow"), ("raw_reflection", "raw_reflection"), ("shadow", "shadow_net"),
         ("reflection", "reflection_net"), ("blend", "blend"))
#: The three cases (see the module notes).
CASES = ("photo", "warm", "cold")
#: The target of issue 21 item 3, seconds.
TARGET_S = 0.5


def bundled_objects() -> list[str]:
    """Stems of the bundled object files (``resources/objects/*.ply``), sorted."""
    from resources import RESOURCES_DIR
    return sorted(p.stem for p in (Path(RESOURCES_DIR) / "objects").glob("*.ply"))


def photo_variant(src, k: int, folder: str) -> str:
    """The ``k``-th unseen variant of a photo, written as a PNG in ``folder``.

    Variant ``k`` is flipped left-right when ``k`` is odd, cropped to the
    central ``1 - 0.04 (k // 2 % 5 + 1)`` of each side and resized back to the
    photo's size, and multiplied by ``1 - 0.01 k`` (8-bit values): no two
    variants are alike, so none hits a cache entry of another.
    """
    import cv2
    import numpy as np
    img = src
    h, w = img.shape[:2]
    f = 1.0 - 0.04 * (k // 2 % 5 + 1)
    ch, cw = int(round(h * f)), int(round(w * f))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    out = cv2.resize(img[y0:y0 + ch, x0:x0 + cw], (w, h), interpolation=cv2.INTER_LINEAR)
    if k % 2:
        out = out[:, ::-1]
    out = np.clip(out.astype(np.float32) * (1.0 - 0.01 * k), 0, 255).astype(np.uint8)
    path = os.path.join(folder, f"photo_variant_{k:03d}.png")
    cv2.imwrite(path, np.ascontiguousarray(out))
    return path


class _Progress:
    """Listens to :data:`nodes.events.progress_events` during one evaluation."""

    def __init__(self):
        from nodes.events import progress_events
        self.events, self.first_ms, self.t0 = 0, None, time.perf_counter()
        self._off = progress_events.subscribe(self._on)

    def _on(self, event):
        if event.kind == "node_progress":
            self.events += 1
            if self.first_ms is None:
                self.first_ms = (time.perf_counter() - self.t0) * 1000.0

    def close(self):
        self._off()


def _evaluate(ev, target) -> dict:
    """One timed evaluation: wall ms, per-node ms (None: served from the cache), progress events."""
    listener = _Progress()
    t0 = time.perf_counter()
    listener.t0 = t0
    try:
        ev.evaluate(target)
    finally:
        listener.close()
    wall = (time.perf_counter() - t0) * 1000.0
    runs = ev.last_report.runs
    nodes = {col: (None if node not in runs or runs[node].cached else runs[node].time_ms) for node, col in NODES}
    return {"total_ms": wall, "nodes_ms": nodes, "progress_events": listener.events,
            "progress_first_ms": listener.first_ms}


def _median_run(runs: list[dict]) -> dict:
    """The median of several evaluations of one case (per node: median of the runs that ran it)."""
    nodes = {}
    for _, col in NODES:
        values = [r["nodes_ms"][col] for r in runs if r["nodes_ms"][col] is not None]
        nodes[col] = statistics.median(values) if values else None
    firsts = [r["progress_first_ms"] for r in runs if r["progress_first_ms"] is not None]
    return {"total_ms": statistics.median(r["total_ms"] for r in runs),
            "total_ms_runs": [r["total_ms"] for r in runs], "nodes_ms": nodes,
            "progress_events": min(r["progress_events"] for r in runs),
            "progress_first_ms": statistics.median(firsts) if firsts else None}


def bench_photo(objects: list[str] | tuple[str, ...] | None = None, photos: int = 3,
                cases: tuple[str, ...] = CASES, user_cache: bool = False) -> dict:
    """Time from a new photo to the first full composite of the default graph.

    Parameters
    ----------
    objects : sequence of str, optional
        Stems of bundled objects (default: all of ``resources/objects``).
    photos : int
        New photos per object and case (the median is reported).
    cases : sequence of str
        Of :data:`CASES`.
    user_cache : bool
        The warm cache is the user's (``NEUCOMP_CACHE_DIR``, else
        ``~/.cache/neucomp``: read and, where an object's PRT is missing,
        written, as the app does) instead of a temporary folder filled by
        the untimed first evaluation (the quick run's choice: it skips a
        precomputation).

    Returns
    -------
    dict
        ``results``: object → case → ``total_ms`` (median wall time of the
        evaluation), ``total_ms_runs`` (each run), ``nodes_ms`` (column of
        :data:`NODES` → median engine time, None where the node did not run:
        served from the cache, or not needed, as the raw layers' nodes), ``progress_events`` (fewest ``node_progress``
        events in a run), ``progress_first_ms`` (median time of the first
        one, None without any); ``faces`` (object → faces after the face
        budget); ``photo`` (WxH), ``photos``, ``cases``, ``nodes`` (the
        columns), ``target_s`` (0.5), ``user_cache``, ``load_1min`` (before, after).
    """
    import cv2

    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from nodes.library import object_nodes
    from resources import RESOURCES_DIR

    objects = list(objects) if objects else bundled_objects()
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ValueError(f"unknown cases {unknown}: expected some of {CASES}")
    graph_file = Path(RESOURCES_DIR) / "graphs" / "default.json"
    demo = str(Path(RESOURCES_DIR) / "demo" / "photo.png")
    src = cv2.imread(demo, cv2.IMREAD_COLOR)
    target = [("blend", "composite")]
    load = os.getloadavg()[0]
    saved_cache = os.environ.get("NEUCOMP_CACHE_DIR")
    results, faces = {}, {}
    k = 0
    with tempfile.TemporaryDirectory(prefix="neucomp-bench-photo-") as tmp:
        warm_dir = os.path.join(tmp, "cache-warm")
        if user_cache:
            warm_dir = saved_cache or os.path.join(os.path.expanduser("~"), ".cache", "neucomp")
        os.environ["NEUCOMP_CACHE_DIR"] = warm_dir
        try:
            for name in objects:
                graph = load_graph(graph_file)
                graph.set_param("object", "path", f"$RESOURCES/objects/{name}.ply")
                ev = Evaluator(graph)
                os.environ["NEUCOMP_CACHE_DIR"] = warm_dir
                # untimed, with the demo photo: the object opened once (its PRT now in the warm
                # cache); for the first object also the app's start (sessions, GL context, imports)
                ev.evaluate(target)
                obj = ev.value("object", "object")
                faces[name] = int(len(getattr(obj, "mesh", obj).faces))
                per_case = {}
                for case in cases:
                    runs = []
                    for _ in range(photos):
                        k += 1
                        if case != "photo":
                            object_nodes._PREPARED.clear()       # the object opened afresh (a new process)
                            ev = Evaluator(graph)
                        if case == "cold":
                            os.environ["NEUCOMP_CACHE_DIR"] = os.path.join(tmp, f"cache-cold-{k}")
                        else:
                            os.environ["NEUCOMP_CACHE_DIR"] = warm_dir
                        graph.set_param("photo", "path", photo_variant(src, k, tmp))
                        runs.append(_evaluate(ev, target))
                    per_case[case] = _median_run(runs)
                results[name] = per_case
        finally:
            if saved_cache is None:
                os.environ.pop("NEUCOMP_CACHE_DIR", None)
            else:
                os.environ["NEUCOMP_CACHE_DIR"] = saved_cache
            object_nodes._PREPARED.clear()
    h, w = src.shape[:2]
    return {"results": results, "faces": faces, "photo": f"{w}x{h}", "photos": photos, "cases": list(cases),
            "nodes": [col for _, col in NODES], "target_s": TARGET_S, "user_cache": user_cache,
            "graph": graph_file.stem,
            "load_1min": [load, os.getloadavg()[0]]}


def _ms(v) -> str:
    return "-" if v is None else f"{v:.0f}"


def print_bench_photo(f: dict) -> None:
    """Human-readable table of :func:`bench_photo`."""
    print(f"new photo ({f['photo']}) to the first full composite of the {f['graph']} graph, through the engine "
          f"(median of {f['photos']} unseen photos; ms; target <= {1000 * f['target_s']:.0f} ms)")
    cols = ["object", "faces", "case", "total"] + f["nodes"] + ["progress"]
    rows = []
    for name, per_case in f["results"].items():
        for case, r in per_case.items():
            prog = (f"{r['progress_events']} ev, first {r['progress_first_ms']:.0f} ms"
                    if r["progress_events"] else "none")
            rows.append([name, str(f["faces"].get(name, "")), case, f"{r['total_ms']:.0f}"]
                        + [_ms(r["nodes_ms"][c]) for c in f["nodes"]] + [prog])
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    print("  " + "  ".join(c.rjust(w) for c, w in zip(cols, widths)))
    for r in rows:
        print("  " + "  ".join(v.rjust(w) for v, w in zip(r, widths)))
    print("  cases: photo = new photo, object already open; warm = new photo and the object opened, PRT from the "
          "disk cache; cold = empty cache, PRT precomputed; \"-\": the node did not run (cached or not needed). "
          "Node times overlap (branches run side by side).")
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")

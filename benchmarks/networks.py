"""``neucomp bench nets``: onnxruntime timings of the four networks on this
machine, batch 1 (``neucomp bench pipeline``, the whole per-frame path of the
default graph, is in :mod:`nodes.bench_pipeline`).

Timings are wall-clock: the 1-minute load average before and after is
reported, since other work on the two cores inflates them.

Per frame the shadow and reflection nets run at the network resolution of a
1280×720 photo (228×128), side by side on one thread each, as the engine
runs the two branches (``nodes.branches``); once per photo the light net
runs at 128×128 and the roughness net at 228×128.  The shipped models in ``resources/models/``
are timed when all four are there; otherwise freshly exported random-weight
models of the default architecture (the same cost), and the output says so.
"""
from __future__ import annotations

import os
import statistics
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchmarks.machine_speed import times_ms
from renderer.errors import NeucompError

from nets.layout import NET_NAMES, NET_SPECS, network_size

PHOTO_SIZE = (1280, 720)
REPEATS = 50
WARMUP = 5


def _models_dir() -> Path:
    from resources import RESOURCES_DIR
    return Path(RESOURCES_DIR) / "models"


def _times_ms(fn, repeats: int) -> list[float]:
    return times_ms(fn, repeats, warmup=WARMUP)


def _random_models(folder: Path) -> None:
    import torch
    from nets.export import export_net, layout_metadata
    from nets.layout import default_arch
    from nets.models import build_nets
    torch.manual_seed(0)
    nets = build_nets(default_arch()).eval()
    for kind in NET_NAMES:
        export_net(nets[kind], kind, folder / NET_SPECS[kind].file_name,
                   {"neucomp_model": kind, "input_layout": layout_metadata(kind),
                    "training": "random weights (benchmark only)"})


class BenchModels:
    """The four models to time: the shipped ones, else random-weight stand-ins
    exported to a temporary folder (removed on exit)."""

    def __init__(self, models_dir: str | None):
        from nets.inference import load_model
        folder = Path(models_dir) if models_dir else _models_dir()
        self.tmp = None
        try:
            self.models = {k: load_model(folder / NET_SPECS[k].file_name, k) for k in NET_NAMES}
            self.source, self.random_weights = f"trained models in {folder}", False
        except NeucompError as exc:
            self.tmp = tempfile.TemporaryDirectory(prefix="neucomp-bench-")
            _random_models(Path(self.tmp.name))
            self.models = {k: load_model(Path(self.tmp.name) / NET_SPECS[k].file_name, k) for k in NET_NAMES}
            why = "no trained models" if "does not exist" in str(exc) else f"unusable models ({exc})"
            self.source = (f"{why} in {folder}: freshly exported random-weight models of the default "
                           f"architecture (same cost)")
            self.random_weights = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.tmp is not None:
            self.tmp.cleanup()


_SIDE_POOL: ThreadPoolExecutor | None = None


def _side_by_side(models: dict, feeds: dict) -> None:
    """The shadow and reflection nets at once, one thread each: how the engine
    runs the two branches of a frame (``nodes.branches``, 2 threads shared out)."""
    global _SIDE_POOL
    if _SIDE_POOL is None:
        _SIDE_POOL = ThreadPoolExecutor(1, thread_name_prefix="neucomp-bench")
    other = _SIDE_POOL.submit(lambda: models["reflection"].run(1, **feeds["reflection"]))
    models["shadow"].run(1, **feeds["shadow"])
    other.result()


def bench_nets(models_dir: str | None = None, repeats: int = REPEATS) -> dict:
    """Median milliseconds per call (see the module docstring).

    Returns
    -------
    dict with ``shadow_reflection_ms`` (the two nets side by side on one
    thread each, as a frame of the graph runs them; ``_sequential_ms``: one
    after the other on all the threads), ``light_roughness_ms``, the four
    nets' own figures, the resolution, the thread count and which models
    were timed (``random_weights`` True for the stand-ins).
    """
    from nets.export import random_inputs
    from nets.inference import INTRA_OP_THREADS
    load = os.getloadavg()[0]
    with BenchModels(models_dir) as m:
        w, h = network_size(*PHOTO_SIZE)
        feeds = {k: random_inputs(k, h, w) for k in NET_NAMES}
        runs = {k: (lambda k=k: m.models[k].run(**feeds[k])) for k in NET_NAMES}
        per = {k: statistics.median(_times_ms(runs[k], repeats)) for k in NET_NAMES}
        pair_seq = _times_ms(lambda: (runs["shadow"](), runs["reflection"]()), repeats)
        pair_sr = _times_ms(lambda: _side_by_side(m.models, feeds), repeats)
        pair_lr = _times_ms(lambda: (runs["light"](), runs["roughness"]()), repeats)
        source, random_weights = m.source, m.random_weights
    return {"shadow_reflection_ms": statistics.median(pair_sr), "light_roughness_ms": statistics.median(pair_lr),
            "shadow_reflection_sequential_ms": statistics.median(pair_seq),
            # The fastest call: what the nets cost when nothing else wants the cores.
            "shadow_reflection_min_ms": min(pair_sr), "light_roughness_min_ms": min(pair_lr),
            **{f"{k}_ms": v for k, v in per.items()},
            "network_resolution": f"{w}x{h}", "photo": f"{PHOTO_SIZE[0]}x{PHOTO_SIZE[1]}",
            "threads": INTRA_OP_THREADS, "models": source, "random_weights": random_weights,
            "targets_ms": {"shadow_reflection": 15.0, "light_roughness": 30.0},
            "load_1min": [load, os.getloadavg()[0]]}


def print_bench_nets(f: dict) -> None:
    """Human-readable output of :func:`bench_nets`."""
    print(f"networks, onnxruntime, {f['threads']} threads, batch 1 ({f['models']})")
    print(f"  per frame  shadow + reflection at {f['network_resolution']}, side by side on one thread each "
          f"(as the graph runs them): {f['shadow_reflection_ms']:.2f} ms median, {f['shadow_reflection_min_ms']:.2f} "
          f"fastest (target <= {f['targets_ms']['shadow_reflection']:g}); one after the other on "
          f"{f['threads']} threads {f['shadow_reflection_sequential_ms']:.2f} (shadow {f['shadow_ms']:.2f}, "
          f"reflection {f['reflection_ms']:.2f})")
    print(f"  per photo  light (128x128) + roughness ({f['network_resolution']}): {f['light_roughness_ms']:.2f} ms "
          f"median, {f['light_roughness_min_ms']:.2f} fastest (target <= {f['targets_ms']['light_roughness']:g}; "
          f"light {f['light_ms']:.2f}, roughness {f['roughness_ms']:.2f})")
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")

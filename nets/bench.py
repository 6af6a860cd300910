"""``neucomp bench nets``: onnxruntime timings of the four networks on this
machine (2 intra-op threads, batch 1); ``neucomp bench pipeline``: the whole
per-frame path of the default graph (:func:`bench_pipeline`).

Timings are wall-clock: the 1-minute load average before and after is
reported, since other work on the two cores inflates them.

Per frame the shadow and reflection nets run at the network resolution of a
1280×720 photo (228×128); once per photo the light net runs at 128×128 and
the roughness net at 228×128.  The shipped models in ``resources/models/``
are timed when all four are there; otherwise freshly exported random-weight
models of the default architecture (the same cost), and the output says so.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from renderer.errors import NeucompError

from .layout import NET_NAMES, NET_SPECS, network_size

PHOTO_SIZE = (1280, 720)
REPEATS = 50
WARMUP = 5


def _models_dir() -> Path:
    from resources import RESOURCES_DIR
    return Path(RESOURCES_DIR) / "models"


def _times_ms(fn, repeats: int) -> list[float]:
    for _ in range(WARMUP):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return times


def _random_models(folder: Path) -> None:
    import torch
    from .export import export_net, layout_metadata
    from .layout import default_arch
    from .models import build_nets
    torch.manual_seed(0)
    nets = build_nets(default_arch()).eval()
    for kind in NET_NAMES:
        export_net(nets[kind], kind, folder / NET_SPECS[kind].file_name,
                   {"neucomp_model": kind, "input_layout": layout_metadata(kind),
                    "training": "random weights (benchmark only)"})


class _Models:
    """The four models to time: the shipped ones, else random-weight stand-ins
    exported to a temporary folder (removed on exit)."""

    def __init__(self, models_dir: str | None):
        from .inference import load_model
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


def bench_nets(models_dir: str | None = None, repeats: int = REPEATS) -> dict:
    """Median milliseconds per call (see the module docstring).

    Returns
    -------
    dict with ``shadow_reflection_ms``, ``light_roughness_ms``, the four
    nets' own figures, the resolution, the thread count and which models
    were timed (``random_weights`` True for the stand-ins).
    """
    from .export import random_inputs
    from .inference import INTRA_OP_THREADS
    load = os.getloadavg()[0]
    with _Models(models_dir) as m:
        w, h = network_size(*PHOTO_SIZE)
        feeds = {k: random_inputs(k, h, w) for k in NET_NAMES}
        runs = {k: (lambda k=k: m.models[k].run(**feeds[k])) for k in NET_NAMES}
        per = {k: statistics.median(_times_ms(runs[k], repeats)) for k in NET_NAMES}
        pair_sr = _times_ms(lambda: (runs["shadow"](), runs["reflection"]()), repeats)
        pair_lr = _times_ms(lambda: (runs["light"](), runs["roughness"]()), repeats)
        source, random_weights = m.source, m.random_weights
    return {"shadow_reflection_ms": statistics.median(pair_sr), "light_roughness_ms": statistics.median(pair_lr),
            # The fastest call: what the nets cost when nothing else wants the cores.
            "shadow_reflection_min_ms": min(pair_sr), "light_roughness_min_ms": min(pair_lr),
            **{f"{k}_ms": v for k, v in per.items()},
            "network_resolution": f"{w}x{h}", "photo": f"{PHOTO_SIZE[0]}x{PHOTO_SIZE[1]}",
            "threads": INTRA_OP_THREADS, "models": source, "random_weights": random_weights,
            "targets_ms": {"shadow_reflection": 15.0, "light_roughness": 30.0},
            "load_1min": [load, os.getloadavg()[0]]}


def bench_pipeline(models_dir: str | None = None, frames: int = 30, warmup: int = 3,
                   object_name: str = "teapot") -> dict:
    """The per-frame path of the default graph at 1280×720, median milliseconds.

    Per frame the object moves; timed are the PRT render
    (:meth:`renderer.realtime.LayerRenderer.render`), the shadow and
    reflection nets (with the photo's network-resolution copy reused, as
    the graph does), upsampling ``S`` and ``R = M∘R'`` to the photo and the
    Eq. 1 blend.  The light and roughness nets run once per photo (not per
    frame); the lighting is fixed (``renderer.bench_render.BENCH_LIGHTING``)
    so that random-weight stand-ins time the same work.

    Returns
    -------
    dict with ``per_frame_ms`` (target 40), its parts ``render_ms``,
    ``nets_ms``, ``upsample_blend_ms``, and what was timed.
    """
    import numpy as np
    from renderer.bench_render import BENCH_LIGHTING
    from renderer.camera import PhotoCamera
    from renderer.fast_blend import blend_frame as blend
    from renderer.demo import load_demo
    from renderer.image_io import read_image
    from renderer.objects import load_object
    from renderer.placement import Placement
    from renderer.realtime import LayerRenderer, prepare_object
    from resources import RESOURCES_DIR
    from .inference import estimate_roughness, refine_reflection, refine_shadow, resize
    demo = load_demo()
    photo = read_image(demo["photo_linear"] or demo["photo"]).rgb
    h, w = photo.shape[:2]
    camera = PhotoCamera(**demo["camera"]).validate()
    obj = prepare_object(load_object(Path(RESOURCES_DIR) / "objects" / f"{object_name}.ply"))
    parts = {"render_ms": [], "nets_ms": [], "upsample_blend_ms": [], "per_frame_ms": []}
    load = os.getloadavg()[0]
    with _Models(models_dir) as m, LayerRenderer() as renderer:
        mask, feats = estimate_roughness(m.models["roughness"], photo)
        for i in range(warmup + frames):
            a = 2.0 * np.pi * i / frames
            placement = Placement(x_mm=80.0 * np.cos(a), y_mm=60.0 * np.sin(a), yaw_deg=360.0 * i / frames)
            t0 = time.perf_counter()
            layers = renderer.render(obj, placement, camera, BENCH_LIGHTING, w, h)
            t1 = time.perf_counter()
            s = refine_shadow(m.models["shadow"], photo, layers.shadow_inputs)
            r_prime = refine_reflection(m.models["reflection"], feats, layers.refl_glossy_input,
                                        layers.refl_spec_input)
            t2 = time.perf_counter()
            r = resize(resize(mask, r_prime.shape[1], r_prime.shape[0]) * r_prime, w, h)
            composite = blend(photo, resize(s, w, h), layers.alpha, layers.colour, r)
            t3 = time.perf_counter()
            if i >= warmup:
                for key, ms in (("render_ms", t1 - t0), ("nets_ms", t2 - t1), ("upsample_blend_ms", t3 - t2),
                                ("per_frame_ms", t3 - t0)):
                    parts[key].append(ms * 1000.0)
        source, random_weights = m.source, m.random_weights
    assert composite.shape == (h, w, 3)
    return {**{k: statistics.median(v) for k, v in parts.items()}, "photo": f"{w}x{h}",
            "network_resolution": "x".join(map(str, layers.shadow_inputs.shape[1::-1])),
            "object": object_name, "faces": int(len(obj.mesh.faces)), "frames": frames,
            "models": source, "random_weights": random_weights, "target_ms": 40.0,
            "load_1min": [load, os.getloadavg()[0]]}


def print_bench_nets(f: dict) -> None:
    """Human-readable output of :func:`bench_nets`."""
    print(f"networks, onnxruntime, {f['threads']} threads, batch 1 ({f['models']})")
    print(f"  per frame  shadow + reflection at {f['network_resolution']}: {f['shadow_reflection_ms']:.2f} ms "
          f"median, {f['shadow_reflection_min_ms']:.2f} fastest (target <= {f['targets_ms']['shadow_reflection']:g}; "
          f"shadow {f['shadow_ms']:.2f}, reflection {f['reflection_ms']:.2f})")
    print(f"  per photo  light (128x128) + roughness ({f['network_resolution']}): {f['light_roughness_ms']:.2f} ms "
          f"median, {f['light_roughness_min_ms']:.2f} fastest (target <= {f['targets_ms']['light_roughness']:g}; "
          f"light {f['light_ms']:.2f}, roughness {f['roughness_ms']:.2f})")
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")


def print_bench_pipeline(f: dict) -> None:
    """Human-readable output of :func:`bench_pipeline`."""
    print(f"per-frame path at {f['photo']} ({f['object']}, {f['faces']} faces; {f['models']})")
    print(f"  {f['per_frame_ms']:.1f} ms per frame (target <= {f['target_ms']:g}): render {f['render_ms']:.1f}, "
          f"shadow + reflection nets at {f['network_resolution']} {f['nets_ms']:.1f}, "
          f"upsampling + blend {f['upsample_blend_ms']:.1f} (medians of {f['frames']} moving frames)")
    print(f"  1-minute load before/after: {f['load_1min'][0]:.2f} / {f['load_1min'][1]:.2f} "
          f"(other work on the cores inflates the figures)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")

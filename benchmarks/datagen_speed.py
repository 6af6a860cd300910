"""``neucomp bench datagen``: speed of the path tracer and of dataset generation.

Figures (all measured in this process, on this machine, single-threaded
Embree, as one dataset worker runs):

- ``tracer_rays_per_s``: rays (intersection and occlusion queries) per second
  through the whole tracer, shading and bookkeeping included;
- ``embree_rays_per_s``: the same rays per second of time spent inside
  open3d's ``cast_rays`` / ``test_occlusions`` calls;
- ``raw_cast_rays_per_s``: open3d's ``cast_rays`` on the scene's camera
  rays alone (a pure Embree figure for comparison);
- ``overhead_ratio`` = ``embree_rays_per_s / tracer_rays_per_s``: how many
  times longer the tracer takes than its ray queries alone (target ≤ 2);
  the process renders one scene at 1 spp first, untimed, as a dataset
  worker has loaded the compiled kernels before its second scene;
- ``seconds_per_scene_<spp>spp``: one worker's time per 128-px scene (scene
  drawing, texture baking, geometry build, rendering, EXR writing),
  extrapolated from renders at ``measure_spp`` (rendering time is linear
  in spp: a render is a sequence of equal batches);
- ``scenes_per_min_<spp>spp``: that rate times the number of workers
  (``workers``, default the CPUs available), assuming workers scale
  linearly over cores; ``hours_for_5000_128spp`` follows.  These are wall
  clock figures: on a machine shared with other work they move with its
  load (the raw Embree rate shows how busy it was);
- ``cpu_seconds_per_scene_<spp>spp`` and ``scenes_per_min_<spp>spp_dedicated_cores``:
  the same from this process's CPU time, i.e. what cores of their own
  would give.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from datagen.geometry import origins
from datagen.heap import keep_freed_memory
from datagen.tracer import RAYS_PER_BATCH, PathTracer, RenderSettings

TARGET_SCENES = 5000
TARGET_HOURS = 6.0


def bench_datagen(*, res: int = 128, measure_spp: int = 32, scenes: int = 4, workers: int | None = None,
                  seed: int = 1, builtin_maps: bool = True) -> dict:
    """Measure the tracer and extrapolate dataset throughput.

    Parameters
    ----------
    res : int, image size (px).
    measure_spp : int, spp of the measured renders.
    scenes : int, scenes measured (their mean is used).
    workers : int, optional, workers assumed for scenes per minute (default: CPUs available).
    seed : int, dataset seed of the measured scenes.
    builtin_maps : bool, light the scenes with the installed maps too (else procedural lighting only).

    Returns
    -------
    dict with ``overhead_ratio``, ``scenes_per_min_128spp``,
    ``scenes_per_min_512spp`` and the raw figures (see the module docstring).
    """
    from renderer.layer_stack import split_basis, write_layer_stack

    from datagen.cli import default_workers
    from datagen.dataset import scene_seed
    from datagen.lighting import DEFAULT_HOLDOUT, load_sources
    from datagen.scene import random_scene
    from datagen.tracer import PER_BASIS_FG

    workers = workers or default_workers()
    keep_freed_memory()       # as a dataset worker does
    sources = [s for s in load_sources(builtin=builtin_maps) if s.name not in DEFAULT_HOLDOUT]
    per_scene_fixed, per_spp, rays, tracer_s, embree_s, raw_rates = [], [], 0, 0.0, 0.0, []
    cpu_fixed, cpu_per_spp = [], []
    # A dataset worker renders many scenes in one process: leave out what only
    # the first pays (loading the compiled kernels, numpy's first calls).
    warm_seed = scene_seed(seed, 0)
    PathTracer(random_scene(np.random.default_rng(warm_seed), sources, seed=warm_seed),
               RenderSettings(res, res, 1, nthreads=1), seed=warm_seed).render()
    for k in range(scenes):
        sd = scene_seed(seed, k)
        t0, c0 = time.perf_counter(), time.process_time()
        scene = random_scene(np.random.default_rng(sd), sources, seed=sd)
        tracer = PathTracer(scene, RenderSettings(res, res, measure_spp, nthreads=1), seed=sd)
        t1, c1 = time.perf_counter(), time.process_time()
        out = tracer.render()
        t2, c2 = time.perf_counter(), time.process_time()
        layers = {name: out[name] for name in ("B", "A", "I", "R", "S", "M")}
        for name in PER_BASIS_FG:
            layers.update(split_basis(name, out[name]))
        with tempfile.TemporaryDirectory() as tmp:
            t3, c3 = time.perf_counter(), time.process_time()
            write_layer_stack(os.path.join(tmp, "scene.exr"), layers, {"bench": True}, default_layer="I", half=True)
            t4, c4 = time.perf_counter(), time.process_time()
        per_scene_fixed.append((t1 - t0) + (t4 - t3))
        per_spp.append((t2 - t1) / measure_spp)
        cpu_fixed.append((c1 - c0) + (c4 - c3))
        cpu_per_spp.append((c2 - c1) / measure_spp)
        rs = tracer.ray_stats
        rays += rs.rays_cast + rs.occlusion_rays
        tracer_s += t2 - t1
        embree_s += tracer.geom.embree_seconds
        # Pure cast_rays on this scene's camera rays (one batch).
        pix, o, d = tracer._camera(0)
        rr = tracer.geom._rays(*origins(o), d)
        sc = tracer.geom.scenes["all"]
        sc.cast_rays(rr, nthreads=1)
        t5 = time.perf_counter()
        sc.cast_rays(rr, nthreads=1)
        raw_rates.append(len(pix) / (time.perf_counter() - t5))
    fixed = float(np.mean(per_scene_fixed))
    slope = float(np.mean(per_spp))
    result = {
        "res": res, "measure_spp": measure_spp, "scenes_measured": scenes, "workers": workers,
        "rays_per_batch": RAYS_PER_BATCH,
        "rays": int(rays), "tracer_seconds": tracer_s, "embree_seconds": embree_s,
        "tracer_rays_per_s": rays / tracer_s, "embree_rays_per_s": rays / embree_s,
        "raw_cast_rays_per_s": float(np.mean(raw_rates)),
        "overhead_ratio": tracer_s / embree_s,
        "fixed_seconds_per_scene": fixed, "render_seconds_per_spp": slope,
        "extrapolated": True,
    }
    for spp in (128, 512):
        t = fixed + slope * spp
        result[f"seconds_per_scene_{spp}spp"] = t
        result[f"scenes_per_min_{spp}spp"] = 60.0 * workers / t
        tc = float(np.mean(cpu_fixed)) + float(np.mean(cpu_per_spp)) * spp
        result[f"cpu_seconds_per_scene_{spp}spp"] = tc
        result[f"scenes_per_min_{spp}spp_dedicated_cores"] = 60.0 * workers / tc
    result["hours_for_5000_128spp"] = TARGET_SCENES / result["scenes_per_min_128spp"] / 60.0
    result["hours_for_5000_128spp_dedicated_cores"] = (TARGET_SCENES / result["scenes_per_min_128spp_dedicated_cores"]
                                                       / 60.0)
    result["target_hours"] = TARGET_HOURS
    result["target_met"] = result["hours_for_5000_128spp"] <= TARGET_HOURS
    return result


def print_bench(result: dict, file=None) -> None:
    """Print the figures of :func:`bench_datagen` for a person."""
    import sys
    f = file or sys.stdout
    r = result
    print(f"datagen benchmark ({r['res']} px, measured at {r['measure_spp']} spp on {r['scenes_measured']} "
          f"scene(s), extrapolated linearly in spp; {r['workers']} worker(s) assumed to scale linearly)", file=f)
    print(f"  tracer:        {r['tracer_rays_per_s'] / 1e6:7.2f} M rays/s through the whole tracer", file=f)
    print(f"  embree:        {r['embree_rays_per_s'] / 1e6:7.2f} M rays/s inside open3d's queries "
          f"(raw cast_rays on camera rays: {r['raw_cast_rays_per_s'] / 1e6:.2f} M rays/s)", file=f)
    print(f"  overhead:      {r['overhead_ratio']:7.2f} x  (target <= 2)", file=f)
    for spp in (128, 512):
        print(f"  {spp:3d} spp:       {r[f'seconds_per_scene_{spp}spp']:7.2f} s per scene per worker, "
              f"{r[f'scenes_per_min_{spp}spp']:.2f} scenes/min", file=f)
    print(f"  5000 scenes at 128 spp: {r['hours_for_5000_128spp']:.2f} h (target {r['target_hours']:.0f} h: "
          f"{'met' if r['target_met'] else 'not met'}); with cores of their own (CPU time): "
          f"{r['hours_for_5000_128spp_dedicated_cores']:.2f} h", file=f)

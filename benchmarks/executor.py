"""``neucomp bench executor``: scenes per minute, local process pool against Ray, on the same cores.

Renders the same scenes (same seed, the production settings of ``neucomp
datagen`` unless told otherwise: 128 px, 512 spp, 3 bounces, the built-in
maps) twice into fresh folders: with the local executor (``workers``
processes) and with ``--executor ray`` on a real Ray head started on this
host with as many CPUs (:class:`datagen.ray_cluster.LocalRayHead`; its
start is not timed, a cluster is started once for a whole dataset).  Each
figure is the wall time of :func:`datagen.dataset.generate`, pool or driver
start, worker imports and writing included.  ``rounds`` > 1 alternates the
two (local, ray, local, ray, ...) so that a change of the machine's load
falls on both.  The files of the two runs are compared byte for byte.
Ray starts its workers at nice 15 (``RAY_worker_niceness``); on a machine
shared with other work that alone slows them against the local processes
(nice 0): ``--ray-worker-niceness 0`` measures Ray at the same priority.

Command line (what the README's figure comes from)::

    python -m benchmarks.executor --scenes 12 --workers 2
    neucomp bench executor          # the same with its defaults
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _load() -> list[float]:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "scenes").iterdir())}


def bench_executor(*, scenes: int = 12, workers: int = 2, res: int = 128, spp: int = 512, bounces: int = 3,
                   seed: int = 0, builtin_maps: bool = True, rounds: int = 1,
                   worker_niceness: int | None = None) -> dict:
    """Measure both executors on ``scenes`` scenes; returns the figures (see the module docstring)."""
    from datagen.dataset import DatasetSettings, generate, plan_dataset
    from datagen.executor import ExecutorSpec
    from datagen.ray_cluster import LocalRayHead

    settings = DatasetSettings(count=scenes, res=res, spp=spp, seed=seed, max_bounces=bounces,
                               builtin=builtin_maps)
    tmp = Path(tempfile.mkdtemp(prefix="neucomp-bench-executor-"))
    runs: dict[str, list[float]] = {"local": [], "ray": []}
    loads = [_load()]
    identical = True
    try:
        with LocalRayHead(num_cpus=workers, worker_niceness=worker_niceness) as head:
            os.environ["RAY_AUTH_TOKEN"] = head.token
            os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
            ray_spec = ExecutorSpec("ray", head.address, 1.0, workers=workers)
            for r in range(rounds):
                outs = {}
                for kind in ("local", "ray"):
                    out = tmp / f"{kind}{r}"
                    plan = plan_dataset(settings, out, workers=workers)
                    spec = ray_spec if kind == "ray" else ExecutorSpec("local", workers=workers)
                    t0 = time.perf_counter()
                    result = generate(plan, workers=workers, quiet=True, executor=spec)
                    runs[kind].append(time.perf_counter() - t0)
                    assert result.done == scenes, result
                    outs[kind] = _files(out)
                    loads.append(_load())
                identical &= outs["local"] == outs["ray"]
                for kind in outs:
                    shutil.rmtree(tmp / f"{kind}{r}", ignore_errors=True)
    finally:
        os.environ.pop("RAY_AUTH_TOKEN", None)
        shutil.rmtree(tmp, ignore_errors=True)
    figures = {"scenes": scenes, "workers": workers, "res": res, "spp": spp, "bounces": bounces,
               "builtin_maps": builtin_maps, "rounds": rounds, "seconds": runs,
               "ray_worker_niceness": "Ray's default (15)" if worker_niceness is None else worker_niceness,
               "load_average_1_5_15": loads, "identical_bytes": identical}
    for kind, secs in runs.items():
        figures[f"scenes_per_min_{kind}"] = 60.0 * scenes * len(secs) / sum(secs)
    figures["ray_over_local"] = figures["scenes_per_min_ray"] / figures["scenes_per_min_local"]
    figures["ray_overhead_percent"] = 100.0 * (sum(runs["ray"]) / sum(runs["local"]) - 1.0)
    return figures


def print_bench(f: dict, file=None) -> None:
    """Print the figures of :func:`bench_executor` for a person."""
    out = file or sys.stdout
    print(f"executor benchmark: {f['scenes']} scenes x {f['rounds']} round(s), {f['res']} px, {f['spp']} spp, "
          f"{f['bounces']} bounces, {f['workers']} CPUs; Ray's worker niceness: {f['ray_worker_niceness']}",
          file=out)
    for kind in ("local", "ray"):
        secs = ", ".join(f"{s:.1f}" for s in f["seconds"][kind])
        print(f"  {kind:5s}: {f[f'scenes_per_min_{kind}']:6.2f} scenes/min  ({secs} s)", file=out)
    print(f"  Ray takes {f['ray_overhead_percent']:+.1f} % of the local time (target: within 10 %); "
          f"identical bytes: {f['identical_bytes']}", file=out)
    print(f"  load average (1, 5, 15 min) before and after each run: {f['load_average_1_5_15']}", file=out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.executor", description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--spp", type=int, default=512)
    ap.add_argument("--bounces", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--no-builtin-maps", dest="builtin", action="store_false")
    ap.add_argument("--ray-worker-niceness", type=int, default=None, metavar="N",
                    help="nice value of Ray's workers (default: Ray's own, 15; the local processes run at 0)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    f = bench_executor(scenes=a.scenes, workers=a.workers, res=a.res, spp=a.spp, bounces=a.bounces, seed=a.seed,
                       builtin_maps=a.builtin, rounds=a.rounds, worker_niceness=a.ray_worker_niceness)
    if a.json:
        print(json.dumps(f))
    else:
        print_bench(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())

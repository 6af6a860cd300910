"""``neucomp bench ...``: benchmarks that print figures (never timed tests)."""
from __future__ import annotations

import importlib
import json
import os
import platform
import sys

#: what → (module, function returning a dict of figures)
BENCHES = {
    "render": ("benchmarks.render", "bench_render"),
    "datagen": ("benchmarks.datagen_speed", "bench_datagen"),
    "nets": ("benchmarks.networks", "bench_nets"),
    "pipeline": ("benchmarks.pipeline", "bench_pipeline"),
    "gui": ("app.main", "bench_gui"),
    "camera": ("benchmarks.camera", "bench_camera"),
    "photo": ("benchmarks.photo", "bench_photo"),
    "reference": ("benchmarks.reference", "bench_reference"),
}


def machine() -> str:
    """One line describing the machine the figures come from."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


#: ``NEUCOMP_BENCH_QUICK=1``: each benchmark's smallest meaningful run (the test suite's
#: check that ``--json`` prints one document), not figures to report.
QUICK = {
    "render": {"frames": 2, "warmup": 1, "bundled": ("sphere",), "big_faces": 2000, "scene": False},
    "datagen": {"scenes": 1, "measure_spp": 2, "res": 32},
    "nets": {"repeats": 2},
    "pipeline": {"frames": 2, "warmup": 1},
    "gui": {"duration_s": 1.0},
    "camera": {"quick": True},
    "photo": {"objects": ("star",), "photos": 1, "cases": ("warm",), "user_cache": True},
    "reference": {"quick": True},
}


def _options(func, args) -> dict:
    """The command's --size / --graph for a benchmark function that takes them
    (an error naming the option for one that does not)."""
    import inspect
    from renderer.errors import InputError
    accepted = inspect.signature(func).parameters
    options = {}
    for name in ("size", "graph"):
        value = getattr(args, name, None)
        if value is None:
            continue
        if name not in accepted:
            raise InputError(f"--{name}: 'bench {args.what}' does not take it")
        if name == "size":
            try:
                w, h = (int(v) for v in value.lower().split("x"))
            except ValueError:
                raise InputError(f"--size {value!r}: expected WIDTHxHEIGHT, e.g. 1920x1080") from None
            if not (16 <= w <= 16384 and 16 <= h <= 16384):
                raise InputError(f"--size {value!r}: each side must be 16 to 16384 pixels")
            value = (w, h)
        options[name] = value
    return options


def add_arguments(subparsers):
    """Add the ``bench`` subcommand; return its parser."""
    bench = subparsers.add_parser("bench", help="benchmarks (print figures)")
    bench.add_argument("what", choices=list(BENCHES))
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--size", metavar="WxH", help="pipeline, gui: the photo's size (the demo photo resized; "
                       "default its own 1280x720); reference: the image size (default 320x240)")
    bench.add_argument("--graph", metavar="GRAPH", help="pipeline: a bundled graph's name (default, "
                       "several_objects) or a graph file (default: default)")
    return bench


def cmd_bench(args) -> int:
    module_name, func_name = BENCHES[args.what]
    func = getattr(importlib.import_module(module_name), func_name)
    module = sys.modules[module_name]
    options = _options(func, args)
    if os.environ.get("NEUCOMP_BENCH_QUICK") == "1":
        import inspect
        accepted = inspect.signature(func).parameters
        options = {**{k: v for k, v in QUICK.get(args.what, {}).items() if k in accepted}, **options}
    figures = func(**options)
    figures.setdefault("machine", machine())
    if args.json:
        print(json.dumps(figures, default=float))
    else:
        printer = getattr(module, "print_" + func_name, None) or getattr(module, "print_bench", None)
        if printer is not None:
            printer(figures)
        else:
            for key, value in figures.items():
                print(f"{key}: {value}")
    return 0

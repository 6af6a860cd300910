"""``neucomp bench ...``: benchmarks that print figures (never timed tests)."""
from __future__ import annotations

import importlib
import importlib.util
import json
import platform
import os

from renderer.errors import NotBuiltError

#: what → (module, function returning a dict, part that builds it)
BENCHES = {
    "render": ("renderer.bench_render", "bench_render", "the PRT layer renderer (issue #3)"),
    "datagen": ("datagen.bench", "bench_datagen", "the dataset generator (issue #4)"),
    "nets": ("nets.bench", "bench_nets", "the networks (issue #5)"),
    "pipeline": ("nodes.bench_pipeline", "bench_pipeline", "the full per-frame pipeline (issues #3 and #5)"),
    "gui": ("app.main", "bench_gui", "the desktop compositor (issue #6)"),
    "camera": ("renderer.bench_camera", "bench_camera", "the camera estimate (issue #16)"),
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
            raise InputError(f"--{name}: 'bench {args.what}' does not take it (only 'bench pipeline' does)")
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


def cmd_bench(args) -> int:
    module_name, func_name, part = BENCHES[args.what]
    if importlib.util.find_spec(module_name) is None:
        raise NotBuiltError(f"'bench {args.what}' measures {part}, which is not built yet")
    module = importlib.import_module(module_name)
    func = getattr(module, func_name, None)
    if func is None:
        raise NotBuiltError(f"'bench {args.what}' measures {part}, which is not built yet")
    figures = func(**_options(func, args))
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

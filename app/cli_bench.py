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


def cmd_bench(args) -> int:
    module_name, func_name, part = BENCHES[args.what]
    if importlib.util.find_spec(module_name) is None:
        raise NotBuiltError(f"'bench {args.what}' measures {part}, which is not built yet")
    module = importlib.import_module(module_name)
    func = getattr(module, func_name, None)
    if func is None:
        raise NotBuiltError(f"'bench {args.what}' measures {part}, which is not built yet")
    figures = func()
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

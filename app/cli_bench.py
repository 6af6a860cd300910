"""``neucomp bench ...``: benchmarks that print figures."""
from __future__ import annotations

from renderer.errors import NotBuiltError

BENCH_PARTS = {
    "render": "the PRT layer renderer (issue #3)",
    "datagen": "the dataset generator (issue #4)",
    "nets": "the networks (issue #5)",
    "pipeline": "the full per-frame pipeline (issues #3 and #5)",
    "gui": "the desktop compositor (issue #6)",
}


def cmd_bench(args) -> int:
    raise NotBuiltError(f"'bench {args.what}' measures {BENCH_PARTS[args.what]}, which is not built yet")

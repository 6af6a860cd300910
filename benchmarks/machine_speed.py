"""How fast this machine is right now: a fixed probe timed beside each benchmark.

The project's 2-core VM runs the same code at very different speeds from one
minute to the next (a 1080p frame of one commit took 9.7 ms at 06:03 UTC and
22.6 ms at 06:52, at a 1-minute load near 1 both times), so neither a figure
nor its load average says whether a change or the machine moved it.  The probe
is the same small workload every time, a frame's kinds of work in miniature:

- ``python_ms``: an interpreter loop (the engine's and PyOpenGL's Python);
- ``memory_ms``: a pass over 24 MB of float32 (a frame's layers and copies);
- ``compute_ms``: a 256 x 256 float32 matrix product on one BLAS thread (the
  networks' and the renderer's arithmetic);

each the median of :data:`REPEATS` tries, on the calling thread.  ``probe_ms``
is their sum: about 9 ms here in a fast stretch and 11–16 ms in slower ones.
``bench pipeline`` records it before and after its frames (:func:`probe_pair`),
and ``make bench`` (:mod:`tools.bench_compare`) prints its median beside the
baseline's.  It is context, not a correction: it did not explain every swing
(two three-object runs of 36 and 58 ms had the same probe).
"""
from __future__ import annotations

import statistics
import time

import numpy as np

#: Tries of each part; the median is kept.
REPEATS = 5
_LOOP = 100_000
_MEMORY_FLOATS = 6_000_000           # 24 MB
_MATRIX = 256


def _python_loop() -> int:
    total = 0
    for i in range(_LOOP):
        total += i * 3 % 7
    return total


def times_ms(function, repeats: int, warmup: int = 0) -> list[float]:
    """Wall milliseconds of each of ``repeats`` calls of ``function``, after ``warmup`` untimed ones."""
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        function()
        times.append((time.perf_counter() - t0) * 1000.0)
    return times


def _timed(function, repeats: int) -> float:
    """Median wall milliseconds of ``repeats`` calls."""
    return statistics.median(times_ms(function, repeats))


def speed_probe(repeats: int = REPEATS) -> dict:
    """The probe (see the module notes).

    Returns
    -------
    dict
        ``python_ms``, ``memory_ms``, ``compute_ms`` (medians of ``repeats``, wall
        milliseconds on the calling thread) and ``probe_ms``, their sum.
    """
    from renderer.blas_threads import limit_blas_threads
    limit_blas_threads()        # one BLAS thread, as the frames run
    a = np.ones(_MEMORY_FLOATS, np.float32)
    b = np.empty_like(a)
    np.multiply(a, np.float32(1.0001), out=b)      # pages in first
    m = np.random.default_rng(0).random((_MATRIX, _MATRIX), dtype=np.float32)
    parts = {
        "python_ms": _timed(_python_loop, repeats),
        "memory_ms": _timed(lambda: np.multiply(a, np.float32(1.0001), out=b), repeats),
        "compute_ms": _timed(lambda: [m @ m for _ in range(8)], repeats),
    }
    parts = {k: round(v, 3) for k, v in parts.items()}
    parts["probe_ms"] = round(sum(parts.values()), 3)
    return parts


def probe_pair(before: dict, after: dict) -> dict:
    """The figures a benchmark reports from probes run before and after its frames:
    ``speed_probe_ms`` (their mean) and ``speed_probe_ms_before``/``_after``."""
    return {"speed_probe_ms": round(0.5 * (before["probe_ms"] + after["probe_ms"]), 3),
            "speed_probe_ms_before": before["probe_ms"], "speed_probe_ms_after": after["probe_ms"]}
